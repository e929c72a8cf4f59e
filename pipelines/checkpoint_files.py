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

KIND_KEY = "kind"


@dataclass(frozen=True)
class CheckpointKind:
    """What marks a checkpoint as one network's (`markers`, stored in the file's dict; they
    name the kind under KIND_KEY, so one network's file is never read as another's), its name
    in errors, and the command that writes it. `unnamed_ok` accepts files without KIND_KEY:
    those written before checkpoints named their kind."""

    name: str
    writer: str
    markers: dict[str, Any] = field(default_factory=dict)
    unnamed_ok: bool = False

    def __post_init__(self) -> None:
        if KIND_KEY not in self.markers:
            raise TypeError(f"the {self.name} checkpoint kind must name itself in its "
                            f"markers under {KIND_KEY!r}")

    def mismatch(self, state: Any) -> str | None:
        """Why `state` (a loaded file) is not a checkpoint of this kind, or None when it is."""
        if not isinstance(state, dict):
            return "not a checkpoint dict"
        named = state.get(KIND_KEY, self.markers[KIND_KEY] if self.unnamed_ok else None)
        if named != self.markers[KIND_KEY]:
            return f"it is a {named} checkpoint" if isinstance(named, str) else "no kind marker"
        wrong = [k for k, v in self.markers.items() if k != KIND_KEY and state.get(k) != v]
        return ", ".join(f"{k} {state.get(k)} instead of {self.markers[k]}"
                         for k in wrong) or None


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
    problem = kind.mismatch(state)
    if problem is not None:
        raise ValueError(f"{path} is not a {kind.name} checkpoint ({problem}); give one that "
                         f"{kind.writer} wrote")
    return state
