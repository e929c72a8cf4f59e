"""Mesh inputs of a stage: the files under a folder, with characters metadata attached.

The metadata columns read here are named by the `characters` schema (the contract the
characters writer fills), so this generic module does not import the characters package: the
contact-gap columns are the schema's fields whose names start with GAP_PREFIX.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

import schemas
from datagen.geometry.meshes import MESH_EXTENSIONS
from datagen.jobs.runner import InputItem, discover_inputs
from schemas.storage import Storage

METADATA_FILE = "metadata.parquet"
GAP_PREFIX = "gap_"
GAP_COLUMNS = tuple(field["name"] for field in schemas.schema_document("characters")["fields"]
                    if field["name"].startswith(GAP_PREFIX))


def character_metadata(meshes_dir: str | Path) -> dict[str, dict[str, Any]]:
    """Subject, pose, topology, and where the table has them the pose family, the shape family
    and the smallest contact gap, per mesh file of a `datagen characters` or `datagen
    creatures` metadata table (a folder or a URI)."""
    folder = Storage(meshes_dir)
    if not folder.exists(METADATA_FILE):
        return {}
    with folder.open(METADATA_FILE) as handle:
        names = pq.read_schema(handle).names
        optional = [c for c in ("pose_family", "family", "contact_gap", *GAP_COLUMNS)
                    if c in names]
        rows = pq.read_table(handle, columns=["file", "subject", "pose", "topology", *optional])
    extras = {}
    for row in rows.to_pylist():
        gaps = [row.pop(c) for c in GAP_COLUMNS if c in row]
        if gaps:
            row["contact_gap"] = min(gaps)
        extras[row.pop("file")] = row
    return extras


def find_meshes(meshes_dir: str | Path,
                stage: str) -> tuple[list[InputItem], list[dict[str, Any]]]:
    """Mesh inputs under a directory or URI, with characters metadata attached where present."""
    items, failures = discover_inputs(meshes_dir, MESH_EXTENSIONS, stage)
    extras = character_metadata(meshes_dir)
    items = [replace(item, extra=extras.get(item.source, {})) for item in items]
    return items, failures
