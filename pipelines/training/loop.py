"""Training the Laplacian network from supervision shards, on one device or under torchrun.

A run directory holds `last.pt` (written every `checkpoint_every` steps, at each epoch's end and
when the run is stopped by SIGINT/SIGTERM or `max_steps`), `best.pt` (lowest validation loss),
`metrics.csv` and, when TensorBoard is installed, its event files. Checkpoints hold only
tensors, numbers and strings (configs as JSON, RNG states as byte tensors), so they load with
`torch.load(weights_only=True)`. Resuming restores parameters, optimizer, schedule, RNG states
and the position in the epoch's fixed batch order, so an interrupted run that is resumed ends
with the same parameters as one that never stopped (on CPU, bit for bit; CUDA's atomic scatter
adds make GPU runs reproducible only up to rounding).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from tqdm import tqdm

import schemas
from pipelines.data.stream import Batch, SupervisionStream
from pipelines.laplacian.losses import LossWeights, laplacian_loss
from pipelines.laplacian.network import LaplacianNet, ModelConfig
from pipelines.laplacian.pointtransformer import plan_levels

OPTIMIZERS = ("adam", "adamw", "sgd")
SCHEDULES = ("poly", "cosine", "constant")
CHECKPOINT_FORMAT = 1
LOG_FIELDS = ("epoch", "step", "phase", "loss", "loss_L", "loss_W", "loss_M", "edge_acc", "lr",
              "shapes_per_s", "elapsed_s")


@dataclass(frozen=True)
class TrainConfig:
    """Everything besides the architecture that changes what a run learns (stored in every
    checkpoint; a resumed run must match it).

    Attributes
    ----------
    epochs, batch_size
        Passes over the train split; shapes per batch and rank.
    optimizer, lr, weight_decay, momentum
        One of OPTIMIZERS with its settings (momentum is SGD's).
    schedule, poly_power
        Learning-rate decay over all steps: one of SCHEDULES ("poly" is
        lr * (1 - step / steps) ** poly_power).
    loss, lambda_w, lambda_m
        See `pipelines.losses.LossWeights`.
    pair_sampling
        "knn" (KPS) or "uniform" (the "no KPS" ablation).
    pair_rows
        Points per shape whose pairs enter each step's loss (None: all points).
    shuffle_buffer
        Rows in the streaming shuffle buffer.
    grad_clip
        Maximum gradient norm (0: no clipping).
    seed
        Seeds initialization, dropout and the data order.
    """

    epochs: int = 100
    batch_size: int = 8
    optimizer: str = "adam"
    lr: float = 1e-3
    weight_decay: float = 0.0
    momentum: float = 0.9
    schedule: str = "poly"
    poly_power: float = 0.9
    loss: str = "l1"
    lambda_w: float = 100.0
    lambda_m: float = 1.0
    pair_sampling: str = "knn"
    pair_rows: int | None = None
    shuffle_buffer: int = 32
    grad_clip: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be at least 1")

    def to_json(self) -> str:
        """The config as a JSON string (what checkpoints store)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """Rebuild from a dict of field values."""
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown train config fields: {sorted(unknown)}")
        return cls(**values)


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

    device: str = "cpu"
    workers: int = 0
    plan_in_workers: bool = True
    resume: bool = False
    max_steps: int | None = None
    checkpoint_every: int = 0
    log_every: int = 10
    progress: bool = True
    deterministic: bool = True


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
    """What `train` returns: final progress, the last logged metrics and why it ended."""

    progress: Progress
    train: dict[str, float] = field(default_factory=dict)
    val: dict[str, float] = field(default_factory=dict)
    stopped_early: bool = False


def build_optimizer(model: nn.Module, config: TrainConfig) -> torch.optim.Optimizer:
    """The configured optimizer over all parameters."""
    params = model.parameters()
    if config.optimizer == "adam":
        return torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    if config.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum,
                           weight_decay=config.weight_decay)


def build_schedule(optimizer: torch.optim.Optimizer, config: TrainConfig,
                   total_steps: int) -> torch.optim.lr_scheduler.LRScheduler:
    """Per-step learning-rate decay over the whole run."""
    sched = torch.optim.lr_scheduler
    if config.schedule == "poly":
        return sched.PolynomialLR(optimizer, total_iters=total_steps, power=config.poly_power)
    if config.schedule == "cosine":
        return sched.CosineAnnealingLR(optimizer, T_max=total_steps)
    return sched.ConstantLR(optimizer, factor=1.0, total_iters=0)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint with weights-only unpickling; a clear error for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        raise ValueError(f"{path} is not a readable Laplacian-network checkpoint: {exc}") from exc
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a Laplacian-network checkpoint (format "
                         f"{CHECKPOINT_FORMAT})")
    return state


def check_same_config(saved_json: str, current: ModelConfig | TrainConfig, what: str,
                      path: Path) -> None:
    """Raise ValueError naming the fields where a checkpoint's config differs from `current`."""
    saved, now = json.loads(saved_json), json.loads(current.to_json())
    differ = sorted(k for k in saved.keys() | now.keys() if saved.get(k) != now.get(k))
    if differ:
        detail = ", ".join(f"{k}: {saved.get(k)} in the checkpoint vs {now.get(k)}" for k in differ)
        raise ValueError(f"{path} comes from another {what} config ({detail}); resume with the "
                         f"same settings or train into a new --out")


def _save_checkpoint(path: Path, model: LaplacianNet, optimizer: torch.optim.Optimizer,
                     schedule: torch.optim.lr_scheduler.LRScheduler, progress: Progress,
                     train_config: TrainConfig, rng_states: list[dict[str, Any]]) -> None:
    """Write a checkpoint atomically (temporary name, then rename)."""
    state = {
        "format": CHECKPOINT_FORMAT,
        "model_config": model.config.to_json(),
        "train_config": train_config.to_json(),
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "schedule": schedule.state_dict(),
        "progress": asdict(progress),
        "rng": rng_states,
    }
    with schemas.atomic_path(path) as partial:
        torch.save(state, partial)


def _rng_state() -> dict[str, Any]:
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _gather(value: Any, world_size: int) -> list[Any]:
    """`value` from every rank (just [value] without torch.distributed)."""
    if world_size == 1:
        return [value]
    out: list[Any] = [None] * world_size
    dist.all_gather_object(out, value)
    return out


class MetricsLog:
    """Rows of `metrics.csv` (and TensorBoard scalars where it is installed), rank 0 only.

    On resume, rows logged after the checkpoint's step are dropped so that the file reads as
    one uninterrupted run.
    """

    def __init__(self, out: Path, resume_step: int | None, enabled: bool) -> None:
        self.enabled = enabled
        self.path = out / "metrics.csv"
        self.tensorboard = None
        if not enabled:
            return
        kept: list[dict[str, str]] = []
        if resume_step is not None and self.path.exists():
            with open(self.path, newline="") as handle:
                kept = [r for r in csv.DictReader(handle) if int(r["step"]) <= resume_step]
        with open(self.path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, LOG_FIELDS)
            writer.writeheader()
            writer.writerows(kept)
        with contextlib.suppress(ImportError):
            from torch.utils.tensorboard import SummaryWriter

            self.tensorboard = SummaryWriter(str(out / "tensorboard"))

    def write(self, row: dict[str, Any]) -> None:
        if not self.enabled:
            return
        with open(self.path, "a", newline="") as handle:
            csv.DictWriter(handle, LOG_FIELDS).writerow({k: row.get(k, "") for k in LOG_FIELDS})
        if self.tensorboard is not None:
            for key, value in row.items():
                if isinstance(value, float) and key not in ("epoch", "step"):
                    self.tensorboard.add_scalar(f"{row['phase']}/{key}", value, row["step"])

    def close(self) -> None:
        if self.tensorboard is not None:
            self.tensorboard.close()


@contextlib.contextmanager
def _deterministic(enabled: bool) -> Iterator[None]:
    """Deterministic kernels for the duration of a run, restoring the caller's setting."""
    before = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(enabled, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before, warn_only=warn_only)


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[dict[str, bool]]:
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


def _distributed(device: str) -> tuple[int, int, torch.device]:
    """Rank, world size and this rank's device, starting torch.distributed under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda but CUDA is not available here; use --device cpu")
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device must be cpu or cuda, got {device!r}")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
    if device == "cuda":
        torch.cuda.set_device(local)
        return rank, world, torch.device("cuda", local)
    return rank, world, torch.device("cpu")


def _mean_terms(sums: dict[str, float], count: float) -> dict[str, float]:
    return {k: v / max(count, 1e-12) for k, v in sums.items()}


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
    sums = dict.fromkeys(keys, 0.0)
    shapes = 0.0
    for batch in loader:
        batch = batch.to(device)
        prediction = _forward(model, batch)
        terms = laplacian_loss(prediction, batch.L, batch.W, batch.inv_mass, weights)
        accuracy = _edge_accuracy(prediction.W, batch.W)
        if accuracy is not None:
            terms["edge_acc"] = accuracy
        for key, value in terms.items():
            sums[key] += float(value) * batch.n_shapes
        shapes += batch.n_shapes
    if world_size > 1:
        packed = torch.tensor([sums[k] for k in keys] + [shapes], dtype=torch.float64,
                              device=device)
        dist.all_reduce(packed)
        sums, shapes = dict(zip(keys, packed[:-1].tolist(), strict=True)), float(packed[-1])
    return _mean_terms(sums, shapes)


def _loader(stream: SupervisionStream, options: RunOptions, seed: int) -> DataLoader:
    return DataLoader(stream, batch_size=None, num_workers=options.workers,
                      pin_memory=options.device == "cuda",
                      generator=torch.Generator().manual_seed(seed))


def _streams(shards: Path, model_config: ModelConfig, config: TrainConfig, options: RunOptions,
             rank: int, world: int) -> tuple[SupervisionStream, SupervisionStream | None]:
    """The shuffled train stream and the ordered validation stream (None if no val rows)."""
    planner = None
    if options.workers > 0 and options.plan_in_workers:
        planner = partial(plan_levels, n_levels=len(model_config.channels),
                          k=model_config.k_encoder, ratio=model_config.ratio)
    common = dict(directory=shards, batch_size=config.batch_size, seed=config.seed, rank=rank,
                  world_size=world, planner=planner)
    train_stream = SupervisionStream(
        split="train", shuffle=True, shuffle_buffer=config.shuffle_buffer,
        pair_sampling=config.pair_sampling, pair_rows=config.pair_rows, **common
    )
    if train_stream.index.n_rows == 0:
        raise ValueError(f"no rows with split 'train' in the shards of {shards}")
    if train_stream.index.k != model_config.k_pairs:
        raise ValueError(f"the shards have k={train_stream.index.k} KNN pairs per point but the "
                         f"model config says k_pairs={model_config.k_pairs}; set --k-pairs")
    val_stream = SupervisionStream(split="val", shuffle=False, equal_shares=False, **common)
    return train_stream, val_stream if val_stream.index.n_rows else None


def train(
    shards: Path,
    out: Path,
    model_config: ModelConfig,
    config: TrainConfig,
    options: RunOptions = RunOptions(),
) -> TrainSummary:
    """Train (or resume training) a Laplacian network; see the module docstring for the run
    directory's contents. Returns the final progress and metrics."""
    out = Path(out)
    rank, world, device = _distributed(options.device)
    last, best = out / "last.pt", out / "best.pt"
    if last.exists() and not options.resume:
        raise ValueError(f"{out} already holds a checkpoint; pass --resume to continue it or "
                         f"choose another --out")
    checkpoint = load_checkpoint(last) if options.resume else None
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
        model.load_state_dict(checkpoint["model"])
        optimizer.load_state_dict(checkpoint["optimizer"])
        schedule.load_state_dict(checkpoint["schedule"])
        progress = Progress(**checkpoint["progress"])
        _set_rng_state(checkpoint["rng"][rank])
    network: nn.Module = model
    if world > 1:
        network = DistributedDataParallel(model, device_ids=[device.index] if device.index
                                          is not None else None)
    weights = LossWeights(config.lambda_w, config.lambda_m, config.loss)
    log = MetricsLog(out, progress.global_step if checkpoint else None, enabled=rank == 0)
    summary = TrainSummary(progress)
    started = time.perf_counter()

    def log_train(sums: dict[str, float], count: int, tick: float) -> dict[str, float]:
        means = _mean_terms(sums, count)
        log.write({"epoch": progress.epoch, "step": progress.global_step, "phase": "train",
                   **means, "lr": optimizer.param_groups[0]["lr"],
                   "shapes_per_s": count * config.batch_size / (time.perf_counter() - tick),
                   "elapsed_s": time.perf_counter() - started})
        return means

    def save(path: Path) -> None:
        states = _gather(_rng_state(), world)
        if rank == 0:
            _save_checkpoint(path, model, optimizer, schedule, progress, config, states)

    with _stop_on_signals() as flag, _deterministic(options.deterministic):
        while progress.epoch < config.epochs:
            train_stream.set_epoch(progress.epoch, progress.step_in_epoch)
            bar = tqdm(total=steps_per_epoch, initial=progress.step_in_epoch,
                       desc=f"epoch {progress.epoch + 1}/{config.epochs}",
                       disable=not options.progress or rank != 0, dynamic_ncols=True)
            sums: dict[str, float] = {}
            count, tick = 0, time.perf_counter()
            for batch in _loader(train_stream, options, config.seed):
                terms = _train_step(network, optimizer, schedule, batch.to(device), weights,
                                    config.grad_clip)
                progress.step_in_epoch += 1
                progress.global_step += 1
                for key, value in terms.items():
                    sums[key] = sums.get(key, 0.0) + value
                count += 1
                bar.update(1)
                bar.set_postfix(loss=f"{terms['loss']:.4f}")
                if progress.global_step % options.log_every == 0:
                    summary.train = log_train(sums, count, tick)
                    sums, count, tick = {}, 0, time.perf_counter()
                if options.checkpoint_every and \
                        progress.global_step % options.checkpoint_every == 0:
                    save(last)
                if _should_stop(flag, options, progress, world):
                    bar.close()
                    save(last)
                    summary.stopped_early = True
                    log.close()
                    _leave_group(world)
                    return summary
            bar.close()
            if count:
                summary.train = log_train(sums, count, tick)
            if val_stream is not None:
                val_stream.set_epoch(progress.epoch)
                summary.val = evaluate(model, _loader(val_stream, options, config.seed),
                                       weights, device, world)
                log.write({"epoch": progress.epoch, "step": progress.global_step,
                           "phase": "val", **summary.val,
                           "elapsed_s": time.perf_counter() - started})
            score = summary.val.get("loss", summary.train.get("loss", math.inf))
            progress.epoch += 1
            progress.step_in_epoch = 0
            improved = score < progress.best_val
            if improved:
                progress.best_val = score
            save(last)
            if improved:
                save(best)
    log.close()
    _leave_group(world)
    return summary


def _leave_group(world: int) -> None:
    """Wait for every rank, then close the process group, so no rank exits while another is
    still talking to it (gloo aborts the survivor otherwise)."""
    if world > 1 and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def _should_stop(flag: dict[str, bool], options: RunOptions, progress: Progress,
                 world: int) -> bool:
    """Stop requested by a signal on any rank, or the step budget reached."""
    stop = flag["stop"]
    if world > 1:
        signal_flag = torch.tensor([float(stop)])
        if dist.get_backend() == "nccl":
            signal_flag = signal_flag.cuda()
        dist.all_reduce(signal_flag)
        stop = bool(signal_flag.item())
    return stop or (options.max_steps is not None and progress.global_step >= options.max_steps)


def _train_step(network: nn.Module, optimizer: torch.optim.Optimizer,
                schedule: torch.optim.lr_scheduler.LRScheduler, batch: Batch,
                weights: LossWeights, grad_clip: float) -> dict[str, float]:
    """One optimizer step on a batch; returns its loss terms as floats."""
    network.train()
    prediction = _forward(network, batch)
    terms = laplacian_loss(prediction, batch.L, batch.W, batch.inv_mass, weights)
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
