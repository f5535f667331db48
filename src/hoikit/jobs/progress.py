"""The one progress bar of every long job (training, fitting, data generation, store checks)."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

__all__ = ["ProgressBar", "format_duration"]


def format_duration(seconds: float) -> str:
    """``"1h02m"``, ``"3m07s"`` or ``"12s"``; ``"?"`` when not finite."""
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class ProgressBar:
    """A one-line progress bar on a stream: done / total, phase, running losses, rate, ETA and a
    free-text tail.

    On a terminal the line is redrawn in place at most every ``min_interval_s``; on a file or pipe a
    full line is printed every tenth of the run (and at the end) instead, so a log stays readable.

    Two ways to feed it: :meth:`update` with the step's own timing (a training step), or
    :meth:`advance` with a count of finished units, timed by the wall clock since the bar was made
    (shards of a dataset, files of a conversion).

    Args:
        total: units of the run (steps, samples, shards).
        start: units already done (a resumed run).
        stream: where to draw (default ``sys.stderr``).
        enabled: draw at all (a bar of total 0 never draws).
        min_interval_s: seconds between redraws on a terminal.
        smoothing: weight of the newest value in the running (exponential) averages of :meth:`update`.
        label: the line's first word (``"train"``, ``"fit"``, ``"generate"``).
        unit: what the rate counts (``"samples"``, ``"rays"``, ``"shards"``).
    """

    def __init__(self, total: int, start: int = 0, stream: TextIO | None = None, enabled: bool = True,
                 min_interval_s: float = 0.2, smoothing: float = 0.1, label: str = "train", unit: str = "samples"):
        self.total, self.start, self.enabled = int(total), int(start), bool(enabled) and total > 0
        self.label, self.unit = label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s, self.alpha = min_interval_s, smoothing
        self.running: dict[str, float] = {}
        self.step_s = float("nan")
        self.samples_per_s = float("nan")
        self.done = self.start
        self.extra = ""
        self._t0 = time.perf_counter()
        self._last_draw, self._every = 0.0, max(1, (self.total - self.start) // 10)
        self._next_line = self.start + self._every
        self._drawn = False

    def update(self, step: int, losses: dict[str, float] | None = None, step_s: float = float("nan"),
               samples_per_s: float = float("nan"), phase: str = "", extra: str | None = None) -> None:
        """Account a finished step (``step`` units done in all) and redraw when due.

        Args:
            step: units done so far.
            losses: values to show as running averages (``name=value``).
            step_s: seconds the last unit took (smoothed; drives the ETA).
            samples_per_s: the last unit's rate (smoothed).
            phase: a word after the count (a training phase).
            extra: text at the end of the line (kept until the next ``extra``).
        """
        if not self.enabled:
            return
        a = self.alpha
        for k, v in (losses or {}).items():
            self.running[k] = v if k not in self.running else (1 - a) * self.running[k] + a * v
        if math.isfinite(step_s):
            self.step_s = step_s if math.isnan(self.step_s) else (1 - a) * self.step_s + a * step_s
        if math.isfinite(samples_per_s):
            self.samples_per_s = (samples_per_s if math.isnan(self.samples_per_s)
                                  else (1 - a) * self.samples_per_s + a * samples_per_s)
        self._account(step, phase, extra)

    def advance(self, n: int = 1, extra: str | None = None) -> None:
        """Account ``n`` more finished units; the rate and ETA are the mean since the bar was made."""
        if not self.enabled:
            return
        done = self.done + n
        elapsed = time.perf_counter() - self._t0
        rate = (done - self.start) / elapsed if elapsed > 0 else float("nan")
        self.samples_per_s = rate
        self.step_s = 1.0 / rate if rate > 0 else float("nan")
        self._account(done, "", extra)

    def _account(self, step: int, phase: str, extra: str | None) -> None:
        self.done = step
        if extra is not None:
            self.extra = extra
        now = time.monotonic()
        if self.tty:
            due = now - self._last_draw >= self.min_interval_s or step >= self.total
        else:
            due = step >= self._next_line or step >= self.total
            if due:
                while self._next_line <= step:
                    self._next_line += self._every
        if due:
            self._last_draw = now
            self._draw(step, phase)

    def line(self, step: int, phase: str = "") -> str:
        """The text of the bar after ``step`` units."""
        frac = min(max(step / self.total, 0.0), 1.0) if self.total else 1.0
        width = 20
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        losses = "".join(f" {k}={v:.4g}" for k, v in self.running.items())
        eta = format_duration((self.total - step) * self.step_s)
        ph = f" {phase}" if phase else ""
        rate = f"{self.samples_per_s:.0f}" if self.samples_per_s >= 10 or not math.isfinite(self.samples_per_s) \
            else f"{self.samples_per_s:.2g}"
        tail = f" | {self.extra}" if self.extra else ""
        return f"{self.label} [{bar}] {step}/{self.total}{ph}{losses} | {rate} {self.unit}/s | ETA {eta}{tail}"

    def _draw(self, step: int, phase: str) -> None:
        text = self.line(step, phase)
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn = True

    def message(self, text: str) -> None:
        """Print a line of text (a warning, a skipped input) without breaking the bar: on a terminal
        the bar is cleared first and redrawn below it. Printed even when the bar is disabled."""
        if self.enabled and self.tty and self._drawn:
            self.stream.write("\r\x1b[K")
        self.stream.write(text + "\n")
        if self.enabled and self.tty and self._drawn:
            self.stream.write(self.line(self.done))
        self.stream.flush()

    def close(self) -> None:
        """End the line on a terminal."""
        if self.enabled and self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
