"""Output-folder locks: one job writes a folder at a time, and a refused job says which job has it.

A job that writes a folder (a dataset store, a training run, an evaluation's or prediction's
output) holds ``FOLDER/.hoikit.lock`` locked with ``fcntl.flock`` while it writes (re-entrant
within the process). The file names
its holder (pid, host, command line, start time), so a second job on the folder stops with a
:class:`FolderLockedError` that names the first and the fix. The kernel drops a ``flock`` when
its holder exits, however it exits (SIGKILL included): the lock file a killed job leaves is taken
over by the next job. A clean release deletes the file (and the folder, when the lock created it
and nothing else was written into it).

A *shared* lock lets several jobs that write disjoint parts of a folder (the ``--shard i/N``
slices of a dataset) run together while shutting out an exclusive holder; each shared holder
names itself in ``.hoikit.lock.shared-<pid>`` beside the lock file.

The lock file is deleted only by an exclusive holder, and a job that locks a file checks that it
is still the one at the path (else it retries), so a delete never lets two jobs in.
"""

from __future__ import annotations

import errno
import json
import os
import shlex
import socket
import sys
import time
import warnings
from pathlib import Path
from typing import Callable

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locking
    fcntl = None

__all__ = ["LOCK_NAME", "FolderLock", "FolderLockedError", "lock_folder", "job_description", "pid_alive"]

LOCK_NAME = ".hoikit.lock"
_STARTED = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())


class FolderLockedError(RuntimeError):
    """The folder is being written by another job.

    Attributes:
        folder: the folder.
        holders: what the holding jobs wrote about themselves (``pid``, ``host``, ``command``,
            ``started``); empty when a holder had not written it yet.
    """

    def __init__(self, message: str, folder: Path, holders: list[dict]):
        super().__init__(message)
        self.folder, self.holders = folder, holders


def _command() -> str:
    argv = list(sys.argv) or ["python"]
    head = os.path.basename(argv[0])
    if head in ("main.py", "__main__.py") and "hoikit" in argv[0]:  # python -m hoikit.cli.main ...
        head = "hoikit"
    return shlex.join([head, *argv[1:]])


def job_description() -> dict:
    """What a lock holder writes about itself: ``pid``, ``host``, ``command``, ``started``."""
    return {"pid": os.getpid(), "host": socket.gethostname(), "command": _command(), "started": _STARTED}


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (a zombie counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _read_json(path: Path) -> dict | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None


def _describe(h: dict) -> str:
    cmd = str(h.get("command", "?"))
    cmd = cmd if len(cmd) <= 200 else cmd[:197] + "..."
    where = "" if h.get("host") in (None, socket.gethostname()) else f" on {h['host']}"
    return f"pid {h.get('pid', '?')}{where} (`{cmd}`, started {h.get('started', '?')})"


class _Held:
    """This process's lock on one lock file, shared by its :class:`FolderLock` handles."""

    def __init__(self, fd: int | None, shared: bool, info: Path | None):
        self.fd, self.shared, self.info, self.count = fd, shared, info, 0


_HELD: dict[tuple[str, str], _Held] = {}


class FolderLock:
    """An exclusive (or shared) lock on a folder, held from :meth:`acquire` to :meth:`release`.

    Use it as a context manager, or call :meth:`acquire` / :meth:`release`; a lock whose process
    exits is released by the kernel. Within one process the lock is re-entrant: the nested writers
    of one job (a command and the library function it calls) share it, and it is released with the
    last of them.

    Args:
        folder: the folder (created when missing).
        shared: take a shared lock (writers of disjoint parts); default exclusive.
        name: the lock file's name inside ``folder``.

    Raises (from :meth:`acquire`):
        FolderLockedError: another job holds the folder; the message names it and the fix.
    """

    def __init__(self, folder: str | Path, shared: bool = False, name: str = LOCK_NAME):
        self.folder, self.shared, self.name = Path(folder), bool(shared), name
        self.path = self.folder / name
        self.created = False
        self._key: tuple[str, str] | None = None

    @property
    def held(self) -> bool:
        return self._key is not None

    def acquire(self) -> "FolderLock":
        if self._key is not None:
            return self
        if not self.folder.is_dir():
            self.folder.mkdir(parents=True, exist_ok=True)
            self.created = True
        key = (os.path.realpath(self.folder), self.name)
        h = _HELD.get(key)
        if h is not None and h.shared != self.shared:
            raise FolderLockedError(f"{self.folder} is already locked by this process "
                                    f"({'shared' if h.shared else 'exclusive'}); cannot also lock it "
                                    f"{'shared' if self.shared else 'exclusive'}", self.folder, [job_description()])
        if h is None:
            h = _HELD[key] = self._lock_file()
        h.count += 1
        self._key = key
        return self

    def _lock_file(self) -> _Held:
        if fcntl is None:  # pragma: no cover
            return _Held(None, self.shared, None)
        mode = (fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX) | fcntl.LOCK_NB
        for _ in range(100):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
            try:
                fcntl.flock(fd, mode)
            except BlockingIOError:
                os.close(fd)
                raise self._refused() from None
            except OSError as e:
                os.close(fd)
                if e.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                    warnings.warn(f"{self.folder}: this filesystem does not support file locks ({e}); "
                                  "nothing stops two jobs from writing it at once", RuntimeWarning, stacklevel=3)
                    return _Held(None, self.shared, None)
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # its holder deleted the file as we opened it: lock the new one
        else:  # pragma: no cover - a hundred deletes in a row
            raise self._refused()
        me = json.dumps(job_description()) + "\n"
        os.ftruncate(fd, 0)  # a killed exclusive holder's description, if any
        for p in self.folder.glob(f"{self.name}.shared-*"):  # killed shared holders' descriptions
            h = _read_json(p) or {}
            if not self.shared or (h.get("host") == socket.gethostname() and not pid_alive(int(h.get("pid", 0)))):
                p.unlink(missing_ok=True)
        info = None
        if self.shared:
            info = self.path.with_name(f"{self.name}.shared-{os.getpid()}")
            info.write_text(me)
        else:
            os.pwrite(fd, me.encode(), 0)
        return _Held(fd, self.shared, info)

    def _refused(self) -> FolderLockedError:
        host = socket.gethostname()
        main = _read_json(self.path)  # an exclusive holder's description (empty under shared holders)
        holders = [main] if main else []
        if not holders:
            holders = [h for p in sorted(self.folder.glob(f"{self.name}.shared-*")) if (h := _read_json(p))]
            holders = [h for h in holders if h.get("host") != host or pid_alive(int(h.get("pid", 0)))]
        if not holders:
            return FolderLockedError(f"{self.folder} is being written by another job (it holds {self.path}); wait for "
                                     "it to finish, or write to another folder", self.folder, [])
        who = "; ".join(_describe(h) for h in holders)
        local = [int(h.get("pid", 0)) for h in holders if h.get("host") in (None, host)]
        if len(local) == len(holders) and not any(pid_alive(p) for p in local):
            return FolderLockedError(
                f"{self.folder} is locked by a process that {who} started; that job has exited but the process still "
                f"holds {self.path} (a worker it started); the lock goes when that process ends: retry in a few "
                f"seconds, or find it with `fuser {self.path}`", self.folder, holders)
        what = "jobs" if len(holders) > 1 else "job"
        pids = " ".join(str(h.get("pid")) for h in holders)
        return FolderLockedError(
            f"{self.folder} is in use by another hoikit {what}: {who}; wait for it to finish or stop it "
            f"(kill {pids}), or write to another folder", self.folder, holders)

    def release(self, cleanup: Callable[[], object] | None = None) -> None:
        """Unlock (the last handle of this process unlocks the file); delete the lock file when no
        other job holds it, and the folder when this lock created it and it is empty.

        Args:
            cleanup: called first when this is the process's last handle and the process holds
                the folder alone (an exclusive lock, or a shared one with no other holder), e.g. to
                remove what a failed job began.
        """
        key, self._key = self._key, None
        if key is None:
            return
        h = _HELD[key]
        h.count -= 1
        if h.count == 0:
            del _HELD[key]
            self._unlock(h, cleanup)
        if self.created:
            try:
                self.folder.rmdir()  # only when empty
            except OSError:
                pass

    def _unlock(self, h: _Held, cleanup) -> None:
        fd = h.fd
        try:
            if h.info is not None:
                h.info.unlink(missing_ok=True)
            sole = True
            if h.shared and fd is not None:  # not atomic: a failure drops the shared lock too (fine here)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    sole = False
            if sole and cleanup is not None:
                cleanup()
            if sole and fd is not None:
                try:
                    if os.path.samestat(os.fstat(fd), os.stat(self.path)):
                        self.path.unlink()
                except FileNotFoundError:
                    pass
        finally:
            if fd is not None:
                os.close(fd)

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def lock_folder(folder: str | Path, shared: bool = False, name: str = LOCK_NAME) -> FolderLock:
    """An acquired :class:`FolderLock` on ``folder`` (see there)."""
    return FolderLock(folder, shared, name).acquire()
