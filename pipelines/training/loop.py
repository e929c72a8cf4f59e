"""Training the Laplacian network from supervision shards, on one device or under torchrun.

A run directory holds `last.pt` (written every `checkpoint_every` steps, at each epoch's end and
when the run is stopped by SIGINT/SIGTERM or `max_steps`), `best.pt` (lowest validation loss),
with `--ema-decay` `ema.pt` (the moving average of the weights, written with every `last.pt`),
`metrics.csv` and, when TensorBoard is installed, its event files. Checkpoints hold only
tensors, numbers and strings (configs as JSON, RNG states as byte tensors), so they load with
`torch.load(weights_only=True)`. Resuming restores parameters, optimizer, schedule, RNG states
and the position in the epoch's fixed batch order, so an interrupted run that is resumed ends
with the same parameters as one that never stopped (on CPU, bit for bit; CUDA's atomic scatter
adds make GPU runs reproducible only up to rounding).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torch.utils.data import DataLoader

from pipelines.data.augment import Augmentation
from pipelines.data.stream import Batch, SupervisionStream
from pipelines.laplacian.checkpoints import (
    check_same_config,
    initial_weights,
    load_checkpoint,
    save_checkpoint,
)
from pipelines.laplacian.losses import LossWeights, laplacian_loss
from pipelines.laplacian.network import LaplacianNet, ModelConfig
from pipelines.laplacian.pointtransformer import plan_levels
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
from pipelines.training import distributed
from pipelines.training.config import TrainConfig, build_optimizer, build_schedule


def _weights(model: LaplacianNet, train_config: TrainConfig,
             progress: Progress) -> dict[str, Any]:
    """What every Laplacian checkpoint holds: the configs, the weights and the progress."""
    return {
        "model_config": model.config.to_json(),
        "train_config": train_config.to_json(),
        "model": model.state_dict(),
        "progress": asdict(progress),
    }


def _save_checkpoint(path: Path, model: LaplacianNet, optimizer: torch.optim.Optimizer,
                     schedule: torch.optim.lr_scheduler.LRScheduler, progress: Progress,
                     train_config: TrainConfig, rng_states: list[dict[str, Any]],
                     ema: AveragedModel | None) -> None:
    """Write the run's whole state (see `pipelines.laplacian.checkpoints`)."""
    save_checkpoint(path, {
        **_weights(model, train_config, progress),
        **resume_state(optimizer, schedule, progress),
        "rng": rng_states,
        **({} if ema is None else {"ema": ema.state_dict()}),
    })


def _moving_average(model: LaplacianNet, decay: float) -> AveragedModel | None:
    """An exponential moving average of `model`'s weights and BatchNorm statistics, or None
    when `decay` is 0."""
    if decay == 0:
        return None
    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


def _edge_accuracy(W_pred: torch.Tensor | None, W: torch.Tensor) -> torch.Tensor | None:
    return None if W_pred is None else ((W_pred > 0.5).float() == W).float().mean()


def _forward(model: nn.Module, batch: Batch) -> Any:
    return model(batch.points, batch.offsets, batch.rows, batch.partners, batch.levels)


@torch.no_grad()
def evaluate(model: LaplacianNet, loader: DataLoader, weights: LossWeights,
             device: torch.device, world_size: int) -> dict[str, float]:
    """Loss terms (and edge accuracy) over a split, averaged per shape across all ranks."""
    model.eval()
    keys = ["loss", "loss_L", "loss_M"]
    if model.alpha is not None:
        keys += ["loss_W", "edge_acc"]
    if weights.lambda_action > 0:
        keys.append("loss_action")
    sums = dict.fromkeys(keys, 0.0)
    shapes = 0.0
    for batch in loader:
        batch = batch.to(device)
        prediction = _forward(model, batch)
        terms = laplacian_loss(prediction, batch.L, batch.W, batch.inv_mass, weights,
                               batch.offsets, (batch.points, batch.rows, batch.partners))
        accuracy = _edge_accuracy(prediction.W, batch.W)
        if accuracy is not None:
            terms["edge_acc"] = accuracy
        for key, value in terms.items():
            sums[key] += float(value) * batch.n_shapes
        shapes += batch.n_shapes
    if world_size > 1:
        packed = torch.tensor([sums[k] for k in keys] + [shapes], dtype=torch.float64,
                              device=device)
        distributed.sum_over_ranks(packed, world_size)
        sums, shapes = dict(zip(keys, packed[:-1].tolist(), strict=True)), float(packed[-1])
    return {k: v / max(shapes, 1e-12) for k, v in sums.items()}


def _loader(stream: SupervisionStream, options: RunOptions, seed: int) -> DataLoader:
    return DataLoader(stream, batch_size=None, num_workers=options.workers,
                      pin_memory=options.device == "cuda",
                      generator=torch.Generator().manual_seed(seed))


def _streams(shards: str | Path | Sequence[str | Path], model_config: ModelConfig,
             config: TrainConfig, options: RunOptions, rank: int, world: int
             ) -> tuple[SupervisionStream, SupervisionStream | None]:
    """The shuffled train stream and the ordered validation stream (None if no val rows)."""
    planner = None
    if options.workers > 0 and options.plan_in_workers:
        planner = partial(plan_levels, n_levels=len(model_config.channels),
                          k=model_config.k_encoder, ratio=model_config.ratio)
    common = dict(directory=shards, batch_size=config.batch_size, seed=config.seed, rank=rank,
                  world_size=world, planner=planner)
    train_stream = SupervisionStream(
        split="train", shuffle=True, shuffle_buffer=config.shuffle_buffer,
        pair_sampling=config.pair_sampling, pair_rows=config.pair_rows,
        augment=Augmentation(config.point_subset, config.rotate_up, config.scale_jitter,
                             config.density_jitter),
        **common
    )
    if train_stream.index.n_rows == 0:
        raise ValueError(f"no rows with split 'train' in the shards of {shards}")
    if train_stream.index.k != model_config.k_pairs:
        raise ValueError(f"the shards have k={train_stream.index.k} KNN pairs per point but the "
                         f"model config says k_pairs={model_config.k_pairs}; set --k-pairs")
    val_stream = SupervisionStream(split="val", shuffle=False, equal_shares=False, **common)
    return train_stream, val_stream if val_stream.index.n_rows else None


def train(
    shards: str | Path | Sequence[str | Path],
    out: Path,
    model_config: ModelConfig,
    config: TrainConfig,
    options: RunOptions | None = None,
) -> TrainSummary:
    """Train (or resume training) a Laplacian network; see the module docstring for the run
    directory's contents. Returns the final progress and metrics (`options`: RunOptions()
    when None)."""
    options = options or RunOptions()
    out = Path(out)
    rank, world, device = distributed.start(options.device)
    last = out / "last.pt"
    checkpoint = resume_checkpoint(out, options.resume, load_checkpoint)
    if checkpoint is not None:
        check_same_config(checkpoint["model_config"], model_config, "model", last)
        check_same_config(checkpoint["train_config"], config, "training", last)
        if checkpoint["progress"]["world_size"] != world:
            raise ValueError(f"{last} was written by {checkpoint['progress']['world_size']} "
                             f"ranks; resume it with the same number")
    out.mkdir(parents=True, exist_ok=True)
    train_stream, val_stream = _streams(shards, model_config, config, options, rank, world)
    steps_per_epoch = train_stream.batches_per_epoch()

    torch.manual_seed(config.seed)
    model = LaplacianNet(model_config).to(device)
    optimizer = build_optimizer(model, config)
    schedule = build_schedule(optimizer, config, config.epochs * steps_per_epoch)
    progress = Progress(world_size=world)
    torch.manual_seed(config.seed + 1 + rank)
    if checkpoint is not None:
        progress = restore_run(checkpoint, model, optimizer, schedule, checkpoint["rng"][rank])
    elif config.init:
        model.load_state_dict(initial_weights(Path(config.init), model_config, load_checkpoint,
                                              "model"))
    ema = _moving_average(model, config.ema_decay)
    if ema is not None and checkpoint is not None:
        ema.load_state_dict(checkpoint["ema"])
    network = distributed.wrap(model, world, device)
    weights = LossWeights(config.lambda_w, config.lambda_m, config.loss, config.lambda_action,
                          config.row_relative)
    log = MetricsLog(out, progress.global_step if checkpoint else None, enabled=rank == 0)
    write = phase_writer(log, progress, optimizer, "shapes_per_s", config.batch_size)

    def save(path: Path) -> None:
        states = distributed.gather(rng_state(), world)
        if rank == 0:
            _save_checkpoint(path, model, optimizer, schedule, progress, config, states, ema)
            if ema is not None and path == last:
                # weights only: inference reads it like any checkpoint; no run resumes from it
                save_checkpoint(out / "ema.pt", _weights(ema.module, config, progress))

    def step(batch: Batch) -> dict[str, float]:
        terms = _train_step(network, optimizer, schedule, batch.to(device), weights,
                            config.grad_clip)
        if ema is not None:
            ema.update_parameters(model)
        return terms

    def batches(epoch: int, skip: int) -> DataLoader:
        train_stream.set_epoch(epoch, skip)
        return _loader(train_stream, options, config.seed)

    def validate(epoch: int) -> dict[str, float]:
        val_stream.set_epoch(epoch)
        return evaluate(model, _loader(val_stream, options, config.seed), weights, device,
                        world)

    run = Run(config.epochs, steps_per_epoch, batches, step,
              validate if val_stream is not None else None, save, write,
              stop=lambda flag: distributed.any_rank(flag, world))
    summary = fit(run, progress, out, options, show_progress=rank == 0)
    log.close()
    distributed.leave(world)
    return summary


def _train_step(network: nn.Module, optimizer: torch.optim.Optimizer,
                schedule: torch.optim.lr_scheduler.LRScheduler, batch: Batch,
                weights: LossWeights, grad_clip: float) -> dict[str, float]:
    """One optimizer step on a batch; returns its loss terms as floats."""
    network.train()
    prediction = _forward(network, batch)
    terms = laplacian_loss(prediction, batch.L, batch.W, batch.inv_mass, weights,
                           batch.offsets, (batch.points, batch.rows, batch.partners))
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    if grad_clip > 0:
        nn.utils.clip_grad_norm_(network.parameters(), grad_clip)
    optimizer.step()
    schedule.step()
    values = {key: float(value.detach()) for key, value in terms.items()}
    accuracy = _edge_accuracy(prediction.W, batch.W)
    if accuracy is not None:
        values["edge_acc"] = float(accuracy)
    return values
