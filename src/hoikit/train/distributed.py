"""Multi-process data parallelism: process-group set-up from torchrun's environment and collectives.

The loop averages each optimiser's gradients over the ranks with one coalesced all-reduce right
before that optimiser steps; this is what ``DistributedDataParallel`` computes (the mean gradient
of the global batch), but it also holds for pipelines that DDP's reducer rejects: several
optimisers with their own forward passes per step (GAN alternation), and phases that leave some
parameters without gradients.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Sequence

import torch
import torch.distributed as dist

from .device import resolve_device

__all__ = ["DistInfo", "setup_distributed", "teardown_distributed", "all_reduce_mean_", "broadcast_", "broadcast_object",
           "all_gather_object"]


@dataclass(frozen=True)
class DistInfo:
    """This process's place in the run.

    Attributes:
        rank: global rank (0 without DDP).
        world_size: number of processes.
        local_rank: rank on this machine (selects the GPU).
        device: where this process trains.
        owns_group: whether :func:`setup_distributed` created the process group (and tears it down).
    """

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    owns_group: bool = False

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that logs and writes checkpoints."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def _resolve_device(device: str, local_rank: int) -> torch.device:
    return resolve_device(device, "device", local_rank)


def setup_distributed(device: str = "auto", backend: str = "auto") -> DistInfo:
    """Join the process group that ``torchrun`` describes (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``, ...).

    Without those variables (or with ``WORLD_SIZE=1``) this is a single process. An already
    initialised default group is used as it is.

    Args:
        device: the config's device (``auto``, ``cpu``, ``cuda``, ``cuda:N``).
        backend: ``auto`` (NCCL for CUDA, gloo for CPU), ``gloo`` or ``nccl``.

    Returns:
        The :class:`DistInfo` of this process.
    """
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if dist.is_available() and dist.is_initialized():
        d = _resolve_device(device, local_rank)
        return DistInfo(dist.get_rank(), dist.get_world_size(), local_rank, d, owns_group=False)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    d = _resolve_device(device, local_rank)
    if world <= 1:
        return DistInfo(0, 1, 0, d)
    if d.type == "cuda":
        torch.cuda.set_device(d)
    if backend == "auto":
        backend = "nccl" if d.type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, init_method="env://")
    return DistInfo(dist.get_rank(), dist.get_world_size(), local_rank, d, owns_group=True)


def teardown_distributed(info: DistInfo) -> None:
    """Destroy the process group if :func:`setup_distributed` made it."""
    if info.owns_group and dist.is_initialized():
        dist.destroy_process_group()


@torch.no_grad()
def _coalesced(tensors: Sequence[torch.Tensor], fn) -> None:
    groups: dict[tuple, list[torch.Tensor]] = {}
    for t in tensors:
        groups.setdefault((t.device, t.dtype), []).append(t)
    for ts in groups.values():
        flat = torch.cat([t.reshape(-1) for t in ts])
        fn(flat)
        offset = 0
        for t in ts:
            n = t.numel()
            t.copy_(flat[offset:offset + n].view_as(t))
            offset += n


def all_reduce_mean_(tensors: Sequence[torch.Tensor], world_size: int) -> None:
    """Replace each tensor by its mean over the ranks, in place, with one all-reduce per dtype."""
    def op(flat):
        dist.all_reduce(flat)
        flat.div_(world_size)
    _coalesced(tensors, op)


def broadcast_(tensors: Sequence[torch.Tensor], src: int = 0) -> None:
    """Overwrite each tensor with rank ``src``'s, in place (one broadcast per dtype)."""
    _coalesced(tensors, lambda flat: dist.broadcast(flat, src))


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """Rank ``src``'s picklable object on every rank."""
    box = [obj]
    dist.broadcast_object_list(box, src)
    return box[0]


def all_gather_object(obj: Any, world_size: int) -> list[Any]:
    """Every rank's picklable object, in rank order, on every rank."""
    out: list[Any] = [None] * world_size
    dist.all_gather_object(out, obj)
    return out
