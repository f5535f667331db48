"""``hoikit data ...``: generate synthetic datasets, look at samples, summarise a dataset."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

__all__ = ["add_parser", "parse_set"]


def parse_set(items: list[str] | None, what: str = "a DataConfig field") -> dict:
    """``--set name=value`` pairs; values parsed as JSON when they are (numbers, lists, true/false)."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ValueError(f"--set expects name=value ({what}), got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _generate(args: argparse.Namespace) -> int:
    from ..data.store import parse_shard_spec
    from ..data.synth.generate import generate

    t0 = time.perf_counter()
    w = generate(args.out, args.num, preset=args.preset, seed=args.seed, shards=parse_shard_spec(args.shard),
                 workers=args.workers, shard_size=args.shard_size, progress=not args.no_progress,
                 compress=args.compress, **parse_set(args.set))
    dt = time.perf_counter() - t0
    st = getattr(w, "stats", {})
    n = int(st.get("samples", 0))
    done = sum(w.is_done(i) for i in range(w.num_shards))
    msg = f"{args.out}: {done}/{w.num_shards} shards complete"
    if n:
        msg += f"; made {n} samples in {dt:.1f} s ({n / dt:.1f} samples/s)"
    if st.get("grasp_attempts"):
        msg += f"; grasp acceptance {st.get('grasps', 0) / st['grasp_attempts']:.1%}"
    print(msg)
    return 0


def _show(args: argparse.Namespace) -> int:
    from ..data import HOIDataset
    from ..data.checks import check_output_file, resolve_index
    from ..report.mesh_figure import FIGURE_SUFFIXES
    from ..report.samples import contact_sheet

    ds = HOIDataset(args.dir, check_complete=False)
    index = resolve_index(args.index, len(ds), "--index", str(args.dir))
    out = Path(args.out) if args.out else Path(args.dir) / "show" / f"sample_{index:06d}.png"
    check_output_file(out, "--out", FIGURE_SUFFIXES)
    print(contact_sheet(ds[index], out))
    return 0


def _stats(args: argparse.Namespace) -> int:
    import numpy as np

    from ..data import HOIDataset
    from ..data.checks import check_output_file
    from ..report.mesh_figure import FIGURE_SUFFIXES
    from ..report.samples import dataset_stats, stats_figure

    ds = HOIDataset(args.dir, check_complete=False)
    out = Path(args.out) if args.out else Path(args.dir) / "stats.png"
    check_output_file(out, "--out", FIGURE_SUFFIXES)
    check_output_file(out.with_suffix(".json"), "--out (its .json)")
    st = dataset_stats(ds, limit=args.limit)
    print(f"{args.dir}: {st['samples']} samples ({ds.manifest.get('preset', ds.manifest.get('source', '?'))})")
    occ = st["occlusion"]
    if len(occ):
        q = np.percentile(occ, [10, 50, 90])
        print(f"  hand occlusion ratio: mean {occ.mean():.3f}, p10/p50/p90 {q[0]:.3f}/{q[1]:.3f}/{q[2]:.3f}")
    if st["joint_visible"] is not None:
        jv = st["joint_visible"]
        print(f"  joint visibility: mean {jv.mean():.3f}, fingertips {jv[[4, 8, 12, 16, 20]].mean():.3f}")
    if st["families"]:
        print("  object families: " + ", ".join(f"{k} {v}" for k, v in st["families"].items()))
    if len(st["penetration_mm"]):
        c, p = st["contact_fraction"], st["penetration_mm"]
        print(f"  contact: {c.mean():.1%} of hand vertices within 2 mm; max penetration mean {p.mean():.2f} mm, "
              f"p90 {np.percentile(p, 90):.2f} mm")
    print(f"  wrote {stats_figure(st, out)}")
    js = out.with_suffix(".json")
    tmp = js.with_name(js.name + ".tmp")
    tmp.write_text(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in st.items()}, indent=1))
    tmp.replace(js)
    print(f"  wrote {js}")
    return 0


def add_parser(sub) -> None:
    from ..data.synth.presets import PRESETS

    p = sub.add_parser("data", help="synthetic datasets: generate, show, stats, convert",
                       description="Make, inspect and convert hoikit datasets.")
    ds = p.add_subparsers(dest="data_cmd", required=True, metavar="{generate,show,stats,convert}")
    g = ds.add_parser("generate", help="generate a synthetic dataset (resumable, sharded)",
                      description="Generate synthetic hand(-object) samples into a sharded store. Rerunning the same "
                                  "command resumes; --shard i/N makes one slice (cluster array jobs).")
    g.add_argument("--preset", default="paired", choices=list(PRESETS), help="dataset preset (default: paired)")
    g.add_argument("--num", type=int, required=True, help="number of samples")
    g.add_argument("--out", type=Path, required=True, help="dataset directory")
    g.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    g.add_argument("--shard", default=None, help="generate only slice i/N of the shards, e.g. 0/4")
    g.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    g.add_argument("--shard-size", type=int, default=None, help="samples per shard (default: by preset)")
    g.add_argument("--compress", action="store_true", help="deflate shard members (smaller, slower)")
    g.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a DataConfig field (repeatable)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.set_defaults(func=_generate)
    s = ds.add_parser("show", help="PNG contact sheet of one sample", description="Draw every image and mask of a "
                      "sample, with its 2D joints, into a PNG.")
    s.add_argument("dir", type=Path, help="dataset directory")
    s.add_argument("--index", type=int, default=0, help="sample index (default 0; negative counts from the end, -1: the last)")
    s.add_argument("--out", type=Path, default=None,
                   help="figure path, .png, .jpg, .pdf or .svg (default DIR/show/sample_<i>.png)")
    s.set_defaults(func=_show)
    t = ds.add_parser("stats", help="dataset statistics (occlusion, visibility, families, contact)",
                      description="Summarise a dataset; writes a PNG and a JSON beside it.")
    t.add_argument("dir", type=Path, help="dataset directory")
    t.add_argument("--limit", type=int, default=None, help="use the first N samples only (N >= 1)")
    t.add_argument("--out", type=Path, default=None,
                   help="figure path, .png, .jpg, .pdf or .svg, the JSON beside it (default DIR/stats.png)")
    t.set_defaults(func=_stats)
    from .data_convert import add_convert_parser

    add_convert_parser(ds)
