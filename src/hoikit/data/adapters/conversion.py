"""Converting a public dataset (through its adapter) into hoikit's sharded store: the library side
of ``hoikit data convert``.

The conversion is resumable: running it again skips the shards already written (the store
refuses an output folder made with other arguments). The manifest records the dataset, split,
root and adapter options.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["convert", "AdapterMaker"]


class AdapterMaker:
    """Picklable ``index -> HOISample`` for :func:`hoikit.data.write_dataset`: it opens the adapter
    lazily (once per process) and depends only on the index."""

    def __init__(self, name: str, root: str, split: str, options: dict):
        self.name, self.root, self.split, self.options = name, root, split, dict(options)
        self._ds = None

    @property
    def dataset(self):
        if self._ds is None:
            from . import open_dataset

            self._ds = open_dataset(self.name, self.root, self.split, **self.options)
        return self._ds

    def __call__(self, index: int):
        return self.dataset[index]

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_ds"] = None
        return d


def convert(name: str, root, split: str | None, out, shard_size: int = 64, options: dict | None = None,
            workers: int = 1, compress: bool = False, limit: int | None = None, progress: bool = True):
    """Convert ``name``'s ``split`` under ``root`` into a store at ``out``; returns the StoreWriter.

    Raises:
        ValueError / FileNotFoundError: unknown dataset or options, wrong root, missing files (from
            the adapter, naming what was expected where), a ``workers`` or ``shard_size`` below 1,
            an ``out`` that is a file or not writable, or one made with other arguments.
    """
    import inspect

    from .. import write_dataset
    from . import ADAPTERS, SPLITS

    if name not in ADAPTERS:
        raise ValueError(f"unknown dataset {name!r}; choose one of {sorted(ADAPTERS)}")
    split = split or SPLITS[name][0]
    options = dict(options or {})
    params = inspect.signature(ADAPTERS[name]).parameters
    bad = sorted(k for k in options if k not in params or k in ("root", "split"))
    if bad:
        allowed = [k for k in params if k not in ("root", "split")]
        raise ValueError(f"{name} has no option(s) {bad}; its options are {allowed}")
    if limit is not None and limit < 0:
        raise ValueError(f"--limit must be >= 0, got {limit}")
    if workers < 1:
        raise ValueError(f"--workers {workers}: expected at least 1 worker process; fix: --workers 1 (or the CPU count)")
    if shard_size < 1:
        raise ValueError(f"--shard-size {shard_size}: expected at least 1 sample per shard; fix: e.g. --shard-size 64")
    from ..checks import check_output_dir

    check_output_dir(out, "--out")
    root = str(Path(root).expanduser().resolve())
    maker = AdapterMaker(name, root, split, options)
    ds = maker.dataset
    n = len(ds) if limit is None else min(limit, len(ds))
    meta = {"source": name, "split": split, "root": root, "config": {k: (str(v) if isinstance(v, Path) else v)
                                                                    for k, v in options.items()},
            "adapter_samples": len(ds)}
    if limit is not None:
        meta["limit"] = n
    return write_dataset(out, n, maker, shard_size=shard_size, meta=meta, workers=workers, compress=compress,
                         progress=progress)
