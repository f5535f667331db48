"""Output-folder locks: a second writer is refused naming the first, a dead holder's lock is taken
over, shared holders coexist, and a clean release leaves nothing behind."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from hoikit.jobs import LOCK_NAME, FolderLock, FolderLockedError, lock_folder

from .helpers import holding, start_holder


def test_a_second_writer_is_refused_with_the_first_named(tmp_path):
    with holding(tmp_path / "out") as first:
        with pytest.raises(FolderLockedError) as e:
            FolderLock(tmp_path / "out").acquire()
        msg = str(e.value)
        assert f"in use by another hoikit job: pid {first.pid} " in msg
        assert str(tmp_path / "out") in msg and "started 20" in msg and "UTC" in msg  # its command and start time
        assert f"kill {first.pid}" in msg and "another folder" in msg  # the fix
        assert e.value.holders[0]["pid"] == first.pid
        with pytest.raises(FolderLockedError, match=f"pid {first.pid}"):  # a shared writer is refused too
            FolderLock(tmp_path / "out", shared=True).acquire()
    with lock_folder(tmp_path / "out") as lock:  # free once the holder is gone
        assert json.loads(lock.path.read_text())["pid"] == os.getpid()


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    p = start_holder(tmp_path)
    p.send_signal(signal.SIGKILL)
    p.wait()
    left = json.loads((tmp_path / LOCK_NAME).read_text())
    assert left["pid"] == p.pid  # the killed job's lock file is still there
    lock = lock_folder(tmp_path)
    me = json.loads(lock.path.read_text())
    assert me["pid"] == os.getpid() and "command" in me and "started" in me
    lock.release()
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_lock_inherited_by_a_child_of_a_dead_job_is_explained(tmp_path):
    p = start_holder(tmp_path, fork=True)  # the holder exits; its forked child keeps the lock
    p.wait()
    try:
        with pytest.raises(FolderLockedError, match=f"pid {p.pid} .*has exited but the process still holds"):
            FolderLock(tmp_path).acquire()
    finally:
        os.kill(p.holder_pid, signal.SIGKILL)
        p.stdout.close()
    deadline = time.monotonic() + 10
    while True:  # the child is gone (reaped by init, or a zombie): the lock is free
        try:
            FolderLock(tmp_path).acquire().release()
            break
        except FolderLockedError:
            assert time.monotonic() < deadline
            time.sleep(0.05)


def test_shared_holders_run_together_and_keep_an_exclusive_one_out(tmp_path):
    with holding(tmp_path, shared=True) as one, holding(tmp_path, shared=True) as two:  # two slices of a dataset
        with pytest.raises(FolderLockedError) as e:
            FolderLock(tmp_path).acquire()
        assert "in use by another hoikit jobs" in str(e.value) and f"kill {one.pid} {two.pid}" in str(e.value)
        assert sorted(h["pid"] for h in e.value.holders) == sorted([one.pid, two.pid])
        with FolderLock(tmp_path, shared=True):  # a third slice joins them
            pass
        assert (tmp_path / LOCK_NAME).exists()  # the others still hold it
    with FolderLock(tmp_path):
        pass
    assert list(tmp_path.iterdir()) == []


def test_release_leaves_nothing_and_nested_writers_share_the_lock(tmp_path):
    out = tmp_path / "new"
    outer = lock_folder(out)
    assert outer.created and (out / LOCK_NAME).is_file()
    with FolderLock(out):  # the same job's nested writer
        pass
    assert (out / LOCK_NAME).is_file()  # still held by the outer one
    outer.release()
    assert not out.exists()  # the lock made it and nothing was written into it
    with lock_folder(out) as lock:
        (out / "result.json").write_text("{}")
    assert sorted(p.name for p in out.iterdir()) == ["result.json"] and not lock.held


def test_the_lock_is_released_when_its_holder_is_garbage(tmp_path):
    FolderLock(tmp_path).acquire()  # dropped at once
    t0 = time.monotonic()
    with holding(tmp_path):  # another process can take it
        pass
    assert time.monotonic() - t0 < 30
