"""``hoikit eval ...``: score predictions with a benchmark protocol."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["add_parser", "load_arrays"]


def load_arrays(path: Path) -> dict:
    """Arrays of an .npz file as a dict (a missing or corrupt file gets a clear error)."""
    import zipfile

    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path} (expected an .npz with at least 'joints' (N, 21, 3) in metres)")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError) as e:
        raise ValueError(f"{path} is not a readable .npz file ({e})") from e


def _metrics(args: argparse.Namespace) -> int:
    from ..metrics.protocols import evaluate
    from ..report import pck_figure

    pred, gt = load_arrays(args.pred), load_arrays(args.gt)
    metrics, curves = evaluate(pred, gt, args.protocol, allow_open=args.allow_open, n_samples=args.samples)
    out = Path(args.out)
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


def add_parser(sub) -> None:
    from ..metrics.protocols import PROTOCOLS

    p = sub.add_parser("eval", help="score predictions with a benchmark protocol", description="Evaluation commands.")
    es = p.add_subparsers(dest="eval_cmd", required=True, metavar="{metrics,da-pose,rgbd-recon}")
    m = es.add_parser("metrics", help="metrics of predictions vs ground truth (npz files)",
                      description="Score predicted joints / meshes against ground truth with a benchmark's protocol; "
                                  "print a table, write metrics.json and a PCK curve PNG.")
    m.add_argument("--pred", type=Path, required=True, help="predictions .npz (joints (N,21,3) m; optional vertices, faces, object_*)")
    m.add_argument("--gt", type=Path, required=True, help="ground truth .npz (same keys; optional visible (N,21))")
    m.add_argument("--protocol", required=True, choices=PROTOCOLS)
    m.add_argument("--out", type=Path, default=Path("out/eval"), help="output folder (default: out/eval)")
    m.add_argument("--allow-open", action="store_true", help="accept open meshes (MANO) in the contact metrics")
    m.add_argument("--samples", type=int, default=30000, help="surface samples per mesh for Chamfer/F-score")
    m.set_defaults(func=_metrics)

    from .da_pose import add_eval_parser
    from .rgbd_recon import add_eval_parser as add_rgbd_recon_eval

    add_eval_parser(es)
    add_rgbd_recon_eval(es)
