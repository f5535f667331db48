"""Worker processes that end with their parent, however the parent ends (SIGKILL included).

Call :func:`die_with_parent` first thing in a worker (a pool initializer). On Linux the kernel
sends the worker SIGKILL when its parent exits (``prctl(PR_SET_PDEATHSIG)``); elsewhere, and as
a second guard, a daemon thread ends the worker once its parent pid changes (the worker was
re-parented). The kernel's signal follows the *thread* that started the worker, so start workers
from a thread that outlives them (the main thread). multiprocessing's resource tracker needs
nothing: it exits by itself once every process that holds its pipe (the parent and the workers) is
gone, and then frees what they left (semaphores).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def _set_pdeathsig() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int, interval: float) -> None:
    ev = threading.Event()
    while not ev.wait(interval):
        if os.getppid() != parent:
            os._exit(1)


def die_with_parent(parent: int | None = None, interval: float = 0.5,
                    ignore: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
    """Make this (worker) process end when its parent does.

    Args:
        parent: the parent's pid as the parent saw it (``os.getpid()`` passed to the worker);
            when the worker's parent already differs (the parent died while the worker started),
            the worker exits at once. Default: the current parent.
        interval: seconds between the fallback thread's checks of the parent pid.
        ignore: signals to ignore: by default SIGINT and SIGTERM, which reach the whole process
            group (a Ctrl-C, a service manager's stop); the parent stops its workers itself,
            without a traceback from each (SIGKILL still ends a worker).
    """
    parent = os.getppid() if parent is None else int(parent)
    _set_pdeathsig()
    if os.getppid() != parent:  # the parent is gone already (checked after prctl: no gap)
        os._exit(1)
    for sig in ignore:
        signal.signal(sig, signal.SIG_IGN)
    threading.Thread(target=_watch, args=(parent, interval), name="die-with-parent", daemon=True).start()
