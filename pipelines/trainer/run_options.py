"""How a training run executes (device, workers, resumption, checkpoints, logging), for
every trainer; none of it changes what a run learns."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from schemas.options import OPTION_KEY, Option, option


@dataclass(frozen=True)
class RunOptions:
    """How a run executes, none of which changes what it learns.

    Attributes
    ----------
    device
        "cpu" or "cuda" (under torchrun each rank takes GPU LOCAL_RANK).
    workers
        DataLoader worker processes per rank.
    plan_in_workers
        With workers, compute the encoder's sampling plan (FPS, kNN) in them.
    resume
        Continue from `last.pt` of the run directory.
    max_steps
        Stop (saving `last.pt`) once this many steps are done in total.
    checkpoint_every, log_every
        Steps between `last.pt` writes (0: only at epoch ends) and between CSV train rows.
    progress
        Show a progress bar.
    deterministic
        Use PyTorch's deterministic kernels (some CPU scatter-adds race across threads
        otherwise); ops that have none only warn.
    """

    device: str = field(default="cpu", metadata=option(
        "where to train; under torchrun each rank takes GPU LOCAL_RANK", choices=("cpu", "cuda")))
    workers: int = field(default=0, metadata=option("data-loading processes per rank"))
    plan_in_workers: bool = field(default=True, metadata=option(
        "compute the encoder's FPS/kNN plan in the training process"))
    resume: bool = field(default=False, metadata=option(
        "continue the run in --out exactly where its last.pt left it"))
    max_steps: int | None = field(default=None, metadata=option(
        "stop (saving last.pt) after this many steps"))
    checkpoint_every: int = field(default=0, metadata=option(
        "steps between last.pt writes besides epoch ends (0: epoch ends)"))
    log_every: int = field(default=10, metadata=option("steps between CSV train rows"))
    progress: bool = field(default=True, metadata=option("no progress bar"))
    deterministic: bool = True


def run_specs_without(*names: str) -> dict[str, Option]:
    """RunOptions' flags less `names`: for a trainer to which those mean nothing."""
    return {f.name: f.metadata[OPTION_KEY] for f in fields(RunOptions)
            if OPTION_KEY in f.metadata and f.name not in names}
