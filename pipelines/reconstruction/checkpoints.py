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

from pipelines.checkpoint_files import CheckpointKind, load_state, save_state
from pipelines.reconstruction.config import ReconModelConfig
from pipelines.reconstruction.model import ReconModel

RECON_FORMAT = 1
RECON_KIND = CheckpointKind("reconstructor", "`train recon`",
                            {"format": RECON_FORMAT, "kind": "reconstructor"})


def save_recon_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write `state` with the format markers atomically (temporary name, then rename)."""
    save_state(path, state, RECON_KIND)


def load_recon_checkpoint(path: Path) -> dict[str, Any]:
    """Read a reconstructor checkpoint weights-only; a one-line ValueError for anything else."""
    return load_state(path, RECON_KIND)


def model_from_state(state: dict[str, Any]) -> ReconModel:
    """The model a checkpoint holds, in eval mode on the CPU."""
    model = ReconModel(ReconModelConfig.from_dict(json.loads(state["model_config"])))
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:  # torch lists every mismatched tensor on many lines
        raise ValueError("the checkpoint's weights do not fit this version's reconstructor ("
                         f"{str(exc).splitlines()[0]}); retrain it with `train recon`") from exc
    return model.eval()
