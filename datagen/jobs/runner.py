"""The staged job runner: inputs -> work units -> one atomically committed shard per unit.

A stage is a pure function from one input to rows; this module owns failure rows, atomic writes
and resumption, and an engine (`schemas.engines`: the local pool, or Ray) maps the units onto
workers. How inputs become units, and their keys, is `datagen.jobs.units`: a rerun skips
committed units and a changed parameter or schema version makes new ones. The manifest that
records committed units is `datagen.jobs.manifest`; files go through `schemas.storage` (a folder
or a URI).
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq
from tqdm import tqdm

import schemas
from datagen.geometry.errors import InputError
from datagen.jobs.manifest import ManifestWriter, is_committed, read_manifest
from datagen.jobs.units import InputItem, Rows, Stage, Unit, plan_units
from schemas.engines import Engine, LocalEngine, report_progress
from schemas.storage import Storage, is_uri

FAILURES = "failures.parquet"
UNIT_KEY = b"popout.unit"
ROW_GROUP_BYTES = 32 * 1024 * 1024


@dataclass
class RunSummary:
    """What a run did, for the console summary and the exit code."""

    units: int = 0
    skipped: int = 0
    computed: int = 0
    rows: dict[str, int] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failures


def hash_file(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def failure_row(stage: str, source: str, sha256: str | None, step: str, error: BaseException,
                unit: str = "") -> dict[str, Any]:
    """A failures-table row; InputError keeps its own message, anything else its class name."""
    message = error.message if isinstance(error, InputError) else str(error) or repr(error)
    return {
        "stage": stage,
        "source": source,
        "source_sha256": sha256,
        "step": step,
        "error_class": type(error).__name__,
        "message": " ".join(message.split()),
        "unit": unit,
    }


def discover_inputs(
    root: str | Path, extensions: tuple[str, ...], stage: str
) -> tuple[list[InputItem], list[dict[str, Any]]]:
    """Every file under `root` (a folder or a URI) with one of the extensions, hashed;
    unreadable ones as failures."""
    if is_uri(root):
        return _discover_remote(Storage(root), extensions, stage)
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"input directory {root} does not exist or is not a directory")
    items, failures = [], []
    candidates = sorted(
        p for p in root.rglob("*") if p.suffix.lower() in extensions and not p.name.startswith(".")
    )
    for path in candidates:
        source = path.relative_to(root).as_posix()
        try:
            items.append(InputItem(path.resolve(), source, hash_file(path)))
        except OSError as exc:
            failures.append(failure_row(stage, source, None, "read", exc))
    return items, failures


def _discover_remote(store: Storage, extensions: tuple[str, ...],
                     stage: str) -> tuple[list[InputItem], list[dict[str, Any]]]:
    if not store.is_dir():
        raise FileNotFoundError(f"input directory {store} does not exist or is not a directory")
    items, failures = [], []
    for source in store.files():
        name = source.rsplit("/", 1)[-1]
        if Path(name).suffix.lower() not in extensions or name.startswith("."):
            continue
        try:
            digest = hashlib.sha256(store.read_bytes(source)).hexdigest()
            items.append(InputItem(Path(store.path(source)), source, digest, {}, store.fs))
        except OSError as exc:
            failures.append(failure_row(stage, source, None, "read", exc))
    return items, failures


def _localized(item: InputItem, scratch: Path) -> InputItem:
    """An input on object storage copied into a local scratch folder (stages read files)."""
    if item.filesystem is None:
        return item
    local = scratch / item.source
    local.parent.mkdir(parents=True, exist_ok=True)
    with item.filesystem.open_input_stream(item.path.as_posix()) as stream:
        local.write_bytes(stream.read())
    return replace(item, path=local, filesystem=None)


def _execute_unit(stage: Stage, unit: Unit, out: Storage) -> dict[str, Any]:
    """Process a unit's inputs and write its shards: the task an engine runs, in-process or in
    a worker; returns the unit's manifest record."""
    with tempfile.TemporaryDirectory(prefix="popout-inputs-") as scratch:
        return _process_unit(stage, unit, out, Path(scratch))


def _process_unit(stage: Stage, unit: Unit, out: Storage, scratch: Path) -> dict[str, Any]:
    rows: Rows = {kind: [] for kind in stage.outputs}
    failures = []
    params = stage.call_params()
    for item in unit.items:
        try:
            produced = stage.process(_localized(item, scratch), params)
            for kind in stage.outputs:
                rows[kind].extend(produced.get(kind, []))
        except InputError as exc:
            failures.append(failure_row(stage.name, item.source, item.sha256, exc.step, exc,
                                        unit.key))
        except Exception as exc:  # one broken input must never stop the batch
            failures.append(failure_row(stage.name, item.source, item.sha256, "unexpected", exc,
                                        unit.key))
        report_progress(1)
    shards = {}
    for kind in stage.outputs:
        if rows[kind]:
            shards[kind] = write_shard(rows[kind], kind, out.path(kind, unit.shard_name),
                                       unit.key, out.fs)
    return {
        "key": unit.key,
        "index": unit.index,
        "sources": [item.source for item in unit.items],
        "shards": shards,
        "rows": {kind: len(rows[kind]) for kind in stage.outputs},
        "failures": failures,
    }


def write_shard(rows: list[dict[str, Any]], kind: str, path: str | Path, unit_key: str,
                filesystem: pafs.FileSystem | None = None) -> str:
    """Write rows as one Parquet shard (on `filesystem`, default local): under a temporary name
    renamed into place locally, as one whole upload on object storage."""
    table = schemas.table_from_rows(rows, kind)
    metadata = dict(table.schema.metadata or {})
    metadata[UNIT_KEY] = unit_key.encode()
    table = table.replace_schema_metadata(metadata)
    per_row = max(1, table.nbytes // max(1, table.num_rows))
    folder, name = str(path).rsplit("/", 1)
    Storage(folder, filesystem).write_table(
        table, name, row_group_size=max(1, ROW_GROUP_BYTES // per_row), compression="zstd")
    return name


def _remove_stale_shards(stage: Stage, out: Storage, units: dict[str, dict[str, Any]]) -> int:
    """Delete shards (and leftover partial files) that no unit of the current plan owns: on
    object storage, shards a killed run wrote but never recorded."""
    owned = {(kind, name) for record in units.values() for kind, name in record["shards"].items()}
    removed = 0
    for kind in stage.outputs:
        for name in out.names(kind):
            stale = name.endswith(".partial") or (
                name.endswith(".parquet") and (kind, name) not in owned
            )
            if stale:
                out.delete(kind, name)
                removed += 1
    return removed


def _write_failures(out: Storage, failures: list[dict[str, Any]]) -> None:
    out.write_table(schemas.table_from_rows(failures, "failures"), FAILURES)


@contextmanager
def _exclusive(out: Storage) -> Iterator[None]:
    """Hold DATA/.lock so two jobs never write one local dataset; the OS drops it if we are
    killed. Object storage has no such lock: run one driver per output URI."""
    if out.local is None:
        yield
        return
    with open(out.local / ".lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise RuntimeError(f"another job is writing {out}; wait for it or pick another "
                               "--out") from exc
        yield


def run_stage(
    stage: Stage,
    items: list[InputItem],
    out: str | Path | Storage,
    engine: Engine | None = None,
    progress: bool = True,
    input_failures: list[dict[str, Any]] | None = None,
    retry_failed: bool = False,
    inputs_root: str = "",
) -> RunSummary:
    """Run a stage over inputs into `out` (a folder, a URI or a Storage) on `engine` (default:
    in-process), skipping committed units; never raises for one bad input. Returns the summary;
    `out/manifest.json` lists only committed shards."""
    out = out if isinstance(out, Storage) else Storage(out)
    out.makedirs()
    with _exclusive(out):
        return _run_locked(stage, items, out, engine or LocalEngine(), progress,
                           input_failures or [], retry_failed, inputs_root)


def _run_locked(
    stage: Stage,
    items: list[InputItem],
    out: Storage,
    engine: Engine,
    progress: bool,
    input_failures: list[dict[str, Any]],
    retry_failed: bool,
    inputs_root: str,
) -> RunSummary:
    start = time.perf_counter()
    units = plan_units(stage, items)
    previous = read_manifest(out).get("units", {})
    committed: dict[str, dict[str, Any]] = {}
    pending = []
    for unit in units:
        record = previous.get(unit.key)
        if is_committed(record, out) and not (retry_failed and record["failures"]):
            committed[unit.key] = {**record, "index": unit.index}
        else:
            pending.append(unit)
    _remove_stale_shards(stage, out, committed)
    manifest = ManifestWriter(out, stage, items, inputs_root, committed)
    summary = RunSummary(units=len(units), skipped=len(units) - len(pending))
    lost: list[dict[str, Any]] = []
    total = sum(len(unit.items) for unit in pending)
    with tqdm(total=total, desc=stage.name, unit="input", disable=not progress,
              dynamic_ncols=True) as bar:
        work = functools.partial(_execute_unit, stage, out=out)
        for outcome in engine.map(work, pending, bar.update):
            unit = pending[outcome.index]
            if not engine.live_progress:
                bar.update(len(unit.items))
            if outcome.error is not None:
                lost += _lost_unit(stage, unit, outcome.error)
                failures = lost[-len(unit.items):]
            else:
                manifest.commit(outcome.value)
                summary.computed += 1
                failures = outcome.value["failures"]
            for failure in failures:
                bar.write(f"FAILED {failure['source']} [{failure['step']}] "
                          f"{failure['error_class']}: {failure['message']}")
    failures = list(input_failures)
    for record in sorted(manifest.units.values(), key=lambda r: r["index"]):
        failures.extend(record["failures"])
        for kind, count in record["rows"].items():
            summary.rows[kind] = summary.rows.get(kind, 0) + count
    failures += lost
    _write_failures(out, failures)
    summary.failures = failures
    summary.seconds = time.perf_counter() - start
    return summary


def _lost_unit(stage: Stage, unit: Unit, error: BaseException) -> list[dict[str, Any]]:
    """Failure rows for every input of a unit the engine lost; the unit stays uncommitted, so
    the next run computes it again."""
    return [failure_row(stage.name, item.source, item.sha256, "engine", error, unit.key)
            for item in unit.items]


def read_failures(out: str | Path | Storage) -> pa.Table:
    """The failures table of a run directory (empty when there is none yet)."""
    out = out if isinstance(out, Storage) else Storage(out)
    if not out.exists(FAILURES):
        return schemas.load_schema("failures").empty_table()
    with out.open(FAILURES) as handle:
        return pq.read_table(handle)
