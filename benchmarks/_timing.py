"""Timing helper shared by the benchmark scripts."""

from __future__ import annotations

import statistics
import time

import torch


def _sync() -> None:
    """Wait for queued GPU work: CUDA kernels run asynchronously, so a wall clock read without this
    times the launch, not the work."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


def median_seconds(fn, n: int) -> float:
    """Median wall time of ``n`` calls of ``fn`` after one warm-up call (GPU work included: the
    clock is read after a CUDA synchronisation)."""
    fn()
    ts = []
    for _ in range(n):
        _sync()
        t0 = time.perf_counter()
        fn()
        _sync()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)
