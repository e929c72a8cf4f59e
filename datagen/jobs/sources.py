"""Mesh inputs of a stage: the files under a folder, with characters metadata attached."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from datagen.geometry.meshes import MESH_EXTENSIONS
from datagen.jobs.runner import InputItem, discover_inputs

METADATA_FILE = "metadata.parquet"


def character_metadata(meshes_dir: Path) -> dict[str, dict[str, Any]]:
    """Subject, pose and topology per mesh file from a `datagen characters` metadata table."""
    path = meshes_dir / METADATA_FILE
    if not path.exists():
        return {}
    table = pq.read_table(path, columns=["file", "subject", "pose", "topology"]).to_pylist()
    return {row.pop("file"): row for row in table}


def find_meshes(meshes_dir: Path, stage: str) -> tuple[list[InputItem], list[dict[str, Any]]]:
    """Mesh inputs under a directory, with characters metadata attached where present."""
    items, failures = discover_inputs(meshes_dir, MESH_EXTENSIONS, stage)
    extras = character_metadata(meshes_dir)
    items = [
        InputItem(item.path, item.source, item.sha256, extras.get(item.source, {}))
        for item in items
    ]
    return items, failures
