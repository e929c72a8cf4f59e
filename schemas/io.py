"""Reading, writing and checking versioned shards, and committing files atomically.

Each shard kind has one versioned JSON file in the `schemas` package. `load_schema` turns it into
an Arrow schema whose key-value metadata carries the kind, the version and the kind's conventions;
`check_version` is what every reader calls before trusting a shard.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

KIND_KEY = b"popout.schema.kind"
VERSION_KEY = b"popout.schema.version"
METADATA_KEY = b"popout.schema.metadata"

_PRIMITIVES = {
    "string": pa.string(),
    "bool": pa.bool_(),
    "int8": pa.int8(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "binary": pa.binary(),
}


class SchemaError(ValueError):
    """A table or shard does not match the contract (wrong kind, version or columns)."""


def _arrow_type(spec: str | dict[str, Any]) -> pa.DataType:
    """Build an Arrow type from the JSON spelling: a primitive name, {"list": T} or
    {"fixed_size_list": T, "size": n}."""
    if isinstance(spec, str):
        return _PRIMITIVES[spec]
    if "list" in spec:
        return pa.list_(_arrow_type(spec["list"]))
    if "fixed_size_list" in spec:
        return pa.list_(_arrow_type(spec["fixed_size_list"]), int(spec["size"]))
    raise SchemaError(f"unknown type spelling in schema file: {spec!r}")


@cache
def schema_document(kind: str) -> dict[str, Any]:
    """The parsed JSON document of a shard kind."""
    try:
        text = resources.files("schemas").joinpath(f"{kind}.json").read_text()
    except FileNotFoundError as exc:
        raise SchemaError(f"no schema named {kind!r} in the schemas package") from exc
    return json.loads(text)


def schema_version(kind: str) -> int:
    """The version this code writes and reads for `kind`."""
    return int(schema_document(kind)["version"])


def load_schema(kind: str) -> pa.Schema:
    """The Arrow schema of `kind`, with kind, version and conventions in its metadata."""
    doc = schema_document(kind)
    fields = [
        pa.field(
            f["name"],
            _arrow_type(f["type"]),
            nullable=bool(f.get("nullable", False)),
            metadata={b"doc": f["doc"].encode()} if "doc" in f else None,
        )
        for f in doc["fields"]
    ]
    metadata = {
        KIND_KEY: doc["kind"].encode(),
        VERSION_KEY: str(doc["version"]).encode(),
        METADATA_KEY: json.dumps(doc.get("metadata", {}), sort_keys=True).encode(),
    }
    return pa.schema(fields, metadata=metadata)


def schema_metadata(schema: pa.Schema) -> dict[str, Any]:
    """The kind's conventions (label normalization and the like) stored in a shard's schema."""
    raw = (schema.metadata or {}).get(METADATA_KEY)
    return json.loads(raw) if raw else {}


def check_version(schema: pa.Schema, kind: str, where: str = "table") -> None:
    """Raise SchemaError unless `schema` is `kind` at the version this code understands."""
    meta = schema.metadata or {}
    found_kind = meta.get(KIND_KEY, b"").decode() or None
    found_version = meta.get(VERSION_KEY, b"").decode() or None
    expected = schema_version(kind)
    if found_kind != kind:
        raise SchemaError(f"{where}: expected a {kind!r} shard, found kind {found_kind!r}")
    if found_version != str(expected):
        remedy = schema_document(kind).get("regenerate", "regenerate the shards")
        raise SchemaError(
            f"{where}: {kind} schema version {found_version} but this code reads version "
            f"{expected}; {remedy} (or install the version that wrote them)"
        )


def _column(values: list[Any], dtype: pa.DataType) -> pa.Array:
    """One Arrow column from per-row values; NumPy arrays go in without a Python-level loop."""
    if pa.types.is_list(dtype) and isinstance(values[0], np.ndarray):
        inner = dtype.value_type
        lengths = np.array([len(v) for v in values], dtype=np.int64)
        offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
        flat = np.concatenate([np.asarray(v).reshape(len(v), -1) for v in values]).ravel()
        if pa.types.is_fixed_size_list(inner):
            leaf = pa.array(flat.astype(inner.value_type.to_pandas_dtype()), inner.value_type)
            child = pa.FixedSizeListArray.from_arrays(leaf, inner.list_size)
        else:
            child = pa.array(flat.astype(inner.to_pandas_dtype()), inner)
        return pa.ListArray.from_arrays(offsets, child)
    if pa.types.is_fixed_size_list(dtype):
        leaf = np.stack([np.asarray(v) for v in values]).ravel()
        leaf_array = pa.array(leaf.astype(dtype.value_type.to_pandas_dtype()), dtype.value_type)
        return pa.FixedSizeListArray.from_arrays(leaf_array, dtype.list_size)
    return pa.array(values, type=dtype)


def table_from_rows(rows: list[dict[str, Any]], kind: str) -> pa.Table:
    """Build a table of `kind` from row dicts (NumPy arrays for array columns), checking every
    column against the schema."""
    schema = load_schema(kind)
    if not rows:
        return schema.empty_table()
    missing = {f.name for f in schema} - set(rows[0])
    if missing:
        raise SchemaError(f"{kind} rows lack columns: {sorted(missing)}")
    try:
        columns = [_column([row[f.name] for row in rows], f.type) for f in schema]
        return pa.Table.from_arrays(columns, schema=schema)
    except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError, TypeError) as exc:
        raise SchemaError(f"{kind} rows do not fit the schema: {exc}") from exc


def read_shard(path: str | Path, kind: str, columns: list[str] | None = None,
               filesystem: pafs.FileSystem | None = None) -> pa.Table:
    """Read one shard (on `filesystem`, default local) after checking its kind and version."""
    file = pq.ParquetFile(path, filesystem=filesystem)
    check_version(file.schema_arrow, kind, where=str(path))
    return file.read(columns=columns)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside `path` to write to; when the block ends without an error it is
    flushed to disk and renamed to `path`, otherwise removed.

    Readers therefore see either the old file or the complete new one, never a partial file,
    even if the process dies mid-write (the temporary is a hidden name no reader globs).
    """
    path = Path(path)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        yield partial
        with open(partial, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` through `atomic_path`."""
    with atomic_path(path) as partial:
        partial.write_bytes(data)
