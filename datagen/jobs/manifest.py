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
from typing import TYPE_CHECKING, Any

import schemas

if TYPE_CHECKING:
    from datagen.jobs.runner import InputItem, Stage

MANIFEST = "manifest.json"
REPORTED_PACKAGES = ("numpy", "scipy", "pyarrow", "trimesh", "pytetwild", "libigl", "anny")


def read_manifest(out: Path) -> dict[str, Any]:
    """The manifest of run directory `out` (empty before the first run)."""
    path = out / MANIFEST
    if not path.exists():
        return {}
    return json.loads(path.read_text())


def write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    """Replace `out`'s manifest atomically, so a killed run leaves the previous one whole."""
    document = json.dumps(manifest, indent=1, sort_keys=True)
    schemas.atomic_write_bytes(out / MANIFEST, document.encode())


def package_versions() -> dict[str, str]:
    """Python's and the installed REPORTED_PACKAGES' versions, recorded with the data."""
    versions = {"python": sys.version.split()[0]}
    for name in REPORTED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def new_manifest(stage: Stage, items: list[InputItem], inputs_root: str,
                 units: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The manifest of a run of `stage` over `items` whose committed unit records are `units`
    (the runner adds records to that dict as units commit)."""
    return {
        "stage": stage.name,
        "inputs_root": inputs_root,
        "params": stage.params,
        "params_hash": stage.params_hash,
        "schemas": stage.schema_versions(),
        "packages": package_versions(),
        "inputs": [{"source": i.source, "sha256": i.sha256} for i in items],
        "units": units,
    }


def is_committed(record: dict[str, Any] | None, index: int, out: Path) -> bool:
    """Whether a previous run's unit `record` is unit `index` of this plan with all its shards."""
    if record is None or record["index"] != index:
        return False
    return all((out / kind / name).exists() for kind, name in record["shards"].items())


def committed_shards(out: Path, kind: str) -> list[Path]:
    """The shards of `kind` that the manifest lists as committed, in unit order."""
    units = read_manifest(out).get("units", {})
    records = sorted(units.values(), key=lambda r: r["index"])
    return [out / kind / r["shards"][kind] for r in records if kind in r["shards"]]
