"""The epoch loop every trainer runs: steps, logging, checkpoints, stopping, validation.

A trainer describes one network's run as a `Run` (its step, its evaluation, how it saves and
logs) and `fit` drives it from where its `Progress` stands: a resumed run skips the batches of
the current epoch already done, writes `last.pt` every `checkpoint_every` steps, at epoch ends,
on SIGINT/SIGTERM and at `max_steps`, and `best.pt` at the epoch with the lowest validation
loss (training loss without a validation split).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from pipelines.trainer.control import (
    Progress,
    TrainSummary,
    close_epoch,
    deterministic,
    stop_on_signals,
)
from pipelines.trainer.run_options import RunOptions


@dataclass(frozen=True)
class Run:
    """One network's run as `fit` needs it.

    Attributes
    ----------
    epochs, steps_per_epoch
        The schedule's length.
    batches
        The training batches of an epoch after its first `skip` (epoch, skip) -> iterable.
    step
        One optimizer step on a batch; returns its terms as floats ("loss" among them).
    evaluate
        The validation terms after an epoch (None: no validation split).
    save
        Write a checkpoint of the whole run state to a path.
    log
        Write one row of the metrics log (phase, terms and timing).
    shown
        Terms shown on the progress bar.
    stop
        Whether to stop now, given the signal flag (a distributed run asks every rank).
    """

    epochs: int
    steps_per_epoch: int
    batches: Callable[[int, int], Iterable[Any]]
    step: Callable[[Any], dict[str, float]]
    evaluate: Callable[[int], dict[str, float]] | None
    save: Callable[[Path], None]
    log: Callable[[str, dict[str, float], float], None]
    shown: tuple[str, ...] = ("loss",)
    stop: Callable[[bool], bool] = bool


def fit(run: Run, progress: Progress, out: Path, options: RunOptions,
        show_progress: bool = True) -> TrainSummary:
    """Train from `progress` to the last epoch, or until stopped (see the module docstring)."""
    last, best = out / "last.pt", out / "best.pt"
    summary = TrainSummary(progress)
    with stop_on_signals() as flag, deterministic(options.deterministic):
        while progress.epoch < run.epochs:
            bar = tqdm(total=run.steps_per_epoch, initial=progress.step_in_epoch,
                       desc=f"epoch {progress.epoch + 1}/{run.epochs}",
                       disable=not (options.progress and show_progress), dynamic_ncols=True)
            sums: dict[str, float] = {}
            count, tick = 0, time.perf_counter()
            for batch in run.batches(progress.epoch, progress.step_in_epoch):
                terms = run.step(batch)
                progress.step_in_epoch += 1
                progress.global_step += 1
                for key, value in terms.items():
                    sums[key] = sums.get(key, 0.0) + value
                count += 1
                bar.update(1)
                bar.set_postfix({name: f"{terms[name]:.4f}" for name in run.shown
                                 if name in terms})
                if progress.global_step % options.log_every == 0:
                    summary.train = _log_train(run, sums, count, tick)
                    sums, count, tick = {}, 0, time.perf_counter()
                if options.checkpoint_every and \
                        progress.global_step % options.checkpoint_every == 0:
                    run.save(last)
                if run.stop(flag["stop"]) or (options.max_steps is not None
                                              and progress.global_step >= options.max_steps):
                    bar.close()
                    run.save(last)
                    summary.stopped_early = True
                    return summary
            bar.close()
            if count:
                summary.train = _log_train(run, sums, count, tick)
            if run.evaluate is not None:
                summary.val = run.evaluate(progress.epoch)
                run.log("val", summary.val, math.nan)
            score = summary.val.get("loss", summary.train.get("loss", math.inf))
            close_epoch(progress, score, run.save, last, best)
    return summary


def _log_train(run: Run, sums: dict[str, float], count: int, tick: float) -> dict[str, float]:
    """Log the mean terms of the last `count` steps; returns them."""
    means = {key: value / count for key, value in sums.items()}
    run.log("train", means, count / max(time.perf_counter() - tick, 1e-9))
    return means
