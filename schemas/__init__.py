"""The contract between `datagen` (writers) and `pipelines` (readers).

`schemas.io` reads, writes and checks versioned shards (one JSON document per kind beside this
module) and commits files atomically; `schemas.storage` is a folder on a local path or a
`pyarrow.fs` URI, for writers and readers alike; `schemas.conventions` holds the conventions
both sides read as data: normalization, label scales, how L is stored, split names and seeded
generators.
"""

from schemas.io import (
    KIND_KEY,
    METADATA_KEY,
    VERSION_KEY,
    SchemaError,
    atomic_path,
    atomic_write_bytes,
    check_version,
    load_schema,
    read_shard,
    schema_document,
    schema_metadata,
    schema_version,
    table_from_rows,
)

__all__ = [
    "KIND_KEY",
    "METADATA_KEY",
    "VERSION_KEY",
    "SchemaError",
    "atomic_path",
    "atomic_write_bytes",
    "check_version",
    "load_schema",
    "read_shard",
    "schema_document",
    "schema_metadata",
    "schema_version",
    "table_from_rows",
]
