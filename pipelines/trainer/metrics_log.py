"""The metrics of a run: rows of `metrics.csv` and, where TensorBoard is installed, scalars."""

from __future__ import annotations

import contextlib
import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from pipelines.trainer.control import Progress

LOG_FIELDS = ("epoch", "step", "phase", "loss", "loss_L", "loss_W", "loss_M", "edge_acc", "lr",
              "shapes_per_s", "elapsed_s", "loss_action")


class MetricsLog:
    """Rows of `metrics.csv` (and TensorBoard scalars where it is installed), rank 0 only.

    On resume, rows logged after the checkpoint's step are dropped so that the file reads as
    one uninterrupted run.
    """

    def __init__(self, out: Path, resume_step: int | None, enabled: bool,
                 columns: tuple[str, ...] = LOG_FIELDS) -> None:
        self.enabled, self.columns = enabled, columns
        self.path = out / "metrics.csv"
        self.tensorboard = None
        if not enabled:
            return
        kept: list[dict[str, str]] = []
        if resume_step is not None and self.path.exists():
            with open(self.path, newline="") as handle:
                kept = [r for r in csv.DictReader(handle) if int(r["step"]) <= resume_step]
        with open(self.path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, self.columns)
            writer.writeheader()
            writer.writerows(kept)
        with contextlib.suppress(ImportError):
            from torch.utils.tensorboard import SummaryWriter

            self.tensorboard = SummaryWriter(str(out / "tensorboard"))

    def write(self, row: dict[str, Any]) -> None:
        """Append one row (fields of `columns`; missing ones stay empty)."""
        if not self.enabled:
            return
        with open(self.path, "a", newline="") as handle:
            csv.DictWriter(handle, self.columns).writerow({k: row.get(k, "")
                                                           for k in self.columns})
        if self.tensorboard is not None:
            for key, value in row.items():
                if isinstance(value, float) and key not in ("epoch", "step"):
                    self.tensorboard.add_scalar(f"{row['phase']}/{key}", value, row["step"])

    def close(self) -> None:
        """Flush and close the TensorBoard writer, if any."""
        if self.tensorboard is not None:
            self.tensorboard.close()


def phase_writer(log: MetricsLog, progress: Progress, optimizer: torch.optim.Optimizer,
                 rate: str, batch_size: int) -> Callable[[str, dict[str, float], float], None]:
    """The `write` of a `pipelines.trainer.fit.Run`: a row of `log` per phase with the epoch,
    step, terms and seconds since this call; train rows add the learning rate and `rate`,
    the items per second (steps per second x `batch_size`)."""
    started = time.perf_counter()

    def write(phase: str, terms: dict[str, float], steps_per_s: float) -> None:
        timing = {} if phase == "val" else {"lr": optimizer.param_groups[0]["lr"],
                                            rate: steps_per_s * batch_size}
        log.write({"epoch": progress.epoch, "step": progress.global_step, "phase": phase,
                   **terms, **timing, "elapsed_s": time.perf_counter() - started})

    return write
