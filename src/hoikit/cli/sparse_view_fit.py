"""``hoikit fit sparse-view``: Qu et al.'s (ICCV 2023) online pose fitting of a multi-view frame or sequence."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._lock import writes_folder

__all__ = ["add_fit_parser", "run", "write_fit_report"]


def run(args: argparse.Namespace) -> int:
    from ..pipelines.sparse_view.fit import FitConfig
    from ..pipelines.sparse_view.fit_run import FitRunConfig, run_fit

    fit = FitConfig(iterations=args.iterations, rays_per_step=args.rays, seed=args.seed, sweeps=args.sweeps,
                    window_repeats=args.window_repeats, window_steps=args.window_steps)
    if args.no_interaction:
        fit.w_contact = fit.w_penetration = 0.0
    if args.no_video_losses:  # the same sliding windows, without Qu et al.'s A.7 two video terms
        fit.w_smooth = fit.w_stable = 0.0
    frames = None
    if args.frames is not None:
        try:
            frames = tuple(int(x) for x in args.frames.split(":"))
            if len(frames) != 2:
                raise ValueError
        except ValueError:
            raise ValueError(f"--frames {args.frames}: expected START:STOP (e.g. 0:8)") from None
    cfg = FitRunConfig(index=args.index, sequence=args.sequence, video=args.video, frames=frames, model=args.model, method=args.method,
                       object_model=args.object_model, init=args.init, detect_views=args.detect_views,
                       detect_bone_lengths=args.detect_bone_lengths, joint_noise_mm=args.joint_noise_mm,
                       obj_rot_deg=args.obj_rot_deg, obj_trans_mm=args.obj_trans_mm, seed=args.seed,
                       n_fit_views=args.views, contact=not args.no_contact, novel_views=not args.no_novel_views,
                       strip_downsample=args.strip_downsample, fit=fit)
    m = run_fit(args.data, args.out, cfg, progress=not args.no_progress)
    print(f"fitted {m['mode']} {m['frames']} on views {m['fit_views']} in {m['seconds']:.1f} s")
    for fr, d in zip(m["frames"], m.get("detection", [])):
        print(f"  frame {fr}: hand detected in views {d['detected']} of {d['views']}, triangulated from {d['used']}")
    keys = [k for k in m["after"] if k in m["before"]]
    w = max(len(k) for k in keys) if keys else 0
    print(f"  {'metric':<{w}}  {'before':>10}  {'after':>10}")
    for k in keys:
        print(f"  {k:<{w}}  {m['before'][k]:10.3f}  {m['after'][k]:10.3f}")
    if "ground_truth" in m:
        print("  ground truth: " + ", ".join(f"{k} {v:.3f}" for k, v in m["ground_truth"].items()))
    out = Path(args.out)
    if args.method != "scene":
        print(f"  wrote {out / 'poses.json'}, {out / 'metrics.json'}")
        return 0
    html = write_fit_report(out, m)
    print(f"  wrote {out / 'poses.json'}, {out / 'metrics.json'}, {out / 'fit_strip.png'}, {html}")
    return 0


def write_fit_report(out: Path, metrics: dict) -> Path:
    """``out/report.html``: the fit strip (observed, initial and fitted renders) and the metrics
    before / after fitting, one self-contained page (:mod:`hoikit.report.html`)."""
    from ..report.html import Image, Section, Table, Text, write_report

    keys = [k for k in metrics["after"] if k in metrics["before"]]
    rows = [[k, metrics["before"][k], metrics["after"][k]] for k in keys]
    sections = [
        Section("Fit", [Text(f"{metrics['mode']} {metrics['frames']} fitted on views {metrics['fit_views']} in "
                             f"{metrics['seconds']:.1f} s; rows: observed views, initial render, fitted render."),
                        Image(out / "fit_strip.png", "observed / initialisation / fit")]),
        Section("Metrics", [Table(rows, header=["metric", "before", "after"])]),
    ]
    return write_report(out / "report.html", sections, title="hoikit fit sparse-view")


def add_fit_parser(sub) -> None:
    """Add ``sparse-view`` to the ``fit`` command's subparsers ``sub``."""
    p = sub.add_parser("sparse-view", help="fit hand and object poses to sparse calibrated views (Qu et al. ICCV 2023)",
                       description="Online stage of Qu et al. (ICCV 2023): fit the hand (36 parameters) and object (9) poses of a "
                                   "multiview frame, or a sequence with --video, to 3 of its views; score pose errors, "
                                   "held-out-view PSNR/SSIM and contact before and after.")
    p.add_argument("--data", type=Path, required=True, help="dataset directory (preset multiview, or sequence with --video)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--video", action="store_true", help="fit a whole sequence (smoothness + stable contact, sliding windows)")
    p.add_argument("--model", default="analytic",
                   help="'analytic' (capsule hand + the object's mesh, default) or a sparse_view hand checkpoint")
    p.add_argument("--method", choices=("scene", "mesh-silhouette"), default="scene",
                   help="'scene': fit the hand / object fields (default); 'mesh-silhouette': Qu et al.'s parametric "
                        "baseline (the HandModel mesh and the object's mesh against the fitting views' masks)")
    p.add_argument("--object-model", default=None, help="sparse_view object checkpoint (with a hand checkpoint as --model)")
    p.add_argument("--index", type=int, default=0,
                   help="sample index of the frame (default 0; negative counts from the end, -1: the last)")
    p.add_argument("--sequence", type=int, default=None, help="sequence id with --video (default: the first)")
    p.add_argument("--frames", default=None,
                   help="--video: fit only the clip START:STOP of the sequence (frame positions, a Python slice; default all)")
    p.add_argument("--views", type=int, default=3, help="number of fitting views; the others are held out (default 3)")
    p.add_argument("--init", choices=("noisy", "detect"), default="noisy",
                   help="hand initialisation: noisy ground truth (default) or MediaPipe keypoints, triangulated")
    p.add_argument("--detect-views", choices=("fit", "all"), default="fit",
                   help="--init detect: detect the hand in the fitting views (default) or in all the frame's views")
    p.add_argument("--detect-bone-lengths", choices=("detected", "hand"), default="detected",
                   help="--init detect: bone lengths the fit keeps: the triangulated keypoints' (default) or the hand's own")
    p.add_argument("--joint-noise-mm", type=float, default=8.0, help="noisy init: joint noise per coordinate, mm")
    p.add_argument("--obj-rot-deg", type=float, default=10.0, help="object init: rotation error, degrees")
    p.add_argument("--obj-trans-mm", type=float, default=10.0, help="object init: translation error, mm")
    p.add_argument("--iterations", type=int, default=100, help="Adam steps per frame (default 100)")
    p.add_argument("--rays", type=int, default=512, help="rays per step (default 512)")
    p.add_argument("--sweeps", type=int, default=5, help="--video: passes over the sequence (default 5)")
    p.add_argument("--window-repeats", type=int, default=4, help="--video: optimisations per window visit (default 4)")
    p.add_argument("--window-steps", type=int, default=5, help="--video: Adam steps per window optimisation (default 5)")
    p.add_argument("--no-interaction", action="store_true", help="drop the contact and penetration losses")
    p.add_argument("--no-video-losses", action="store_true",
                   help="--video: drop the smoothness and stable-contact losses (the same windows; the ablation of A.7)")
    p.add_argument("--no-contact", action="store_true", help="skip the contact metrics (marching cubes)")
    p.add_argument("--no-novel-views", action="store_true",
                   help="skip rendering the held-out views (no held-out PSNR / SSIM; much faster with neural models)")
    p.add_argument("--strip-downsample", type=int, default=1, metavar="N",
                   help="render fit_strip.png's views at 1/N of the image size (N^2 fewer rays; default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and the ray draws")
    p.set_defaults(func=writes_folder(run))
