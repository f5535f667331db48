"""Data order that can be resumed: a seeded, sharded batch sampler with a position, and batch moving."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Iterator

import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

__all__ = ["ResumableBatchSampler", "BatchStream", "DeviceLoader", "move_to"]


class ResumableBatchSampler(Sampler[list[int]]):
    """Index batches of one epoch of one rank, starting at a given batch.

    The permutation of an epoch is seeded by ``(seed, epoch)`` only (``DistributedSampler``), and
    rank ``r`` of ``W`` takes positions ``r, r + W, ...`` of it; so the union of the ranks' batch
    ``k`` is batch ``k`` of a single process with the global batch size, whatever ``W`` is.

    Args:
        dataset: the map-style training set.
        batch_size: samples per batch of this rank.
        seed: the run's seed.
        epoch: 0-based epoch.
        start: batches of the epoch to skip (the resumed position).
        rank: this process's rank.
        world_size: number of processes.
        shuffle: permute the samples (else dataset order).
    """

    def __init__(self, dataset: Dataset, batch_size: int, seed: int, epoch: int, start: int = 0,
                 rank: int = 0, world_size: int = 1, shuffle: bool = True):
        self.inner = DistributedSampler(dataset, num_replicas=world_size, rank=rank, shuffle=shuffle,
                                        seed=seed, drop_last=True)
        self.batch_size = batch_size
        self.batches_per_epoch = len(self.inner) // batch_size
        self.set_position(epoch, start)

    def set_position(self, epoch: int, start: int = 0) -> None:
        """Make the next iteration batch ``start`` onwards of epoch ``epoch`` (a loader whose workers
        persist re-iterates the same sampler object, so the position is set on it)."""
        self.inner.set_epoch(epoch)
        self.epoch, self.start = epoch, start

    def __iter__(self) -> Iterator[list[int]]:
        idx = list(self.inner)
        for k in range(self.start, self.batches_per_epoch):
            yield idx[k * self.batch_size:(k + 1) * self.batch_size]

    def __len__(self) -> int:
        return max(0, self.batches_per_epoch - self.start)


class BatchStream:
    """An endless stream of training batches that knows its position ``(epoch, batch)``.

    Args:
        dataset: the training set.
        batch_size: samples per batch of this rank.
        seed: the run's seed.
        rank, world_size: the DDP layout.
        shuffle: reshuffle every epoch.
        num_workers: loader worker processes. They persist for the whole stream (one
            ``DataLoader`` re-iterated every epoch), so what a dataset caches in ``__getitem__``
            (rgbd_recon's shrink-wrapped object labels, say) is computed once per worker, not once
            per epoch. A dataset that draws random numbers in ``__getitem__`` is resumed exactly only
            with 0 workers; hoikit's pipelines draw theirs in the training step instead.
        collate_fn: the loader's collate function (``None``: torch's default).
        pin_memory: pin host memory (for CUDA).

    Raises:
        ValueError: a training set smaller than one global batch.
    """

    def __init__(self, dataset: Dataset, batch_size: int, seed: int, rank: int = 0, world_size: int = 1,
                 shuffle: bool = True, num_workers: int = 0, collate_fn: Callable | None = None,
                 pin_memory: bool = False):
        self.dataset, self.batch_size, self.seed = dataset, batch_size, seed
        self.rank, self.world_size, self.shuffle = rank, world_size, shuffle
        self.num_workers, self.collate_fn, self.pin_memory = num_workers, collate_fn, pin_memory
        self.epoch, self.position = 0, 0
        self.batches_per_epoch = ResumableBatchSampler(dataset, batch_size, seed, 0, 0, rank, world_size).batches_per_epoch
        if self.batches_per_epoch < 1:
            raise ValueError(f"the training set has {len(dataset)} samples, fewer than one global batch "
                             f"({batch_size * world_size}); lower batch_size")
        self._it: Iterator | None = None
        self._persistent: tuple[DataLoader, ResumableBatchSampler] | None = None

    def state(self) -> tuple[int, int]:
        """``(epoch, batch)`` of the next batch (an epoch that is used up counts as the next one's start)."""
        if self.position >= self.batches_per_epoch:
            return self.epoch + 1, 0
        return self.epoch, self.position

    def seek(self, epoch: int, position: int) -> None:
        """Continue from batch ``position`` of epoch ``epoch``."""
        self.epoch, self.position, self._it = epoch, position, None

    def _loader(self) -> DataLoader:
        if self.num_workers > 0:
            if self._persistent is None:
                sampler = ResumableBatchSampler(self.dataset, self.batch_size, self.seed, self.epoch, self.position,
                                                self.rank, self.world_size, self.shuffle)
                # Worker seeds follow (seed, rank, the epoch the workers started in).
                g = torch.Generator().manual_seed(self.seed + 7919 * self.epoch + 104729 * self.rank)
                self._persistent = (DataLoader(self.dataset, batch_sampler=sampler, num_workers=self.num_workers,
                                               collate_fn=self.collate_fn, pin_memory=self.pin_memory, generator=g,
                                               persistent_workers=True), sampler)
            loader, sampler = self._persistent
            sampler.set_position(self.epoch, self.position)
            return loader
        sampler = ResumableBatchSampler(self.dataset, self.batch_size, self.seed, self.epoch, self.position,
                                        self.rank, self.world_size, self.shuffle)
        # An own generator: creating the iterator must not draw from the global torch RNG (which
        # would make a resumed run diverge).
        g = torch.Generator().manual_seed(self.seed + 7919 * self.epoch + 104729 * self.rank)
        return DataLoader(self.dataset, batch_sampler=sampler, num_workers=0, collate_fn=self.collate_fn,
                          pin_memory=self.pin_memory, generator=g)

    def next(self) -> tuple[Any, int]:
        """The next batch and the epoch it belongs to."""
        for _ in range(2):
            if self._it is None:
                self._it = iter(self._loader())
            try:
                batch = next(self._it)
            except StopIteration:
                self.epoch, self.position, self._it = self.epoch + 1, 0, None
                continue
            self.position += 1
            return batch, self.epoch
        raise RuntimeError("the training loader yielded no batch in a fresh epoch")


def move_to(obj: Any, device: torch.device, non_blocking: bool = False) -> Any:
    """Tensors inside dicts, lists, tuples and dataclasses (and objects with ``.to``) moved to ``device``."""
    if isinstance(obj, torch.Tensor):
        return obj.to(device, non_blocking=non_blocking)
    if isinstance(obj, dict):
        return {k: move_to(v, device, non_blocking) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        moved = [move_to(v, device, non_blocking) for v in obj]
        return type(obj)(*moved) if hasattr(obj, "_fields") else type(obj)(moved)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(obj, **{f.name: move_to(getattr(obj, f.name), device, non_blocking)
                                           for f in dataclasses.fields(obj) if f.init})
    if hasattr(obj, "to") and callable(obj.to):
        return obj.to(device)
    return obj


class DeviceLoader:
    """A data loader whose batches arrive on ``device`` (what ``evaluate`` receives)."""

    def __init__(self, loader: DataLoader, device: torch.device):
        self.loader, self.device = loader, device
        self.dataset = loader.dataset

    def __iter__(self) -> Iterator[Any]:
        for batch in self.loader:
            yield move_to(batch, self.device, non_blocking=True)

    def __len__(self) -> int:
        return len(self.loader)
