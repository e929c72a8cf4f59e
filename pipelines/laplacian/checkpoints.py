"""Laplacian-network checkpoint files: writing, weights-only reading, format and config checks.

A checkpoint is a dict of tensors, numbers and strings only, so it loads with
`torch.load(weights_only=True)`: `format` (CHECKPOINT_FORMAT), `model_config` and
`train_config` (JSON), `model` (the state dict) and, from training, `optimizer`, `schedule`,
`progress` and `rng` (RNG states as byte tensors).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol

import torch

import schemas

CHECKPOINT_FORMAT = 1


class JsonConfig(Protocol):
    """A config that a checkpoint stores as JSON (ModelConfig, TrainConfig)."""

    def to_json(self) -> str:
        """The config as a JSON string."""
        ...

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> JsonConfig:
        """The config from a dict of its field values."""
        ...


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write `state` and the format marker atomically (temporary name, then rename)."""
    with schemas.atomic_path(Path(path)) as partial:
        torch.save({"format": CHECKPOINT_FORMAT, **state}, partial)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint with weights-only unpickling; a clear error for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        # torch's own messages run to several lines and suggest unsafe loading: name the type.
        raise ValueError(f"{path} is not a readable Laplacian-network checkpoint "
                         f"({type(exc).__name__} from torch.load); give a RUN/best.pt or "
                         "RUN/last.pt that `train` wrote") from exc
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a Laplacian-network checkpoint (format "
                         f"{CHECKPOINT_FORMAT})")
    return state


def check_same_config(saved_json: str, current: JsonConfig, what: str, path: Path) -> None:
    """Raise ValueError naming the fields where a checkpoint's config differs from `current`."""
    now = json.loads(current.to_json())
    # Through from_dict, a field added after the checkpoint was written gets the value that
    # the checkpoint's code used.
    saved = json.loads(type(current).from_dict(json.loads(saved_json)).to_json())
    differ = sorted(k for k in saved.keys() | now.keys() if saved.get(k) != now.get(k))
    if differ:
        detail = ", ".join(f"{k}: {saved.get(k)} in the checkpoint vs {now.get(k)}" for k in differ)
        raise ValueError(f"{path} comes from another {what} config ({detail}); resume with the "
                         f"same settings or train into a new --out")
