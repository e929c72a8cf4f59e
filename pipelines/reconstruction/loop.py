"""Training a reconstructor from `datagen render` shards (`train recon`), on one device.

Both reconstructors share this loop; a `Recipe` says what differs: the model, what a view
becomes (`ViewExamples`), the loss and its logged terms.

The run directory and its habits are the Laplacian trainer's: `last.pt` (every
`checkpoint_every` steps, at epoch ends, on SIGINT/SIGTERM and at `max_steps`), `best.pt`
(lowest validation loss, or training loss without a validation split), `metrics.csv`.
Checkpoints are weights-only; resuming restores parameters, optimizer, schedule, RNG state and
the position in the epoch's fixed batch order, so a resumed run ends with the same parameters
as one that never stopped (bit for bit on the CPU).

PIFu's loss is its occupancy term (binary cross-entropy on every stack's logits, intermediate
supervision) plus `lambda_texture` times Tex-PIFu's L1 on RGB at the texture points, whose
gradient stops at the shape features. The layered model's is `layer_loss.layer_loss`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional
from torch.utils.data import DataLoader

from pipelines.laplacian.checkpoints import check_same_config, initial_weights
from pipelines.reconstruction.checkpoints import load_recon_checkpoint, save_recon_checkpoint
from pipelines.reconstruction.config import (
    LayeredModelConfig,
    LayeredTrainConfig,
    ReconModelConfig,
    ReconTrainConfig,
)
from pipelines.reconstruction.data import (
    PointDraws,
    PointExamples,
    ReconBatch,
    ReconStream,
    ViewExamples,
)
from pipelines.reconstruction.layer_loss import layer_loss
from pipelines.reconstruction.layer_targets import LayerExamples
from pipelines.reconstruction.layered_model import LayeredModel
from pipelines.reconstruction.model import ReconModel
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

RUN_LOG_FIELDS = ("epoch", "step", "phase")
TIMING_LOG_FIELDS = ("lr", "views_per_s", "elapsed_s")


def recon_loss(model: ReconModel, batch: ReconBatch, config: ReconTrainConfig,
               generator: torch.Generator | None = None) -> dict[str, Tensor]:
    """Loss terms of a batch and the occupancy IoU of the last stack at its query points."""
    features = model.encode(batch.images)
    logits = model.occupancy_logits(features, batch.points)
    target = batch.occupancy.expand_as(logits)
    occupancy = functional.binary_cross_entropy_with_logits(logits, target)
    texture = (model.colours(features, batch.surface) - batch.colours).abs().mean()
    inside, truth = logits[-1].detach() > 0, batch.occupancy > 0.5
    union = (inside | truth).sum()
    iou = (inside & truth).sum() / union if union > 0 else torch.ones(())
    return {"loss": occupancy + config.lambda_texture * texture, "loss_occupancy": occupancy,
            "loss_texture": texture, "iou": iou.float()}


@dataclass(frozen=True)
class Recipe:
    """What one reconstructor brings to the shared loop: its model, its examples, its loss
    (model, batch, train config, generator of the loss's own draws) and the terms it logs."""

    build: Callable[[Any], nn.Module]
    examples: Callable[[Any, Any, float], ViewExamples]
    loss: Callable[[nn.Module, Any, Any, torch.Generator], dict[str, Tensor]]
    terms: tuple[str, ...]


def _point_examples(model_config: ReconModelConfig, config: ReconTrainConfig,
                    jitter: float) -> PointExamples:
    draws = PointDraws(config.query_points, config.surface_points, config.surface_jitter,
                       jitter)
    return PointExamples(model_config.image_size, model_config.crop_margin, draws)


def _layer_examples(model_config: LayeredModelConfig, config: LayeredTrainConfig,
                    jitter: float) -> LayerExamples:
    return LayerExamples(model_config.image_size, model_config.crop_margin,
                         model_config.output_size, jitter)


RECIPES: dict[type, Recipe] = {
    ReconModelConfig: Recipe(ReconModel, _point_examples, recon_loss,
                             ("loss", "loss_occupancy", "loss_texture", "iou")),
    LayeredModelConfig: Recipe(LayeredModel, _layer_examples, layer_loss,
                               ("loss", "loss_depth", "loss_hit", "loss_gradient",
                                "loss_chamfer", "loss_albedo", "loss_relief", "iou")),
}


def _loss_generator(seed: int, step: int) -> torch.Generator:
    """The loss's own draws for one step (fixed by seed and step, so a resumed run repeats
    them)."""
    return torch.Generator().manual_seed(seed * 1_000_003 + step)


@torch.no_grad()
def evaluate_recon(model: nn.Module, recipe: Recipe, loader: DataLoader, config: Any,
                   device: torch.device) -> dict[str, float]:
    """Loss terms and IoU averaged over a split's views."""
    model.eval()
    sums: dict[str, float] = {}
    views = 0
    for position, batch in enumerate(loader):
        batch = batch.to(device)
        terms = recipe.loss(model, batch, config, _loss_generator(config.seed, position))
        for key, value in terms.items():
            sums[key] = sums.get(key, 0.0) + float(value) * len(batch.sample_ids)
        views += len(batch.sample_ids)
    return {k: v / max(views, 1) for k, v in sums.items()}


def _streams(shards: Path | Sequence[Path], recipe: Recipe, model_config: Any,
             config: Any) -> tuple[ReconStream, ReconStream | None]:
    common = dict(render_dirs=shards, batch_size=config.batch_size, seed=config.seed,
                  views=config.views, max_elevation=config.max_elevation)
    train_stream = ReconStream(split="train", shuffle=True, shuffle_buffer=config.shuffle_buffer,
                               examples=recipe.examples(model_config, config,
                                                        config.crop_jitter), **common)
    if train_stream.index.n_views == 0:
        raise ValueError(f"no {config.views} train views in {shards} (render with "
                         "`--projection orthographic`, or train with --views all)")
    val_stream = ReconStream(split="val", shuffle=False,
                             examples=recipe.examples(model_config, config, 0.0), **common)
    return train_stream, val_stream if val_stream.index.n_views else None


def _loader(stream: ReconStream, options: RunOptions) -> DataLoader:
    return DataLoader(stream, batch_size=None, num_workers=options.workers,
                      pin_memory=options.device == "cuda")


def _step(model: nn.Module, recipe: Recipe, optimizer: torch.optim.Optimizer,
          schedule: torch.optim.lr_scheduler.LRScheduler, batch: Any, config: Any,
          step: int) -> dict[str, float]:
    """One optimizer step; returns the batch's terms as floats."""
    model.train()
    terms = recipe.loss(model, batch, config, _loss_generator(config.seed, step))
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    if config.grad_clip > 0:
        nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
    optimizer.step()
    schedule.step()
    return {key: float(value.detach()) for key, value in terms.items()}


def train_recon(shards: Path | Sequence[Path], out: Path, model_config: Any, config: Any,
                options: RunOptions | None = None) -> TrainSummary:
    """Train (or resume) the reconstructor `model_config` names (PIFu's or the layered
    model's config) on the views of one or more `DATA/render` folders; see the module
    docstring for the run directory."""
    recipe = RECIPES[type(model_config)]
    options = options or RunOptions()
    out, device = Path(out), torch.device(options.device)
    checkpoint = resume_checkpoint(out, options.resume, load_recon_checkpoint)
    if checkpoint is not None:
        check_same_config(checkpoint["model_config"], model_config, "reconstructor model",
                          out / "last.pt")
        check_same_config(checkpoint["train_config"], config, "reconstructor training",
                          out / "last.pt")
    train_stream, val_stream = _streams(shards, recipe, model_config, config)
    out.mkdir(parents=True, exist_ok=True)
    steps_per_epoch = train_stream.batches_per_epoch()

    torch.manual_seed(config.seed)
    model = recipe.build(model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr,
                                 weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.PolynomialLR(
        optimizer, total_iters=config.epochs * steps_per_epoch, power=0.9)
    progress = Progress()
    if checkpoint is None and config.init:
        model.load_state_dict(initial_weights(Path(config.init), model_config,
                                              load_recon_checkpoint, "reconstructor model"))
    if checkpoint is not None:
        progress = restore_run(checkpoint, model, optimizer, schedule, checkpoint["rng"])
    log = MetricsLog(out, progress.global_step if checkpoint else None, enabled=True,
                     columns=(*RUN_LOG_FIELDS, *recipe.terms, *TIMING_LOG_FIELDS))
    write = phase_writer(log, progress, optimizer, "views_per_s", config.batch_size)

    def save(path: Path) -> None:
        save_recon_checkpoint(path, {
            "model_config": model_config.to_json(), "train_config": config.to_json(),
            "model": model.state_dict(), **resume_state(optimizer, schedule, progress),
            "rng": rng_state()})

    def batches(epoch: int, skip: int) -> DataLoader:
        train_stream.set_epoch(epoch, skip)
        return _loader(train_stream, options)

    def step(batch: Any) -> dict[str, float]:
        return _step(model, recipe, optimizer, schedule, batch.to(device), config,
                     progress.global_step)

    def validate(epoch: int) -> dict[str, float]:
        return evaluate_recon(model, recipe, _loader(val_stream, options), config, device)

    run = Run(config.epochs, steps_per_epoch, batches, step,
              validate if val_stream is not None else None, save, write,
              shown=("loss", "iou"))
    summary = fit(run, progress, out, options)
    log.close()
    return summary
