"""SIGINT and SIGTERM as a clean end of a job: a one-line reason and exit status 128 + signal.

Two ways to stop:

* :func:`raise_on_signals`: the signal raises :class:`JobStopped` in the main thread, wherever it
  is (a data generator cleans up its workers on the way out).
* :class:`StopRequest`: the first signal only records itself; the job stops at its next safe
  point (a trainer, after the step in flight, with a checkpoint). A second signal raises
  :class:`JobStopped` at once.

Both are no-ops outside the main thread (Python delivers signals to it only).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

__all__ = ["JobStopped", "StopRequest", "raise_on_signals", "STOP_SIGNALS", "signal_name"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def signal_name(signum: int) -> str:
    """``"SIGINT"``, ``"SIGTERM"``, ..."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class JobStopped(KeyboardInterrupt):
    """A job ended by a signal. A ``KeyboardInterrupt``, so ``except Exception`` does not catch it.

    Attributes:
        signum: the signal.
        exit_code: ``128 + signum`` (130 for SIGINT, 143 for SIGTERM), what a shell reports.
    """

    def __init__(self, signum: int, message: str | None = None):
        super().__init__(message or f"stopped by {signal_name(signum)}")
        self.signum = int(signum)
        self.exit_code = 128 + self.signum

    def __str__(self) -> str:
        return str(self.args[0])


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def _handlers(handler) -> Iterator[None]:
    if not _main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    for s in STOP_SIGNALS:
        if old[s] is not signal.SIG_IGN:  # e.g. SIGINT of a background job in a non-interactive shell
            signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextmanager
def raise_on_signals() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM raise :class:`JobStopped` (main thread only)."""

    def handler(signum, frame):
        raise JobStopped(signum)

    with _handlers(handler):
        yield


class StopRequest:
    """Record SIGINT / SIGTERM instead of acting on them, for a job that stops at a safe point.

    ``with StopRequest() as stop:`` ... ``if stop.signum: <save, then raise JobStopped>``. A second
    signal while one is pending raises :class:`JobStopped` immediately.

    Attributes:
        signum: the first signal received (0: none).
    """

    def __init__(self):
        self.signum = 0
        self._cm = None

    def _handler(self, signum, frame):
        if self.signum:
            raise JobStopped(signum, f"stopped by a second {signal_name(signum)} (without waiting for the work in "
                                     "flight)")
        self.signum = signum

    def __enter__(self) -> "StopRequest":
        self._cm = _handlers(self._handler)
        self._cm.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        cm, self._cm = self._cm, None
        if cm is not None:
            cm.__exit__(*exc)
