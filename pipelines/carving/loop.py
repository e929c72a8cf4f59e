"""Training the carving classifier (`train carving`) with the shared epoch loop.

The examples (every train and val row's Delaunay tets, features and inside labels) are built
once into `OUT/examples/` and held in memory. The run directory is every trainer's: `last.pt`
(epoch ends, every `checkpoint_every` steps, on SIGINT/SIGTERM and at `max_steps`), `best.pt`
(lowest validation loss), `metrics.csv`. An epoch's batch order follows from the seed and the
epoch, so a resumed run skips the batches it already took and ends where an unbroken one does.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional

from pipelines.carving.classifier import (
    CarvingNet,
    load_carving_checkpoint,
    save_carving_checkpoint,
)
from pipelines.carving.config import CarvingModelConfig, CarvingTrainConfig
from pipelines.carving.examples import build_examples, load_examples
from pipelines.laplacian.checkpoints import check_same_config
from pipelines.trainer.control import (
    Progress,
    TrainSummary,
    restore_run,
    resume_checkpoint,
    resume_state,
    rng_state,
)
from pipelines.trainer.fit import Run, fit
from pipelines.trainer.metrics_log import MetricsLog, phase_writer
from pipelines.trainer.run_options import RunOptions

TERMS = ("loss", "accuracy")
LOG_FIELDS = ("epoch", "step", "phase", *TERMS, "lr", "tets_per_s", "elapsed_s")
_EVAL_BATCH = 1 << 16


def carving_terms(model: CarvingNet, features: torch.Tensor,
                  labels: torch.Tensor) -> dict[str, torch.Tensor]:
    """Binary cross-entropy of the inside logits and the share of tets on the right side."""
    logits = model(features)
    return {"loss": functional.binary_cross_entropy_with_logits(logits, labels),
            "accuracy": ((logits > 0) == (labels > 0.5)).float().mean()}


@torch.no_grad()
def evaluate_carving(model: CarvingNet, features: torch.Tensor,
                     labels: torch.Tensor) -> dict[str, float]:
    """Loss and accuracy over every tet of a split."""
    model.eval()
    sums = dict.fromkeys(TERMS, 0.0)
    for start in range(0, len(labels), _EVAL_BATCH):
        part = slice(start, start + _EVAL_BATCH)
        terms = carving_terms(model, features[part], labels[part])
        for key, value in terms.items():
            sums[key] += float(value) * len(labels[part])
    return {key: value / max(len(labels), 1) for key, value in sums.items()}


def _examples(shards: Sequence[Path], split: str, out: Path,
              progress: bool) -> tuple[torch.Tensor, torch.Tensor]:
    files = build_examples(list(shards), split, out / "examples" / split, progress=progress)
    if not files:
        return torch.zeros(0), torch.zeros(0)
    X, y = load_examples(files)
    return torch.from_numpy(X), torch.from_numpy(y.astype(np.float32))


def train_carving(shards: Sequence[Path], out: Path, model_config: CarvingModelConfig,
                  config: CarvingTrainConfig, options: RunOptions | None = None) -> TrainSummary:
    """Train (or resume) the carving classifier on the tets of the shard folders' train rows,
    validated on their val rows; see the module docstring for the run directory."""
    options = options or RunOptions()
    missing = [str(folder) for folder in shards if not Path(folder).is_dir()]
    if missing:
        raise ValueError(f"no shard folder at {', '.join(missing)}; pass DATA/supervision "
                         "folders written by `datagen supervise`")
    out = Path(out)
    checkpoint = resume_checkpoint(out, options.resume, load_carving_checkpoint)
    if checkpoint is not None:
        check_same_config(checkpoint["model_config"], model_config, "carving model",
                          out / "last.pt")
        check_same_config(checkpoint["train_config"], config, "carving training",
                          out / "last.pt")
    features, labels = _examples(shards, "train", out, options.progress)
    if len(labels) == 0:
        raise ValueError(f"no train rows in {[str(s) for s in shards]}")
    val_features, val_labels = _examples(shards, "val", out, options.progress)
    steps_per_epoch = -(-len(labels) // config.batch_size)

    torch.manual_seed(config.seed)
    model = CarvingNet(model_config)
    model.set_standardization(features)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr,
                                  weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.lr,
                                                   total_steps=config.epochs * steps_per_epoch)
    progress = Progress()
    if checkpoint is not None:
        progress = restore_run(checkpoint, model, optimizer, schedule, checkpoint["rng"])
    log = MetricsLog(out, progress.global_step if checkpoint else None, enabled=True,
                     columns=LOG_FIELDS)
    write = phase_writer(log, progress, optimizer, "tets_per_s", config.batch_size)

    def save(path: Path) -> None:
        save_carving_checkpoint(path, {
            "model_config": model_config.to_json(), "train_config": config.to_json(),
            "model": model.state_dict(), **resume_state(optimizer, schedule, progress),
            "rng": rng_state()})

    def batches(epoch: int, skip: int) -> list[torch.Tensor]:
        order = torch.Generator().manual_seed(config.seed * 1_000_003 + epoch)
        return list(torch.randperm(len(labels), generator=order).split(config.batch_size))[skip:]

    def step(batch: torch.Tensor) -> dict[str, float]:
        model.train()
        terms = carving_terms(model, features[batch], labels[batch])
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        optimizer.step()
        schedule.step()
        return {key: float(value.detach()) for key, value in terms.items()}

    def validate(epoch: int) -> dict[str, float]:
        return evaluate_carving(model, val_features, val_labels)

    run = Run(config.epochs, steps_per_epoch, batches, step,
              validate if len(val_labels) else None, save, write, shown=TERMS)
    summary = fit(run, progress, out, options)
    log.close()
    return summary
