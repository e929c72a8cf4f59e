"""Reconstructor checkpoint files: weights-only, with their configs, checked on reading.

A checkpoint is a dict of tensors, numbers and strings only (it loads with
`torch.load(weights_only=True)`): `format` and `kind` (RECON_FORMAT, "reconstructor"),
`model_config` and `train_config` (JSON), `model` (the state dict) and, from training,
`optimizer`, `schedule`, `progress` and `rng`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torch import nn

from pipelines.checkpoint_files import CheckpointKind, load_state, save_state
from pipelines.reconstruction.config import LayeredModelConfig, ReconModelConfig
from pipelines.reconstruction.layered_model import LayeredModel
from pipelines.reconstruction.model import ReconModel

# The reconstructors by the `model` field of their model config (PIFu checkpoints written
# before the field existed have none).
MODELS: dict[str, tuple[type, type[nn.Module]]] = {
    "layers": (LayeredModelConfig, LayeredModel),
    "pifu": (ReconModelConfig, ReconModel),
}

RECON_FORMAT = 1
RECON_KIND = CheckpointKind("reconstructor", "`train recon`",
                            {"format": RECON_FORMAT, "kind": "reconstructor"})


def save_recon_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write `state` with the format markers atomically (temporary name, then rename)."""
    save_state(path, state, RECON_KIND)


def load_recon_checkpoint(path: Path) -> dict[str, Any]:
    """Read a reconstructor checkpoint weights-only; a one-line ValueError for anything else."""
    return load_state(path, RECON_KIND)


def model_name(state: dict[str, Any]) -> str:
    """Which reconstructor ("layers" or "pifu") a checkpoint holds."""
    return json.loads(state["model_config"]).get("model", "pifu")


def model_config_from_state(state: dict[str, Any]) -> Any:
    """The model config of a checkpoint, of its reconstructor's config class."""
    values = json.loads(state["model_config"])
    name = values.get("model", "pifu")
    if name not in MODELS:
        raise ValueError(f"the checkpoint holds an unknown reconstructor {name!r}")
    return MODELS[name][0].from_dict(values)


def model_from_state(state: dict[str, Any]) -> nn.Module:
    """The model a checkpoint holds, in eval mode on the CPU."""
    config = model_config_from_state(state)
    model = MODELS[config.model][1](config)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:  # torch lists every mismatched tensor on many lines
        raise ValueError("the checkpoint's weights do not fit this version's reconstructor ("
                         f"{str(exc).splitlines()[0]}); retrain it with `train recon`") from exc
    return model.eval()
