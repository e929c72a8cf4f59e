"""Run control shared by the training loops: where a run stands and what it returns, RNG
state capture, opening and restoring a run's checkpoint, deterministic kernels, stopping
cleanly on SIGINT/SIGTERM, and the end of an epoch (last.pt, best.pt)."""

from __future__ import annotations

import contextlib
import math
import signal
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch


@dataclass
class Progress:
    """Where a run stands: the epoch being trained, batches of it done, steps done in all."""

    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    best_val: float = math.inf
    world_size: int = 1


@dataclass
class TrainSummary:
    """What a training loop returns: final progress, the last logged metrics and why it ended."""

    progress: Progress
    train: dict[str, float] = field(default_factory=dict)
    val: dict[str, float] = field(default_factory=dict)
    stopped_early: bool = False


def rng_state() -> dict[str, Any]:
    """The torch (and CUDA) RNG states, for a checkpoint."""
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore states taken by `rng_state`."""
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def resume_checkpoint(out: Path, resume: bool,
                      load: Callable[[Path], dict[str, Any]]) -> dict[str, Any] | None:
    """The run folder's `last.pt` read by `load` when resuming, else None; a one-line
    ValueError when the folder already holds one and `resume` is off."""
    last = out / "last.pt"
    if last.exists() and not resume:
        raise ValueError(f"{out} already holds a checkpoint; pass --resume to continue it or "
                         "choose another --out")
    return load(last) if resume else None


def resume_state(optimizer: torch.optim.Optimizer,
                    schedule: torch.optim.lr_scheduler.LRScheduler,
                    progress: Progress) -> dict[str, Any]:
    """The entries a run resumes from besides its weights: optimizer, schedule and progress."""
    return {"optimizer": optimizer.state_dict(), "schedule": schedule.state_dict(),
            "progress": asdict(progress)}


def restore_run(checkpoint: dict[str, Any], model: torch.nn.Module,
                optimizer: torch.optim.Optimizer,
                schedule: torch.optim.lr_scheduler.LRScheduler,
                rng: dict[str, Any]) -> Progress:
    """Load a checkpoint's weights, optimizer and schedule into a run's objects and restore
    the RNG states `rng` (this process's, from the checkpoint); the run's progress."""
    model.load_state_dict(checkpoint["model"])
    optimizer.load_state_dict(checkpoint["optimizer"])
    schedule.load_state_dict(checkpoint["schedule"])
    set_rng_state(rng)
    return Progress(**checkpoint["progress"])


@contextlib.contextmanager
def deterministic(enabled: bool) -> Iterator[None]:
    """Deterministic kernels for the duration of a run, restoring the caller's setting."""
    before = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(enabled, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before, warn_only=warn_only)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[dict[str, bool]]:
    """Turn SIGINT/SIGTERM into a flag checked between steps, so a stop never lands inside an
    optimizer update (outside the main thread, signals stay as they are)."""
    flag = {"stop": False}

    def request_stop(signum: int, frame: Any) -> None:
        flag["stop"] = True

    previous = {}
    with contextlib.suppress(ValueError):
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, request_stop)
    try:
        yield flag
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def close_epoch(progress: Any, score: float, save: Callable[[Path], None], last: Path,
                best: Path) -> None:
    """Move `progress` (with epoch, step_in_epoch and best_val) past a finished epoch, save
    `last`, and save `best` too when `score` beats the best so far."""
    progress.epoch += 1
    progress.step_in_epoch = 0
    improved = score < progress.best_val
    if improved:
        progress.best_val = score
    save(last)
    if improved:
        save(best)
