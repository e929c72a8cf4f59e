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

import torch

import schemas
from pipelines.reconstruction.config import ReconModelConfig
from pipelines.reconstruction.model import ReconModel

RECON_FORMAT = 1
KIND = "reconstructor"


def save_recon_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write `state` with the format markers atomically (temporary name, then rename)."""
    with schemas.atomic_path(Path(path)) as partial:
        torch.save({"format": RECON_FORMAT, "kind": KIND, **state}, partial)


def load_recon_checkpoint(path: Path) -> dict[str, Any]:
    """Read a reconstructor checkpoint weights-only; a one-line ValueError for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no reconstructor checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        raise ValueError(f"{path} is not a readable reconstructor checkpoint "
                         f"({type(exc).__name__} from torch.load); give a RUN/best.pt or "
                         "RUN/last.pt that `train recon` wrote") from exc
    if not isinstance(state, dict) or state.get("kind") != KIND \
            or state.get("format") != RECON_FORMAT:
        raise ValueError(f"{path} is not a reconstructor checkpoint (format {RECON_FORMAT}) "
                         "written by `train recon`")
    return state


def model_from_state(state: dict[str, Any]) -> ReconModel:
    """The model a checkpoint holds, in eval mode on the CPU."""
    model = ReconModel(ReconModelConfig.from_dict(json.loads(state["model_config"])))
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:  # torch lists every mismatched tensor on many lines
        raise ValueError("the checkpoint's weights do not fit this version's reconstructor ("
                         f"{str(exc).splitlines()[0]}); retrain it with `train recon`") from exc
    return model.eval()
