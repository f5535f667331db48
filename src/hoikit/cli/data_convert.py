"""``hoikit data convert``: write a public dataset (through its adapter) into hoikit's sharded store.

    hoikit data convert --from dexycb --root /data/dex-ycb --split s0_test --out data/dexycb_s0_test \\
        [--shard-size 64] [--mano /models/mano] [--set depth=false] [--workers 4] [--limit 100]

The conversion is resumable: rerunning the same command skips the shards already written (the
store refuses an output folder made with other arguments). The manifest records the dataset, split,
root and adapter options. ``hoikit eval`` then scores predictions on it with the dataset's protocol
(``hoikit.data.adapters.PROTOCOL_OF``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_convert_parser", "convert", "AdapterMaker"]


class AdapterMaker:
    """Picklable ``index -> HOISample`` for :func:`hoikit.data.write_dataset`: it opens the adapter
    lazily (once per process) and depends only on the index."""

    def __init__(self, name: str, root: str, split: str, options: dict):
        self.name, self.root, self.split, self.options = name, root, split, dict(options)
        self._ds = None

    @property
    def dataset(self):
        if self._ds is None:
            from ..data.adapters import open_dataset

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

    from ..data import write_dataset
    from ..data.adapters import ADAPTERS, SPLITS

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
    from ..data.checks import check_output_dir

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


def _run(args: argparse.Namespace) -> int:
    from .data import parse_set

    options = parse_set(args.set, what="an adapter option")
    if args.mano is not None:
        options["mano"] = str(args.mano)
    w = convert(args.dataset, args.root, args.split, args.out, shard_size=args.shard_size, options=options,
                workers=args.workers, compress=args.compress, limit=args.limit, progress=not args.no_progress)
    done = sum(w.is_done(i) for i in range(w.num_shards))
    print(f"{args.out}: {w.num_samples} samples of {args.dataset}:{w.manifest.get('split')}, "
          f"{done}/{w.num_shards} shards complete")
    return 0


def add_convert_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``convert`` to the ``hoikit data`` sub-command group (``subparsers`` from ``add_subparsers``)."""
    from ..data.adapters import ADAPTERS, SPLITS

    splits = "; ".join(f"{k}: {', '.join(v[:3])}{', ...' if len(v) > 3 else ''}" for k, v in SPLITS.items())
    p = subparsers.add_parser(
        "convert", help="convert a public dataset (ObMan, DexYCB, HO3D, ...) into hoikit's store",
        description="Read a public dataset in its published format with its hoikit adapter and write it into "
                    "hoikit's sharded store (resumable: rerun the same command to finish it). Splits: " + splits)
    p.add_argument("--from", dest="dataset", required=True, choices=sorted(ADAPTERS), help="the dataset")
    p.add_argument("--root", type=Path, required=True, help="the dataset's folder as downloaded / unzipped")
    p.add_argument("--split", default=None, help="the split (default: the dataset's benchmark split)")
    p.add_argument("--out", type=Path, required=True, help="output store folder")
    p.add_argument("--shard-size", type=int, default=64, help="samples per shard (default 64)")
    p.add_argument("--mano", type=Path, default=None,
                   help="folder or file of the official MANO model (MANO_RIGHT.pkl / MANO_LEFT.pkl): enables MANO "
                        "poses and meshes where the dataset stores MANO parameters")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="an adapter option (JSON value), e.g. depth=false, filtered=false, split_file=/x.json")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--compress", action="store_true", help="deflate array members (smaller, slower)")
    p.add_argument("--limit", type=int, default=None, help="convert only the first N samples")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
    return p
