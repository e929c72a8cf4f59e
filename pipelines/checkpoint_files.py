"""Weights-only checkpoint files, for every network of the project: written atomically with
the markers of their kind, read with `torch.load(weights_only=True)`, and any other file (a
foreign pickle, a damaged or partial download, another kind's checkpoint) a one-line error
that says what to pass instead."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

import schemas


@dataclass(frozen=True)
class CheckpointKind:
    """What marks a checkpoint as one network's (`markers`, stored in the file's dict), its
    name in errors, and the command that writes it."""

    name: str
    writer: str
    markers: dict[str, Any] = field(default_factory=dict)


def save_state(path: Path, state: dict[str, Any], kind: CheckpointKind) -> None:
    """Write `state` and the kind's markers atomically (temporary name, then rename)."""
    with schemas.atomic_path(Path(path)) as partial:
        torch.save({**kind.markers, **state}, partial)


def load_state(path: Path, kind: CheckpointKind) -> dict[str, Any]:
    """The state dict of a checkpoint of `kind`; ValueError (one line) for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no {kind.name} checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        # torch's own messages run to several lines and suggest unsafe loading: name the type.
        raise ValueError(f"{path} is not a readable {kind.name} checkpoint "
                         f"({type(exc).__name__} from torch.load); give a RUN/best.pt or "
                         f"RUN/last.pt that {kind.writer} wrote") from exc
    if not isinstance(state, dict) or any(state.get(k) != v for k, v in kind.markers.items()):
        marks = ", ".join(f"{k} {v}" for k, v in kind.markers.items())
        raise ValueError(f"{path} is not a {kind.name} checkpoint ({marks}) written by "
                         f"{kind.writer}")
    return state
