"""Stages, their inputs and the work units the runner cuts the inputs into.

A unit is a run of inputs in source order that becomes exactly one shard of each output kind.
Where a unit starts is decided by the name of its first input alone (one name in `shard_size`
on average starts a unit), not by the inputs' positions, so adding or removing an input changes
only the unit it falls into: a dataset that grows by one mesh recomputes one unit, not every
unit after it. A unit is keyed by its inputs' names and content hashes, the stage parameters
and its output schema versions, and its shard is named after that key, so a rerun recognizes a
committed unit wherever it now stands in the order.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.fs as pafs

import schemas


@dataclass(frozen=True)
class InputItem:
    """One input file: where it is, its name relative to the input root, its content hash."""

    path: Path
    source: str
    sha256: str
    extra: dict[str, Any] = field(default_factory=dict)
    #: the filesystem of `path` when the input lies on object storage (None: local)
    filesystem: pafs.FileSystem | None = None


Rows = dict[str, list[dict[str, Any]]]


@dataclass(frozen=True)
class Stage:
    """A named pure function from one input to rows of each output shard kind; `shard_size`
    is the mean number of inputs per unit (and so per shard)."""

    name: str
    outputs: tuple[str, ...]
    params: dict[str, Any]
    process: Callable[[InputItem, dict[str, Any]], Rows]
    shard_size: int = 8
    runtime: dict[str, Any] = field(default_factory=dict)

    def call_params(self) -> dict[str, Any]:
        """What `process` receives: the hashed parameters, runtime settings that cannot change
        the output (cache folder, threads, timeout), and the parameter hash."""
        return {**self.params, **self.runtime, "params_hash": self.params_hash}

    def schema_versions(self) -> dict[str, int]:
        """The schema version this code writes for each output kind."""
        return {kind: schemas.schema_version(kind) for kind in self.outputs}

    @property
    def params_hash(self) -> str:
        """Hash of what fixes the output: the stage, its parameters and its output schema
        versions, so a schema bump makes new units rather than keeping old-version shards."""
        text = json.dumps(
            {"stage": self.name, "params": self.params, "schemas": self.schema_versions()},
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class Unit:
    """A run of inputs that becomes exactly one shard of each output kind; `index` is its place
    in the current plan (the order of the manifest), `key` what it is."""

    index: int
    key: str
    items: tuple[InputItem, ...]

    @property
    def shard_name(self) -> str:
        """The shard's file name: from the key, so it does not move when the plan grows."""
        return f"part-{self.key[:16]}.parquet"


def starts_unit(source: str, shard_size: int) -> bool:
    """Whether the input named `source` begins a new unit: true for one name in `shard_size`,
    by a hash of the name (not of the content, so editing a mesh keeps the cuts)."""
    if shard_size < 1:
        raise ValueError(f"--shard-size must be at least 1, got {shard_size}")
    digest = hashlib.sha256(f"popout.unit-start\0{source}".encode()).digest()
    return int.from_bytes(digest[:8], "big") % shard_size == 0


def unit_key(stage: Stage, items: tuple[InputItem, ...]) -> str:
    """Hash of a unit's inputs (names, content hashes, metadata) and the stage's
    `params_hash`."""
    digest = hashlib.sha256(stage.params_hash.encode())
    for item in items:
        extra = json.dumps(item.extra, sort_keys=True, default=str)
        digest.update(f"{item.source}\0{item.sha256}\0{extra}\0".encode())
    return digest.hexdigest()


def plan_units(stage: Stage, items: list[InputItem]) -> list[Unit]:
    """Inputs in source order, cut before every input that `starts_unit`: adding an input
    changes only the unit it joins (or the two halves of it, when the new input starts a
    unit); removing one changes only its unit (merged into the one before, when it started
    its unit)."""
    batches: list[list[InputItem]] = []
    for item in sorted(items, key=lambda item: item.source):
        if not batches or starts_unit(item.source, stage.shard_size):
            batches.append([])
        batches[-1].append(item)
    return [Unit(index, unit_key(stage, tuple(batch)), tuple(batch))
            for index, batch in enumerate(batches)]
