"""A run directory's manifest: which units are committed, under which parameters and versions.

``manifest.json`` lists, per unit key, the unit's index, sources, shard files, row counts and
failures, next to the stage's parameters, their hash, the output schema versions and the package
versions that produced the data. Only the parent process writes it, so workers never race on it;
a unit counts as committed only once its record is here and its shards exist.
"""

from __future__ import annotations

import json
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from datagen.jobs.units import InputItem, Stage
from schemas.storage import Storage

MANIFEST = "manifest.json"
REPORTED_PACKAGES = ("numpy", "scipy", "pyarrow", "trimesh", "pytetwild", "libigl", "anny")


def _storage(out: str | Path | Storage) -> Storage:
    return out if isinstance(out, Storage) else Storage(out)


def read_manifest(out: str | Path | Storage) -> dict[str, Any]:
    """The manifest of run directory `out` (a folder or a URI; empty before the first run)."""
    out = _storage(out)
    if not out.exists(MANIFEST):
        return {}
    return json.loads(out.read_bytes(MANIFEST))


def write_manifest(out: str | Path | Storage, manifest: dict[str, Any]) -> None:
    """Replace `out`'s manifest whole (renamed into place locally), so a killed run leaves the
    previous one."""
    document = json.dumps(manifest, indent=1, sort_keys=True)
    _storage(out).write_bytes(document.encode(), MANIFEST)


def package_versions() -> dict[str, str]:
    """Python's and the installed REPORTED_PACKAGES' versions, recorded with the data."""
    versions = {"python": sys.version.split()[0]}
    for name in REPORTED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


class ManifestWriter:
    """The manifest of one run of `stage` over `items`, written whole at the start and again
    each time a unit commits; it starts from the previous run's records that are still
    committed."""

    def __init__(self, out: Storage, stage: Stage, items: list[InputItem], inputs_root: str,
                 committed: dict[str, dict[str, Any]]) -> None:
        self.out = out
        self.units: dict[str, dict[str, Any]] = dict(committed)
        self.header = {
            "stage": stage.name,
            "inputs_root": inputs_root,
            "params": stage.params,
            "params_hash": stage.params_hash,
            "schemas": stage.schema_versions(),
            "packages": package_versions(),
            "inputs": [{"source": i.source, "sha256": i.sha256} for i in items],
        }
        self.write()

    def commit(self, record: dict[str, Any]) -> None:
        """Record a unit whose shards are written, and write the manifest."""
        self.units[record["key"]] = record
        self.write()

    def write(self) -> None:
        """Replace the manifest file with the header and the unit records so far."""
        write_manifest(self.out, {**self.header, "units": self.units})


def is_committed(record: dict[str, Any] | None, out: Storage) -> bool:
    """Whether a previous run's unit `record` has all its shards (the record is found by the
    unit's key, so its place in the plan does not matter)."""
    if record is None:
        return False
    return all(out.exists(kind, name) for kind, name in record["shards"].items())


def committed_names(out: str | Path | Storage, kind: str) -> list[str]:
    """The file names of the shards of `kind` the manifest lists as committed, in unit order."""
    units = read_manifest(out).get("units", {})
    records = sorted(units.values(), key=lambda r: r["index"])
    return [r["shards"][kind] for r in records if kind in r["shards"]]


def committed_shards(out: Path, kind: str) -> list[Path]:
    """The committed shards of `kind` of a local run directory, in unit order."""
    return [Path(out) / kind / name for name in committed_names(out, kind)]
