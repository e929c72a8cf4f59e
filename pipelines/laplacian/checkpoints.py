"""Laplacian-network checkpoint files: writing, weights-only reading, format and config checks.

A checkpoint is a dict of tensors, numbers and strings only, so it loads with
`torch.load(weights_only=True)`: `format` (CHECKPOINT_FORMAT) and `kind` ("laplacian"; files
written before checkpoints named their kind have none, and are read as this kind),
`model_config` and `train_config` (JSON), `model` (the state dict) and, from training,
`optimizer`, `schedule`, `progress` and `rng` (RNG states as byte tensors).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from pipelines.checkpoint_files import CheckpointKind, load_state, save_state

CHECKPOINT_FORMAT = 1
LAPLACIAN_KIND = CheckpointKind("Laplacian-network", "`train`",
                                {"format": CHECKPOINT_FORMAT, "kind": "laplacian"},
                                unnamed_ok=True)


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
    save_state(path, state, LAPLACIAN_KIND)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint with weights-only unpickling; a clear error for anything else."""
    return load_state(path, LAPLACIAN_KIND)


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


def initial_weights(path: Path, model_config: JsonConfig,
                    load: Callable[[Path], dict[str, Any]], what: str) -> dict[str, Any]:
    """The weights of the checkpoint a fine-tuning run starts from (`load` reads its kind),
    checked to fit `model_config`."""
    state = load(path)
    check_same_config(state["model_config"], model_config, what, path)
    return state["model"]
