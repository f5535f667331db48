"""``hoikit data convert``: write a public dataset (through its adapter) into hoikit's sharded store.

    hoikit data convert --from dexycb --root /data/dex-ycb --split s0_test --out data/dexycb_s0_test \\
        [--shard-size 64] [--mano /models/mano] [--set depth=false] [--workers 4] [--limit 100]

A thin layer over :func:`hoikit.data.adapters.convert`. The conversion is resumable: rerunning the same command skips the shards already written (the
store refuses an output folder made with other arguments). The manifest records the dataset, split,
root and adapter options. ``hoikit eval`` then scores predictions on it with the dataset's protocol
(``hoikit.data.adapters.PROTOCOL_OF``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..data.adapters.conversion import convert

__all__ = ["add_convert_parser"]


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
