"""What a run reports: a JSONL log, optional TensorBoard events, and a stderr progress bar
(:class:`hoikit.jobs.ProgressBar`, shared with the other long jobs)."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import time
from pathlib import Path
from typing import Any

from ..jobs.progress import ProgressBar, format_duration

__all__ = ["JsonlLogger", "read_jsonl", "tensorboard_writer", "ProgressBar", "format_duration"]


_ENCODER = json.JSONEncoder(default=str, allow_nan=False)


class JsonlLogger:
    """Appends one JSON object per line to ``path``; buffered, flushed at most every ``flush_s`` seconds.

    Args:
        path: the log file (its folder is created).
        truncate_after: when resuming from step ``n``, first drop the records of steps after ``n``
            (those of the interrupted run past its last checkpoint), so the log reads as one run.
        flush_s: seconds between flushes (a crash loses at most this much of the log).
    """

    def __init__(self, path: str | Path, truncate_after: int | None = None, flush_s: float = 2.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if truncate_after is not None and self.path.is_file():
            kept = [r for r in read_jsonl(self.path) if r.get("step", 0) <= truncate_after]
            tmp = self.path.with_suffix(".jsonl.tmp")
            tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
            os.replace(tmp, self.path)
        self._f = open(self.path, "a", buffering=1 << 16)
        self.flush_s, self._last_flush = flush_s, time.monotonic()

    def write(self, record: dict) -> None:
        """Append a record (non-finite floats are written as the strings ``"nan"``, ``"inf"``)."""
        try:
            text = _ENCODER.encode(record)
        except ValueError:  # a non-finite float
            text = _ENCODER.encode(_clean(record))
        self._f.write(text + "\n")
        now = time.monotonic()
        if now - self._last_flush > self.flush_s:
            self._f.flush()
            self._last_flush = now

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _clean(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o if isinstance(o, (str, int, float, bool, type(None))) else str(o)


def read_jsonl(path: str | Path) -> list[dict]:
    """The records of a JSONL log (a torn last line, from a crash, is skipped)."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def tensorboard_writer(log_dir: str | Path):
    """A ``torch.utils.tensorboard.SummaryWriter`` on ``log_dir``, or ``None`` when tensorboard is not installed."""
    if importlib.util.find_spec("tensorboard") is None:  # cheap; importing torch's wrapper to fail takes ~1 s
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(log_dir=str(log_dir))
