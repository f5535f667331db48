"""Test helpers: a process that holds a folder lock, the process tree read from /proc, and a
default SIGINT for the jobs the signal tests start."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

from hoikit.jobs import LOCK_NAME

def default_sigint() -> None:
    """``preexec_fn`` of a job a test sends SIGINT to: a suite started in the background (``nohup``,
    ``&`` in a shell without job control) ignores SIGINT, its children inherit that, and Python then
    keeps it ignored, so the job would never see the test's Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


_HOLD = """
import os, sys, time
from hoikit.jobs import FolderLock
lock = FolderLock(sys.argv[1], shared=sys.argv[2] == "shared", name=sys.argv[4]).acquire()
if sys.argv[3] == "fork":  # a child inherits the lock, the holder exits: the child holds it on
    if os.fork() == 0:
        print("locked", os.getpid(), flush=True)
        time.sleep(60)
    os._exit(0)
print("locked", os.getpid(), flush=True)
time.sleep(60)
"""


def start_holder(folder: Path, shared: bool = False, fork: bool = False, name: str = LOCK_NAME) -> subprocess.Popen:
    """Start a process that locks ``folder`` and sleeps; returns once it holds the lock.
    ``holder_pid`` is the process that holds it (with ``fork``: the child of the exited one)."""
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(folder), "shared" if shared else "exclusive",
                          "fork" if fork else "-", name], stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    word, _, pid = p.stdout.readline().partition(" ")
    assert word == "locked", f"the lock holder did not start (exit {p.poll()})"
    p.holder_pid = int(pid)
    return p


@contextmanager
def holding(folder: Path, shared: bool = False, name: str = LOCK_NAME):
    """``with holding(folder) as proc:`` another process holds ``folder``'s lock."""
    p = start_holder(folder, shared, name=name)
    try:
        yield p
    finally:
        p.kill()
        p.wait()


def _stat(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()
    except OSError:
        return None


def children(pid: int) -> list[int]:
    """The live child processes of ``pid``."""
    out = []
    for d in filter(str.isdigit, os.listdir("/proc")):
        st = _stat(int(d))
        if st is not None and int(st[1]) == pid and st[0] != "Z":
            out.append(int(d))
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""
