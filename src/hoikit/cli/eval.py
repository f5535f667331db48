"""``hoikit eval ...``: score predictions with a benchmark protocol."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._lock import writes_folder

__all__ = ["add_parser", "load_arrays"]


def load_arrays(path: Path, what: str = "--pred") -> dict:
    """Arrays of an .npz file as a dict (a missing, empty, corrupt or non-.npz file gets a clear
    error naming ``what``, the option that gave the path)."""
    import zipfile

    import numpy as np

    path = Path(path)
    form = "an .npz with at least 'joints' (N, 21, 3) in metres (np.savez(path, joints=...))"
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no such file: {path} (expected {form})")
    try:
        z = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        why = "an empty file" if path.stat().st_size == 0 else f"unreadable: {str(e) or type(e).__name__}"
        raise ValueError(f"{what} {path}: not a readable .npz file ({why}); fix: give {form}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ValueError(f"{what} {path}: holds one array (an .npy), not named arrays; fix: give {form}")
    try:
        with z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ValueError(f"{what} {path}: not a readable .npz file ({str(e) or type(e).__name__}); fix: give {form}") from None


def _metrics(args: argparse.Namespace) -> int:
    from ..data.checks import check_output_dir
    from ..metrics.protocols import evaluate
    from ..report import pck_figure

    pred, gt = load_arrays(args.pred, "--pred"), load_arrays(args.gt, "--gt")
    out = check_output_dir(args.out, "--out")
    metrics, curves = evaluate(pred, gt, args.protocol, allow_open=args.allow_open, n_samples=args.samples)
    out.mkdir(parents=True, exist_ok=True)
    width = max(len(k) for k in metrics)
    print(f"protocol {args.protocol}: {int(metrics['samples'])} samples")
    for k, v in metrics.items():
        if k != "samples":
            print(f"  {k:<{width}}  {v:10.4f}")
    tmp = out / "metrics.json.tmp"
    tmp.write_text(json.dumps({"protocol": args.protocol, "metrics": metrics}, indent=2))
    tmp.replace(out / "metrics.json")
    print(f"  wrote {out / 'metrics.json'}")
    if curves:
        png = pck_figure(curves, out / "pck.png", title=f"{args.protocol} 3D PCK")
        print(f"  wrote {png}")
    return 0


def _load_doc(path: Path) -> dict:
    path = Path(path)
    f = path / "metrics.json" if path.is_dir() else path
    if not f.is_file():
        raise FileNotFoundError(f"no such file: {f} (give the metrics.json, or its folder, that `hoikit eval da-pose` "
                                "or `hoikit eval rgbd-recon --out DIR` wrote)")
    try:
        doc = json.loads(f.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{f} is not valid JSON ({e}); re-run the evaluation that wrote it") from e
    if not isinstance(doc, dict):
        raise ValueError(f"{f} holds a {type(doc).__name__}, not an evaluation's metrics document")
    return doc


def _check_same_samples(a: dict, b: dict, what: str) -> None:
    for k in ("data", "samples"):
        if k in a and k in b and a[k] != b[k]:
            raise ValueError(f"{what} were evaluated on different {k} ({a[k]!r} vs {b[k]!r}); paired differences need "
                             "the same samples in the same order (pass --ignore-data if they are the same samples under "
                             "another path)")


def _compare(args: argparse.Namespace) -> int:
    from ..data.checks import check_output_file
    from ..metrics.stats import compare_per_sample

    if args.json:
        check_output_file(args.json, "--json")
    a, b = _load_doc(args.a), _load_doc(args.b)
    if not args.ignore_data:
        _check_same_samples(a, b, "A and B")
    c = compare_per_sample(a, b, args.key, level=args.level, resamples=args.resamples, where=args.where,
                           a_prefix=args.a_prefix, b_prefix=args.b_prefix)
    pct = f"{100 * args.level:g} %"
    pa, pb = (f" ({p}/...)" if p else "" for p in (args.a_prefix, args.b_prefix))
    print(f"A = {args.a}{pa}\nB = {args.b}{pb}" + (f"\nsamples where {' and '.join(args.where)}" if args.where else "") + "\n")
    print(f"| score | A | B | A - B [{pct} interval] | pairs |")
    print("|---|---:|---:|---|---:|")
    for r in c.rows:
        d = r.diff.decimals()
        print(f"| {r.name} | {r.mean_a:.{d + 1}f} | {r.mean_b:.{d + 1}f} | {r.diff.format(d)} | {r.diff.n} |")
    print(f"\nBold: the paired-bootstrap interval excludes 0 ({args.resamples} resamples).")
    if c.identical:
        print(f"Equal in A and B for every sample (left out): {', '.join(c.identical)}")
    for side, names in (("A", c.only_a), ("B", c.only_b)):
        if names:
            print(f"Only in {side}: {', '.join(names)}")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        rows = [{"score": r.name, "mean_a": r.mean_a, "mean_b": r.mean_b, "diff": r.diff.mean, "lo": r.diff.lo,
                 "hi": r.diff.hi, "pairs": r.diff.n, "significant": r.diff.significant} for r in c.rows]
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps({"a": str(args.a), "b": str(args.b), "where": args.where, "level": args.level, "rows": rows,
                                   "identical": c.identical, "only_a": c.only_a, "only_b": c.only_b}, indent=2))
        tmp.replace(out)
        print(f"wrote {out}")
    return 0


def _named(arg: str) -> tuple[str, Path]:
    """``NAME=PATH`` or ``PATH`` (named by its folder: the folder of a metrics.json, or the folder itself)."""
    name, sep, path = arg.partition("=")
    if sep and name and path:
        return name, Path(path)
    p = Path(arg)
    return (p.parent.name if p.suffix == ".json" else p.name) or str(p), p


def _ablation(args: argparse.Namespace) -> int:
    from ..data.checks import check_output_file
    from ..metrics.stats import ablation_table
    from ..report.mesh_figure import FIGURE_SUFFIXES

    if args.json:
        check_output_file(args.json, "--json")
    if args.plot:
        check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)
    base_name, base_path = _named(args.base)
    base = _load_doc(base_path)
    variants = []
    for v in args.variants:
        name, path = _named(v)
        doc = _load_doc(path)
        if not args.ignore_data:
            _check_same_samples(doc, base, f"{name} and the base {base_name}")
        variants.append((name, doc))
    t = ablation_table(base, variants, args.key, level=args.level, resamples=args.resamples, where=args.where,
                       base_name=base_name)
    pct = f"{100 * args.level:g} %"
    print(f"variant - {base_name} ({base_path}), mean [{pct} paired-bootstrap interval]"
          + (f", samples where {' and '.join(args.where)}" if args.where else "") + "\n")
    print(t.markdown())
    print(f"\nBold: the interval excludes 0 ({args.resamples} resamples). –: the variant lacks the score.")
    if args.plot:
        from ..report import ablation_figure

        print(f"wrote {ablation_figure(t, args.plot)}")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        rows = [{"variant": r.name, "cells": {s: None if c is None else {"diff": c.mean, "lo": c.lo, "hi": c.hi, "pairs": c.n,
                                                                       "significant": c.significant}
                                              for s, c in r.cells.items()}} for r in t.rows]
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps({"base": base_name, "base_path": str(base_path), "where": args.where, "level": args.level,
                                   "scores": t.scores, "base_means": t.base_means, "rows": rows}, indent=2))
        tmp.replace(out)
        print(f"wrote {out}")
    return 0


def add_parser(sub) -> None:
    from ..metrics.protocols import PROTOCOLS

    p = sub.add_parser("eval", help="score predictions with a benchmark protocol", description="Evaluation commands.")
    es = p.add_subparsers(dest="eval_cmd", required=True, metavar="{metrics,compare,ablation,da-pose,rgbd-recon}")
    m = es.add_parser("metrics", help="metrics of predictions vs ground truth (npz files)",
                      description="Score predicted joints / meshes against ground truth with a benchmark's protocol; "
                                  "print a table, write metrics.json and a PCK curve PNG.")
    m.add_argument("--pred", type=Path, required=True, help="predictions .npz (joints (N,21,3) m; optional vertices, faces, object_*)")
    m.add_argument("--gt", type=Path, required=True, help="ground truth .npz (same keys; optional visible (N,21))")
    m.add_argument("--protocol", required=True, choices=PROTOCOLS)
    m.add_argument("--out", type=Path, default=Path("out/eval"), help="output folder (default: out/eval)")
    m.add_argument("--allow-open", action="store_true", help="accept open meshes (MANO) in the contact metrics")
    m.add_argument("--samples", type=int, default=30000, help="surface samples per mesh for Chamfer/F-score")
    m.set_defaults(func=writes_folder(_metrics))

    c = es.add_parser("compare", help="paired differences of two evaluations on the same samples",
                      description="Per-sample paired differences A - B, with percentile-bootstrap intervals, of every "
                                  "per-sample score two metrics.json files share (hoikit eval da-pose / rgbd-recon on "
                                  "the same data): a Markdown table, bold where the interval excludes 0.")
    c.add_argument("a", type=Path, help="metrics.json (or its folder) of model A")
    c.add_argument("b", type=Path, help="metrics.json (or its folder) of model B")
    c.add_argument("--key", action="append", default=[], help="keep scores whose name contains this (repeatable)")
    c.add_argument("--where", action="append", default=[], metavar="NAME OP VALUE",
                   help="compare only samples where a per-sample list satisfies this, e.g. 'occlusion>=0.6' (repeatable)")
    c.add_argument("--a-prefix", default="", help="compare A's scores under this prefix (e.g. sdf) ...")
    c.add_argument("--b-prefix", default="", help="... with B's under this one (e.g. gcn): one model's SDF meshes against another's GCN meshes")
    c.add_argument("--level", type=float, default=0.95, help="interval coverage, in (0, 1) (default 0.95)")
    c.add_argument("--resamples", type=int, default=4000, help="bootstrap resamples, at least 100 (default 4000)")
    c.add_argument("--ignore-data", action="store_true", help="compare even if the recorded data paths differ")
    c.add_argument("--json", help="also write the rows to this JSON file")
    c.set_defaults(func=_compare)

    ab = es.add_parser("ablation", help="an ablation table: several variants against one base model",
                       description="Rows are variants, columns per-sample scores; each cell is the paired difference "
                                   "variant - base over the same samples with a percentile-bootstrap interval, bold "
                                   "where it excludes 0 (the layout of the RGB-D method's Tables 5-7). Name a model with "
                                   "NAME=PATH, else it is named by its folder.")
    ab.add_argument("base", help="metrics.json (or its folder) of the base model, e.g. the full model: [NAME=]PATH")
    ab.add_argument("variants", nargs="+", help="metrics.json (or folder) of each variant: [NAME=]PATH")
    ab.add_argument("--key", action="append", default=[],
                    help="keep scores whose name contains this (repeatable; the columns follow the keys' order)")
    ab.add_argument("--where", action="append", default=[], metavar="NAME OP VALUE",
                    help="only samples where a per-sample list satisfies this, e.g. 'occlusion>=0.6' (repeatable)")
    ab.add_argument("--level", type=float, default=0.95, help="interval coverage, in (0, 1) (default 0.95)")
    ab.add_argument("--resamples", type=int, default=4000, help="bootstrap resamples, at least 100 (default 4000)")
    ab.add_argument("--ignore-data", action="store_true", help="tabulate even if the recorded data paths differ")
    ab.add_argument("--json", help="also write the table to this JSON file")
    ab.add_argument("--plot", help="also draw the table as a forest plot (.png, .jpg, .pdf or .svg): a panel per score, "
                                   "a row per variant")
    ab.set_defaults(func=_ablation)

    from .da_pose import add_eval_parser
    from .rgbd_recon import add_eval_parser as add_rgbd_recon_eval

    add_eval_parser(es)
    add_rgbd_recon_eval(es)
