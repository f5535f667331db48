"""What a run reports: a JSONL log, optional TensorBoard events, and a stderr progress bar."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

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


def format_duration(seconds: float) -> str:
    """``"1h02m"``, ``"3m07s"`` or ``"12s"``."""
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class ProgressBar:
    """A one-line progress bar on a stream: step, phase, running losses, samples/s and ETA.

    On a terminal the line is redrawn in place at most every ``min_interval_s``; on a file or pipe a
    full line is printed every tenth of the run (and at the end) instead.

    Args:
        total: steps of the run.
        start: steps already done (a resumed run).
        stream: where to draw (default ``sys.stderr``).
        enabled: draw at all.
        min_interval_s: seconds between redraws on a terminal.
        smoothing: weight of the newest value in the running (exponential) averages.
        label: the line's first word (``"train"``; ``"fit"`` for the online fitting).
        unit: what ``samples_per_s`` counts (``"samples"``; ``"rays"`` for the fitting).
    """

    def __init__(self, total: int, start: int = 0, stream: TextIO | None = None, enabled: bool = True,
                 min_interval_s: float = 0.2, smoothing: float = 0.1, label: str = "train", unit: str = "samples"):
        self.total, self.start, self.enabled = total, start, enabled
        self.label, self.unit = label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s, self.alpha = min_interval_s, smoothing
        self.running: dict[str, float] = {}
        self.step_s = float("nan")
        self.samples_per_s = float("nan")
        self._last_draw, self._every = 0.0, max(1, (total - start) // 10)
        self._drawn = False

    def update(self, step: int, losses: dict[str, float], step_s: float, samples_per_s: float, phase: str = "") -> None:
        """Account one finished step (``step`` steps done) and redraw when due."""
        if not self.enabled:
            return
        a = self.alpha
        for k, v in losses.items():
            self.running[k] = v if k not in self.running else (1 - a) * self.running[k] + a * v
        self.step_s = step_s if math.isnan(self.step_s) else (1 - a) * self.step_s + a * step_s
        self.samples_per_s = samples_per_s if math.isnan(self.samples_per_s) else (1 - a) * self.samples_per_s + a * samples_per_s
        now = time.monotonic()
        if self.tty:
            due = now - self._last_draw >= self.min_interval_s or step == self.total
        else:
            due = (step - self.start) % self._every == 0 or step == self.total
        if due:
            self._last_draw = now
            self._draw(step, phase)

    def line(self, step: int, phase: str = "") -> str:
        """The text of the bar after ``step`` steps."""
        frac = step / self.total if self.total else 1.0
        width = 20
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        losses = " ".join(f"{k}={v:.4g}" for k, v in self.running.items())
        eta = format_duration((self.total - step) * self.step_s)
        ph = f" {phase}" if phase else ""
        return (f"{self.label} [{bar}] {step}/{self.total}{ph} {losses} | {self.samples_per_s:.0f} {self.unit}/s | ETA {eta}")

    def _draw(self, step: int, phase: str) -> None:
        text = self.line(step, phase)
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the line on a terminal."""
        if self.enabled and self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
