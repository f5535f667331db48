"""Sharded, atomic, resumable sample store and the torch ``Dataset`` that reads it.

Layout of a dataset directory::

    DIR/manifest.json          format, schema version, hoikit version, source/preset, full config,
                               seed, num_samples, shard_size, num_shards, fields
    DIR/shards/00000.zip       samples [0, shard_size), ...

A shard is a zip archive (stored, or deflated when ``compress``) of ``index.json`` (the samples'
scalar fields and array names) and one ``.npy`` member per array field per sample
(``000017/rgb.npy``). Members are written in a fixed order with a fixed timestamp, so the same
samples give the same bytes. A shard is written to a temporary file in the same directory and
renamed into place: a shard file that exists is complete, a killed run leaves at most a temporary
file, and a rerun skips finished shards. Each member carries its CRC-32, so a truncated or
corrupted shard is detected when read (:meth:`HOIDataset.verify` checks all of them).

Sample ``i`` of a generated dataset must depend only on ``(seed, i)`` (the data engine seeds it
so), which makes the shards independent: ``shards=(k, n)`` writes every shard ``j`` with
``j % n == k`` (a cluster array job), ``workers`` local processes share the pending shards.

:func:`write_dataset` holds the directory's lock (:mod:`hoikit.jobs.lock`) while it writes: a
second job on the same directory is refused, naming the first, except that the slices of one
dataset (``shards=(k, n)``, different ``k``) may run together. Its workers end with it (SIGKILL
included); on SIGINT / SIGTERM it stops them, keeps the finished shards and raises
:class:`hoikit.jobs.JobStopped`. A run that fails before it finished a shard leaves nothing behind
(no manifest), so a corrected rerun starts afresh.
"""

from __future__ import annotations

import io
import json
import os
import signal
import sys
import threading
import time
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence, TextIO

import numpy as np

from .. import __version__
from ..jobs import FolderLock, JobStopped, ProgressBar, atomic_write_bytes, die_with_parent, signal_name
from .schema import FIELDS, SCHEMA_VERSION, HOISample

__all__ = ["StoreWriter", "HOIDataset", "CorruptShardError", "write_dataset", "read_manifest", "parse_shard_spec",
           "shard_size_for", "MANIFEST", "FORMAT"]

MANIFEST = "manifest.json"
FORMAT = "hoikit-store"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_SCALAR = ("str", "int")


class CorruptShardError(ValueError):
    """A shard that is missing, truncated or fails its checksums."""


def _atomic_create_bytes(path: Path, data: bytes) -> bool:
    """Write ``path`` atomically unless it exists (then leave it): False when it existed."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    try:
        os.link(tmp, path)  # fails on an existing path: two writers never both create it
    except FileExistsError:
        return False
    except OSError:  # a filesystem without hard links
        if path.exists():
            return False
        os.replace(tmp, path)
        return True
    finally:
        tmp.unlink(missing_ok=True)
    return True


def _json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=1, sort_keys=True, default=_json_default) + "\n").encode()


def _json_default(o: Any):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_manifest(root: str | Path) -> dict:
    """The manifest of a dataset directory, validated.

    Raises:
        FileNotFoundError: no directory or no manifest (with what was expected where).
        ValueError: not a hoikit store, or a schema version this hoikit does not read.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset directory {root} does not exist; create it with `hoikit data generate --out {root}`")
    p = root / MANIFEST
    if not p.is_file():
        raise FileNotFoundError(f"{p} is missing: {root} is not a hoikit dataset (expected {MANIFEST} written by "
                                "`hoikit data generate` or `hoikit data convert`)")
    try:
        m = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{p} is not valid JSON ({e}); regenerate the dataset") from e
    if m.get("format") != FORMAT:
        raise ValueError(f"{p} is not a {FORMAT} manifest (format={m.get('format')!r})")
    if m.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{root} uses sample schema version {m.get('schema_version')}, this hoikit reads version "
                         f"{SCHEMA_VERSION}; regenerate or convert the dataset with this hoikit")
    for k in ("num_samples", "shard_size", "num_shards"):
        if not isinstance(m.get(k), int) or m[k] < (0 if k == "num_samples" else 1):
            raise ValueError(f"{p}: bad {k!r} = {m.get(k)!r}")
    return m


def parse_shard_spec(spec: str | None) -> tuple[int, int] | None:
    """``"i/N"`` -> ``(i, N)`` (0-based slice ``i`` of ``N``); None passes through."""
    if spec is None:
        return None
    try:
        i, n = (int(x) for x in str(spec).split("/"))
    except ValueError:
        raise ValueError(f"--shard must look like i/N (e.g. 0/4), got {spec!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"--shard {spec}: need 0 <= i < N")
    return i, n


def shard_size_for(num_samples: int, max_shard_size: int, workers: int = 1, multiple: int = 1) -> int:
    """Samples per shard: ``max_shard_size``, smaller when that would give fewer shards than
    ``workers`` (each worker gets a shard, and each finished one is kept on a kill).

    Args:
        num_samples: samples of the dataset.
        max_shard_size: the largest shard wanted.
        workers: local worker processes.
        multiple: the shard size stays a multiple of this (a sequence's length).
    """
    if max_shard_size < 1 or multiple < 1:
        raise ValueError(f"need max_shard_size >= 1 and multiple >= 1, got {max_shard_size}, {multiple}")
    if -(-num_samples // max_shard_size) >= workers:
        return max_shard_size
    per_worker = -(-max(1, num_samples) // max(1, workers))
    return max(multiple, min(max_shard_size, -(-per_worker // multiple) * multiple))


def _encode_shard(samples: Sequence[HOISample], first: int, compress: bool) -> bytes:
    buf = io.BytesIO()
    comp = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    index = {"first": first, "count": len(samples), "samples": []}
    with zipfile.ZipFile(buf, "w") as zf:
        for k, s in enumerate(samples):
            if not isinstance(s, HOISample):
                raise ValueError(f"sample {first + k} is a {type(s).__name__}, expected HOISample")
            s.validate()
            scalars, arrays = {}, []
            for name, v in s.to_dict().items():
                if FIELDS[name].dtype in _SCALAR:
                    scalars[name] = v.item() if isinstance(v, np.generic) else v
                    continue
                arrays.append(name)
                b = io.BytesIO()
                np.lib.format.write_array(b, v if v.flags.c_contiguous else v.copy(order="C"), allow_pickle=False)
                info = zipfile.ZipInfo(f"{k:06d}/{name}.npy", date_time=_ZIP_TIME)
                info.compress_type = comp
                zf.writestr(info, b.getvalue(), compresslevel=1 if compress else None)
            index["samples"].append({"scalars": scalars, "arrays": arrays})
        info = zipfile.ZipInfo("index.json", date_time=_ZIP_TIME)
        info.compress_type = zipfile.ZIP_DEFLATED
        zf.writestr(info, _json_bytes(index))
    return buf.getvalue()


class StoreWriter:
    """Creates (or reopens, to resume) a dataset directory and writes its shards atomically.

    Args:
        root: the dataset directory.
        num_samples: total number of samples.
        shard_size: samples per shard (the last may be shorter).
        meta: what produced the data: ``source`` (e.g. ``"synth"``, ``"dexycb"``), ``preset``,
            ``config`` (a JSON-able dict), ``seed``; stored in the manifest.
        compress: deflate array members (level 1; ~2x smaller images, slower writes).
        replace_empty: a manifest of other parameters whose dataset has no shard yet (a run killed
            before it finished one) is replaced rather than refused; only for a caller that holds
            the directory alone.

    It takes no lock: :func:`write_dataset` holds the directory's lock around it.

    Attributes:
        created: this writer made the manifest (the directory held no dataset).

    Raises:
        ValueError: ``root`` already holds a dataset made with different parameters (resuming
            needs exactly the same ones; use another directory or delete it).
    """

    def __init__(self, root: str | Path, num_samples: int, shard_size: int, meta: dict | None = None,
                 compress: bool = False, replace_empty: bool = False):
        if num_samples < 0:
            raise ValueError(f"num_samples must be >= 0, got {num_samples}")
        if shard_size < 1:
            raise ValueError(f"shard_size must be >= 1, got {shard_size}")
        self.root = Path(root)
        self.num_samples, self.shard_size, self.compress = int(num_samples), int(shard_size), bool(compress)
        self.num_shards = max(1, -(-self.num_samples // self.shard_size))
        meta = json.loads(_json_bytes(dict(meta or {})))
        manifest = {
            "format": FORMAT, "schema_version": SCHEMA_VERSION, "hoikit_version": __version__,
            "num_samples": self.num_samples, "shard_size": self.shard_size, "num_shards": self.num_shards,
            "compress": self.compress, **{k: v for k, v in meta.items() if k not in ("format", "schema_version")},
        }
        (self.root / "shards").mkdir(parents=True, exist_ok=True)
        p = self.root / MANIFEST
        self.created = False
        if not p.exists():
            manifest["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            self.created = _atomic_create_bytes(p, _json_bytes(manifest))
        if self.created:
            self.manifest = manifest
        else:
            old = read_manifest(self.root)
            ignore = {"hoikit_version", "created"}
            diff = sorted(k for k in set(old) | set(manifest) if k not in ignore and old.get(k) != manifest.get(k))
            if diff and replace_empty and not any((self.root / "shards").glob("*.zip")):
                manifest["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
                atomic_write_bytes(p, _json_bytes(manifest))
                old, diff, self.created = manifest, [], True
            if diff:
                raise ValueError(f"{self.root} already holds a dataset made with other parameters (differs in "
                                 f"{', '.join(diff)}); to resume, pass exactly the same arguments; otherwise choose "
                                 "another --out or delete the directory")
            self.manifest = old

    def shard_path(self, i: int) -> Path:
        return self.root / "shards" / f"{i:05d}.zip"

    def shard_range(self, i: int) -> range:
        """Sample indices of shard ``i``."""
        if not 0 <= i < self.num_shards:
            raise ValueError(f"shard {i} out of range [0, {self.num_shards})")
        return range(i * self.shard_size, min((i + 1) * self.shard_size, self.num_samples))

    def is_done(self, i: int) -> bool:
        return self.shard_path(i).is_file()

    def pending(self, subset: tuple[int, int] | None = None) -> list[int]:
        """Shards not yet written, optionally only slice ``k`` of ``n`` (``j % n == k``)."""
        k, n = subset or (0, 1)
        return [j for j in range(self.num_shards) if j % n == k and not self.is_done(j)]

    def write_shard(self, i: int, samples: Sequence[HOISample]) -> Path:
        """Validate and write shard ``i`` atomically (its samples, in order)."""
        r = self.shard_range(i)
        if len(samples) != len(r):
            raise ValueError(f"shard {i} holds samples {r.start}..{r.stop - 1} ({len(r)}), got {len(samples)}")
        data = _encode_shard(samples, r.start, self.compress)
        path = self.shard_path(i)
        atomic_write_bytes(path, data)
        return path

    def complete(self) -> bool:
        return not self.pending()

    def remove_stale_temps(self, shards: Iterable[int]) -> int:
        """Delete the temporary files a killed writer left for ``shards`` (``.00007.zip.tmp-PID``);
        call it only for shards this run owns. Returns how many were removed."""
        n = 0
        for i in shards:
            for t in (self.root / "shards").glob(f".{self.shard_path(i).name}.tmp-*"):
                t.unlink(missing_ok=True)
                n += 1
        return n

    def done_count(self) -> int:
        """How many shards exist."""
        return sum(self.is_done(i) for i in range(self.num_shards))

    def remove_if_empty(self) -> bool:
        """Delete the manifest and the ``shards`` folder when no shard exists (a run that wrote
        nothing leaves nothing); True when removed. Call it only while holding the directory alone."""
        if self.done_count():
            return False
        self.remove_stale_temps(range(self.num_shards))
        (self.root / MANIFEST).unlink(missing_ok=True)
        try:
            (self.root / "shards").rmdir()
        except OSError:
            pass
        return True


def _worker_init(parent: int | None = None) -> None:
    """A generation worker: it ends with its parent (:func:`hoikit.jobs.die_with_parent`; SIGINT
    and SIGTERM are left to the parent, which stops its workers itself), and it runs one thread
    for every library that would start its own pool (torch, OpenMP, libigl, Mesa's llvmpipe): k
    workers on k cores instead of k x cores threads."""
    die_with_parent(parent)
    for var in ("OMP_NUM_THREADS", "IGL_NUM_THREADS", "LP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _run_shard(args) -> tuple[int, int, dict]:
    writer, make_sample, i = args
    samples, stats = [], {}
    for idx in writer.shard_range(i):
        s = make_sample(idx)
        samples.append(s)
    if hasattr(make_sample, "pop_stats"):
        stats = make_sample.pop_stats()
    writer.write_shard(i, samples)
    return i, len(samples), stats


#: How many times :func:`write_dataset` restarts its worker pool after a worker died.
POOL_RESTARTS = 2


@contextmanager
def _stop_signals_blocked() -> Iterator[None]:
    """Block SIGINT and SIGTERM in this thread for the block. Processes started meanwhile inherit
    the mask, so a signal to the whole process group (a Ctrl-C) never ends a starting worker (each
    ignores them once started: this process stops its workers); one that reaches this process
    meanwhile is delivered after the block."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _stop_pool(pool) -> None:
    """End a pool now: cancel what has not started and kill the workers (a shard in the making is
    lost; its temporary file is removed by the caller)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.kill()
    for p in procs:
        p.join(timeout=10)


def _run_pool(w: StoreWriter, make_sample, todo: list[int], workers: int, account, shards) -> None:
    """Run the pending shards on ``workers`` spawned processes. A worker that dies (a native crash,
    the OOM killer) breaks the pool: the shards it left unwritten are retried on a fresh pool, up to
    :data:`POOL_RESTARTS` times, then a RuntimeError names them. Written shards are never redone.
    (``multiprocessing.Pool`` would silently replace the dead worker and wait forever for its shard.)
    Any other exception (a bad sample, an interrupt) kills the workers before it propagates."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")  # a fresh interpreter per worker: no inherited GL / torch threads
    for attempt in range(POOL_RESTARTS + 1):
        futures, seen = [], set()
        pool = ProcessPoolExecutor(min(workers, len(todo)), mp_context=ctx, initializer=_worker_init,
                                   initargs=(os.getpid(),))
        try:
            with _stop_signals_blocked():  # workers are spawned on submit: they start with these blocked
                futures = [pool.submit(_run_shard, (w, make_sample, i)) for i in todo]
            for fut in as_completed(futures):
                _, n, st = fut.result()
                seen.add(fut)
                account(n, st)
            pool.shutdown()
            return
        except BrokenProcessPool as e:
            _stop_pool(pool)
            for fut in futures:  # shards finished before the break still count
                if fut not in seen and fut.done() and not fut.cancelled() and fut.exception() is None:
                    account(*fut.result()[1:])
            todo = w.pending(shards)
            w.remove_stale_temps(todo)  # the pool's other workers are killed mid-write
            if attempt == POOL_RESTARTS:
                raise RuntimeError(
                    f"a generation worker died {attempt + 1} times (a crash in native code or the OOM killer) with "
                    f"shards {todo} of {w.root} unwritten; the {w.num_shards - len(w.pending())} shards written are "
                    f"kept: rerun the same command to resume, with --workers 1 to see the crash") from e
            print(f"\nwarning: a generation worker died; restarting the pool for the {len(todo)} unwritten shards",
                  file=sys.stderr, flush=True)
        except BaseException:
            _stop_pool(pool)
            raise


def write_dataset(root: str | Path, num_samples: int, make_sample: Callable[[int], HOISample], shard_size: int = 64,
                  meta: dict | None = None, shards: tuple[int, int] | None = None, workers: int = 1,
                  compress: bool = False, progress: bool = True, stats_line: Callable[[dict], str] | None = None,
                  stream: TextIO | None = None) -> StoreWriter:
    """Fill a dataset directory: every pending shard (of slice ``shards``), resumable.

    Args:
        root: the dataset directory.
        num_samples: total samples of the dataset.
        make_sample: ``index -> HOISample``; must depend only on the index (and its own config),
            be picklable when ``workers > 1``, and may expose ``pop_stats() -> dict`` (summed over
            shards and shown by ``stats_line``).
        shard_size, meta, compress: see :class:`StoreWriter`.
        shards: ``(k, n)``: write only shards ``j % n == k``.
        workers: local processes (spawned, each with its own ``make_sample`` copy).
        progress: draw the progress bar.
        stats_line: turns the accumulated statistics into the bar's extra text.

    Returns:
        the :class:`StoreWriter` (``complete()`` says whether every shard exists).

    Raises:
        hoikit.jobs.FolderLockedError: another job writes ``root`` (the message names it).
        hoikit.jobs.JobStopped: SIGINT / SIGTERM (or a ``KeyboardInterrupt``); the finished
            shards are kept and the workers are gone.
        ValueError: ``root`` holds a dataset made with other parameters, or a bad sample.
    """
    locks = [FolderLock(root, shared=shards is not None)]
    if shards is not None:  # slices of one dataset run together; one job per slice
        locks.append(FolderLock(root, name=f".hoikit-shard-{shards[0]}-of-{shards[1]}.lock"))
    w = None
    try:
        for lock in locks:
            lock.acquire()
        w = StoreWriter(root, num_samples, shard_size, meta, compress, replace_empty=shards is None)
        _fill(w, make_sample, shards, workers, progress, stats_line, stream)
    except BaseException as e:
        if w is None:
            raise
        w.remove_stale_temps(w.pending(shards))  # the shards in the making when it failed
        empty = []  # rolled back: this run made the manifest and no shard exists

        def rollback() -> None:
            empty.append(w.remove_if_empty())

        for lock in reversed(locks):
            lock.release(cleanup=rollback if w.created and lock is locks[0] else None)
        if isinstance(e, KeyboardInterrupt):
            signum = e.signum if isinstance(e, JobStopped) else int(signal.SIGINT)
            kept = (f"nothing was written to {w.root}" if any(empty) else
                    f"{w.done_count()} of {w.num_shards} shards of {w.root} are written and kept; rerun the same "
                    "command to finish")
            raise JobStopped(signum, f"generation stopped by {signal_name(signum)}: {kept}") from None
        raise
    finally:
        for lock in reversed(locks):
            lock.release()
    return w


def _fill(w: StoreWriter, make_sample, shards, workers: int, progress: bool, stats_line, stream) -> None:
    todo = w.pending(shards)
    w.remove_stale_temps(todo)  # left by a killed earlier run
    bar = ProgressBar(sum(len(w.shard_range(i)) for i in todo), stream=stream, enabled=progress, label="dataset")
    total: dict = {}

    def account(n: int, st: dict) -> None:
        for k, v in st.items():
            total[k] = total.get(k, 0) + v
        bar.advance(n, stats_line(total) if stats_line else "")

    try:
        if workers <= 1 or len(todo) <= 1:
            for i in todo:
                _, n, st = _run_shard((w, make_sample, i))
                account(n, st)
        else:
            _run_pool(w, make_sample, todo, workers, account, shards)
    finally:
        bar.close()
        w.stats = total


@dataclass
class _ShardIndex:
    first: int
    samples: list


class HOIDataset:
    """Random-access torch-style ``Dataset`` over a store directory, returning :class:`HOISample`.

    Args:
        root: the dataset directory.
        fields: the fields to load (default: all present); asking for a field the dataset does
            not have raises a ValueError listing the ones it has.
        check_complete: raise at construction when shards are missing (a generation that has not
            finished); False opens the shards that exist (indices of missing ones raise).

    Raises:
        FileNotFoundError / ValueError: missing directory or manifest, bad schema version,
            missing shards (with the command that finishes them).
        CorruptShardError (a ValueError): a truncated or corrupted shard, naming it.
    """

    def __init__(self, root: str | Path, fields: Iterable[str] | None = None, check_complete: bool = True):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.num_samples = self.manifest["num_samples"]
        self.shard_size = self.manifest["shard_size"]
        self.num_shards = self.manifest["num_shards"]
        missing = [i for i in range(self.num_shards) if self.num_samples and not self._path(i).is_file()]
        if missing and check_complete:
            shown = ", ".join(map(str, missing[:10])) + (" ..." if len(missing) > 10 else "")
            raise FileNotFoundError(f"{self.root} is incomplete: {len(missing)} of {self.num_shards} shards missing "
                                    f"({shown}); rerun the same `hoikit data generate` (or convert) command to finish it")
        self.fields = None
        if fields is not None:
            fields = tuple(fields)
            bad = [f for f in fields if f not in FIELDS]
            if bad:
                raise ValueError(f"unknown fields {bad}; the schema has {list(FIELDS)}")
            have = self.manifest.get("fields")
            if have is not None:
                lacking = [f for f in fields if f not in have]
                if lacking:
                    raise ValueError(f"{self.root} has no field(s) {lacking}; it has {have}")
            self.fields = fields
        self._zips: dict[int, zipfile.ZipFile] = {}
        self._index: dict[int, _ShardIndex] = {}
        self._pid = os.getpid()

    def _path(self, i: int) -> Path:
        return self.root / "shards" / f"{i:05d}.zip"

    def __len__(self) -> int:
        return self.num_samples

    def _corrupt(self, i: int, why: str) -> CorruptShardError:
        return CorruptShardError(f"shard {self._path(i)} is corrupt ({why}); delete it and rerun the same "
                                 "`hoikit data generate` (or convert) command to rewrite it")

    def _open(self, i: int) -> tuple[zipfile.ZipFile, _ShardIndex]:
        if os.getpid() != self._pid:  # a DataLoader worker: don't share file handles across processes
            self._zips, self._index, self._pid = {}, {}, os.getpid()
        if i not in self._zips:
            p = self._path(i)
            if not p.is_file():
                raise FileNotFoundError(f"shard {p} is missing; rerun the same `hoikit data generate` command to write it")
            try:
                zf = zipfile.ZipFile(p)
                idx = json.loads(zf.read("index.json"))
            except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, OSError, EOFError) as e:
                raise self._corrupt(i, str(e) or type(e).__name__) from e
            want = len(range(i * self.shard_size, min((i + 1) * self.shard_size, self.num_samples)))
            if idx.get("count") != want or idx.get("first") != i * self.shard_size:
                raise self._corrupt(i, f"holds {idx.get('count')} samples from {idx.get('first')}, expected {want} "
                                       f"from {i * self.shard_size}")
            self._zips[i], self._index[i] = zf, _ShardIndex(idx["first"], idx["samples"])
        return self._zips[i], self._index[i]

    def __getitem__(self, index: int) -> HOISample:
        if not isinstance(index, (int, np.integer)):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        n = self.num_samples
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"index {index} out of range for a dataset of {n} samples")
        i = int(index) // self.shard_size
        zf, idx = self._open(i)
        k = int(index) - idx.first
        entry = idx.samples[k]
        want = self.fields
        d: dict[str, Any] = {}
        for name, v in entry["scalars"].items():
            if want is None or name in want:
                d[name] = v
        for name in entry["arrays"]:
            if want is not None and name not in want:
                continue
            try:
                with zf.open(f"{k:06d}/{name}.npy") as f:
                    d[name] = np.lib.format.read_array(io.BytesIO(f.read()), allow_pickle=False)
            except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as e:
                raise self._corrupt(i, f"sample {index} field {name}: {e}") from e
        if want is not None:
            lacking = [f for f in want if f not in d]
            if lacking:
                raise ValueError(f"sample {index} of {self.root} has no field(s) {lacking}")
        return HOISample.from_dict(d)

    def verify(self, progress: bool = False) -> None:
        """Read every member of every shard and check its CRC-32.

        Raises:
            CorruptShardError naming the first bad shard.
        """
        bar = ProgressBar(self.num_shards, enabled=progress, label="verify", unit="shards")
        for i in range(self.num_shards):
            if not self.num_samples:
                break
            zf, _ = self._open(i)
            try:
                bad = zf.testzip()
            except (zipfile.BadZipFile, OSError, EOFError) as e:
                raise self._corrupt(i, str(e)) from e
            if bad is not None:
                raise self._corrupt(i, f"member {bad} fails its CRC-32")
            bar.advance(1)
        bar.close()

    def close(self) -> None:
        for zf in self._zips.values():
            zf.close()
        self._zips, self._index = {}, {}

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_zips"], d["_index"] = {}, {}
        return d

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
