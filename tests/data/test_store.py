"""The sharded store: round trips, determinism, resume after a kill, slices, corruption."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from hoikit.data import CorruptShardError, HOIDataset, HOISample, StoreWriter, write_dataset
from hoikit.data.store import parse_shard_spec


class Maker:
    """A picklable sample maker that depends only on the index."""

    def __init__(self, size=8, fail_at=None):
        self.size, self.fail_at = size, fail_at
        self.calls = []

    def __call__(self, i: int) -> HOISample:
        if i == self.fail_at:
            raise KeyboardInterrupt("simulated kill")
        self.calls.append(i)
        rng = np.random.default_rng([7, i])
        return HOISample(
            rgb=rng.integers(0, 255, (self.size, self.size, 3), dtype=np.uint8),
            depth=rng.random((self.size, self.size), dtype=np.float32),
            joints_3d=rng.standard_normal((21, 3)).astype(np.float32),
            K=np.eye(3, dtype=np.float32),
            object_family=["box", "mug"][i % 2],
            object_id=i,
            sample_id=i,
        )


def _digest(root):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((root / "shards").iterdir())}


def test_round_trip_all_fields(tmp_path):
    m = Maker()
    write_dataset(tmp_path / "d", 10, m, shard_size=4, meta={"source": "test", "seed": 7}, progress=False)
    ds = HOIDataset(tmp_path / "d")
    assert len(ds) == 10 and ds.num_shards == 3
    for i in (0, 3, 4, 9, -1):
        got, want = ds[i], Maker()(i % 10)
        for k, v in want.to_dict().items():
            g = getattr(got, k)
            if isinstance(v, np.ndarray):
                assert g.dtype == v.dtype and np.array_equal(g, v)
            else:
                assert g == v
    with pytest.raises(IndexError):
        ds[10]


def test_fields_subset_loads_only_those(tmp_path):
    write_dataset(tmp_path / "d", 5, Maker(), shard_size=2, progress=False)
    s = HOIDataset(tmp_path / "d", fields=["joints_3d", "object_family"])[3]
    assert s.present() == ("joints_3d", "object_family")
    with pytest.raises(ValueError, match="unknown fields"):
        HOIDataset(tmp_path / "d", fields=["rgbb"])


def test_same_samples_same_bytes(tmp_path):
    write_dataset(tmp_path / "a", 9, Maker(), shard_size=4, progress=False)
    write_dataset(tmp_path / "b", 9, Maker(), shard_size=4, progress=False, compress=False)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    write_dataset(tmp_path / "c", 9, Maker(), shard_size=4, progress=False, compress=True)
    write_dataset(tmp_path / "e", 9, Maker(), shard_size=4, progress=False, compress=True)
    assert _digest(tmp_path / "c") == _digest(tmp_path / "e")
    assert np.array_equal(HOIDataset(tmp_path / "c")[8].rgb, HOIDataset(tmp_path / "a")[8].rgb)


def test_resume_after_kill_skips_finished_shards(tmp_path):
    root = tmp_path / "d"
    with pytest.raises(KeyboardInterrupt):
        write_dataset(root, 10, Maker(fail_at=6), shard_size=4, progress=False)
    # shard 0 (samples 0-3) finished; shard 1 was being made: no partial file left behind
    assert sorted(p.name for p in (root / "shards").iterdir()) == ["00000.zip"]
    with pytest.raises(FileNotFoundError, match="incomplete: 2 of 3 shards missing"):
        HOIDataset(root)
    m = Maker()
    w = write_dataset(root, 10, m, shard_size=4, progress=False)
    assert w.complete() and m.calls == list(range(4, 10))
    fresh = tmp_path / "fresh"
    write_dataset(fresh, 10, Maker(), shard_size=4, progress=False)
    assert _digest(root) == _digest(fresh)


def test_slices_fill_disjoint_shards(tmp_path):
    root = tmp_path / "d"
    for k in range(3):
        write_dataset(root, 11, Maker(), shard_size=2, shards=(k, 3), progress=False)
    whole = tmp_path / "w"
    write_dataset(whole, 11, Maker(), shard_size=2, progress=False)
    assert _digest(root) == _digest(whole)
    assert parse_shard_spec("2/4") == (2, 4)
    for bad in ("4/4", "x", "1/0"):
        with pytest.raises(ValueError, match="--shard"):
            parse_shard_spec(bad)


def test_workers_match_single_process(tmp_path):
    write_dataset(tmp_path / "p", 8, Maker(), shard_size=2, workers=2, progress=False)
    write_dataset(tmp_path / "s", 8, Maker(), shard_size=2, progress=False)
    assert _digest(tmp_path / "p") == _digest(tmp_path / "s")


def test_other_parameters_refuse_to_resume(tmp_path):
    write_dataset(tmp_path / "d", 4, Maker(), shard_size=2, meta={"seed": 1}, progress=False)
    with pytest.raises(ValueError, match="differs in seed"):
        StoreWriter(tmp_path / "d", 4, 2, meta={"seed": 2})
    with pytest.raises(ValueError, match="num_samples"):
        StoreWriter(tmp_path / "d", 5, 2, meta={"seed": 1})


def test_truncated_and_corrupted_shards_are_named(tmp_path):
    root = tmp_path / "d"
    write_dataset(root, 6, Maker(), shard_size=2, progress=False)
    p = root / "shards" / "00001.zip"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    ds = HOIDataset(root)
    ds[0]
    with pytest.raises(CorruptShardError, match="00001.zip is corrupt"):
        ds[2]
    # flip bytes inside an array member: the CRC catches it
    p.write_bytes(data)
    q = root / "shards" / "00002.zip"
    raw = bytearray(q.read_bytes())
    pos = raw.find(b"\x93NUMPY") + 200
    raw[pos:pos + 8] = bytes(8)
    q.write_bytes(bytes(raw))
    with pytest.raises(CorruptShardError, match="00002.zip"):
        HOIDataset(root).verify()
    with pytest.raises(CorruptShardError, match="00002.zip"):
        HOIDataset(root)[4]


def test_missing_and_wrong_manifest(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        HOIDataset(tmp_path / "nope")
    (tmp_path / "x").mkdir()
    with pytest.raises(FileNotFoundError, match="manifest.json is missing"):
        HOIDataset(tmp_path / "x")
    write_dataset(tmp_path / "d", 2, Maker(), shard_size=2, progress=False)
    m = json.loads((tmp_path / "d" / "manifest.json").read_text())
    m["schema_version"] = 999
    (tmp_path / "d" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match="schema version 999"):
        HOIDataset(tmp_path / "d")


def test_invalid_sample_rejected_before_writing(tmp_path):
    bad = HOISample(joints_3d=np.zeros((20, 3), np.float32))
    w = StoreWriter(tmp_path / "d", 1, 1)
    with pytest.raises(ValueError, match="joints_3d"):
        w.write_shard(0, [bad])
    assert not w.is_done(0)
    with pytest.raises(ValueError, match="NaN"):
        w.write_shard(0, [HOISample(joints_3d=np.full((21, 3), np.nan, np.float32))])


class DyingMaker(Maker):
    """Kills its worker process (as a native crash would) at sample ``die_at``, the first
    ``times`` times, counted in a file so that the count survives the dead processes.

    With ``wait_for`` (shard files), the worker first waits until they exist, so that which
    shards the other worker finished before the pool broke does not depend on timing."""

    def __init__(self, die_at: int, counter, times: int, wait_for: tuple = ()):
        super().__init__()
        self.die_at, self.counter, self.times = die_at, str(counter), times
        self.wait_for = tuple(str(f) for f in wait_for)

    def __call__(self, i: int) -> HOISample:
        if i == self.die_at:
            import os
            import time
            from pathlib import Path

            p = Path(self.counter)
            n = int(p.read_text()) if p.exists() else 0
            if n < self.times:
                deadline = time.monotonic() + 120
                while not all(Path(f).exists() for f in self.wait_for) and time.monotonic() < deadline:
                    time.sleep(0.01)
                p.write_text(str(n + 1))
                os._exit(3)
        return super().__call__(i)


def test_a_resume_removes_the_temporary_files_of_a_killed_run(tmp_path):
    root = tmp_path / "d"
    write_dataset(root, 4, Maker(), shard_size=2, shards=(0, 2), progress=False)
    stale = root / "shards" / ".00001.zip.tmp-12345"
    stale.write_bytes(b"half a shard")
    write_dataset(root, 4, Maker(), shard_size=2, progress=False)
    assert not stale.exists() and sorted(p.name for p in (root / "shards").iterdir()) == ["00000.zip", "00001.zip"]


def test_a_dead_worker_restarts_the_pool_and_the_result_is_the_same(tmp_path, capsys):
    root = tmp_path / "d"
    write_dataset(root, 8, DyingMaker(5, tmp_path / "count", times=1), shard_size=2, workers=2, progress=False)
    assert (tmp_path / "count").read_text() == "1"  # it did die once
    write_dataset(tmp_path / "s", 8, Maker(), shard_size=2, progress=False)
    assert _digest(root) == _digest(tmp_path / "s")
    assert "worker died" in capsys.readouterr().err


def test_a_worker_that_keeps_dying_is_named_and_written_shards_are_kept(tmp_path):
    import hoikit.data.store as store

    root = tmp_path / "d"
    with pytest.raises(RuntimeError, match=r"worker died 3 times .*shards \[2\].*rerun the same command"):
        # shard 2 dies, but only once shard 3 (on the other worker) is written: a break while shard 3
        # is still being made would kill it too (CI once saw shards [2, 3] unwritten)
        dying = DyingMaker(5, tmp_path / "count", times=99, wait_for=[root / "shards" / "00003.zip"])
        write_dataset(root, 8, dying, shard_size=2, workers=2, progress=False)
    assert (tmp_path / "count").read_text() == str(store.POOL_RESTARTS + 1)
    # no temporary file is left behind, not even by the workers killed with the broken pool
    assert sorted(p.name for p in (root / "shards").iterdir()) == ["00000.zip", "00001.zip", "00003.zip"]
    # a resume with a maker that no longer dies makes only the missing shard
    m = Maker()
    write_dataset(root, 8, m, shard_size=2, progress=False)
    assert m.calls == [4, 5]


def test_a_second_writer_is_refused_and_writes_nothing(tmp_path):
    from hoikit.jobs import FolderLockedError
    from tests.jobs.helpers import holding

    root = tmp_path / "d"
    with holding(root) as other:
        with pytest.raises(FolderLockedError, match=f"in use by another hoikit job: pid {other.pid} "):
            write_dataset(root, 4, Maker(), shard_size=2, meta={"seed": 1}, progress=False)
        assert sorted(p.name for p in root.iterdir()) == [".hoikit.lock"]  # no manifest, no shards
    w = write_dataset(root, 4, Maker(), shard_size=2, meta={"seed": 1}, progress=False)
    assert w.complete() and sorted(p.name for p in root.iterdir()) == ["manifest.json", "shards"]  # lock released


def test_slices_share_the_folder_but_not_a_slice(tmp_path):
    from hoikit.jobs import FolderLockedError
    from tests.jobs.helpers import holding

    root = tmp_path / "d"
    with holding(root, shared=True):  # another slice job is running
        write_dataset(root, 4, Maker(), shard_size=2, shards=(1, 2), progress=False)
        with pytest.raises(FolderLockedError, match="in use by another hoikit job"):  # but not a whole-dataset job
            write_dataset(root, 4, Maker(), shard_size=2, progress=False)
    with holding(root, shared=True), holding(root, name=".hoikit-shard-0-of-2.lock") as same:
        with pytest.raises(FolderLockedError, match=f"pid {same.pid} "):  # the same slice twice: refused
            write_dataset(root, 4, Maker(), shard_size=2, shards=(0, 2), progress=False)
    write_dataset(root, 4, Maker(), shard_size=2, shards=(0, 2), progress=False)
    assert HOIDataset(root).num_shards == 2


class Broken(Maker):
    """A maker with a bad setting: every sample fails."""

    def __call__(self, i):
        raise ValueError("kind must be one of ('random', 'relaxed', 'gesture'), got 'g'")


def test_a_run_that_fails_before_its_first_shard_leaves_nothing(tmp_path):
    root = tmp_path / "d"
    with pytest.raises(ValueError, match="kind must be one of"):
        write_dataset(root, 4, Broken(), shard_size=2, meta={"seed": 1}, progress=False)
    assert not root.exists()  # no manifest, no folder
    (tmp_path / "e").mkdir()
    with pytest.raises(ValueError, match="kind must be one of"):
        write_dataset(tmp_path / "e", 4, Broken(), shard_size=2, progress=False)
    assert list((tmp_path / "e").iterdir()) == []  # a folder that was there stays, empty
    # the corrected rerun, with other parameters, is not refused
    assert write_dataset(root, 4, Maker(), shard_size=2, meta={"seed": 2}, progress=False).complete()


def test_a_manifest_without_shards_is_replaced_by_a_new_run(tmp_path):
    StoreWriter(tmp_path, 4, 2, meta={"seed": 1})  # a run killed before it finished a shard
    w = write_dataset(tmp_path, 6, Maker(), shard_size=3, meta={"seed": 2}, progress=False)
    assert w.complete() and HOIDataset(tmp_path).manifest["seed"] == 2
    with pytest.raises(ValueError, match="differs in"):  # a manifest with shards is a dataset: kept
        write_dataset(tmp_path, 6, Maker(), shard_size=3, meta={"seed": 3}, progress=False)


def test_shards_follow_the_worker_count():
    from hoikit.data import shard_size_for

    assert shard_size_for(4, 256, workers=2) == 2  # a small set: one shard per worker
    assert shard_size_for(5, 256, workers=2) == 3
    assert shard_size_for(1000, 256, workers=2) == 256  # a big one: the full shard size
    assert shard_size_for(4, 256, workers=1) == 256  # one worker: as without workers
    assert shard_size_for(600, 256, workers=3) == 256  # 3 shards for 3 workers already
    assert shard_size_for(1, 256, workers=4) == 1
    assert shard_size_for(6, 4, workers=4, multiple=4) == 4  # whole sequences per shard
    assert shard_size_for(24, 32, workers=2, multiple=4) == 12
