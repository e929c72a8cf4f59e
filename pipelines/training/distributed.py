"""torch.distributed for training under torchrun: process group setup and teardown, the
model wrapper, and the few collectives the loop needs. With one process every function is a
no-op (or the identity), so the loop reads the same either way.
"""

from __future__ import annotations

import os
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel


def start(device: str) -> tuple[int, int, torch.device]:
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


def leave(world: int) -> None:
    """Wait for every rank, then close the process group, so no rank exits while another is
    still talking to it (gloo aborts the survivor otherwise)."""
    if world > 1 and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def wrap(model: nn.Module, world: int, device: torch.device) -> nn.Module:
    """The module to train: `model` itself, or its DistributedDataParallel wrapper."""
    if world == 1:
        return model
    return DistributedDataParallel(model, device_ids=[device.index] if device.index is not None
                                   else None)


def gather(value: Any, world: int) -> list[Any]:
    """`value` from every rank (just [value] without torch.distributed)."""
    if world == 1:
        return [value]
    out: list[Any] = [None] * world
    dist.all_gather_object(out, value)
    return out


def sum_over_ranks(values: torch.Tensor, world: int) -> torch.Tensor:
    """`values` summed over all ranks (in place; the tensor itself with one rank)."""
    if world > 1:
        dist.all_reduce(values)
    return values


def any_rank(flag: bool, world: int) -> bool:
    """Whether `flag` is set on any rank."""
    if world == 1:
        return flag
    packed = torch.tensor([float(flag)])
    if dist.get_backend() == "nccl":
        packed = packed.cuda()
    dist.all_reduce(packed)
    return bool(packed.item())
