"""``hoikit eval da-pose`` and ``hoikit predict da-pose``: the trained model of Baek et al. (CVPR
2020) on a labelled dataset folder or on a photo.

    hoikit eval da-pose --ckpt out/da_pose/cpu/checkpoints/step_00006000.pt --data bench/hoi --out out/eval_da
    hoikit predict da-pose --ckpt C --image hand.jpg --bbox 120,80,200,220 --out out/pred

A thin layer over :mod:`hoikit.pipelines.da_pose.api` (loading, cropping, inference: its docstring
says how a photo is cropped and which camera it gets without ``--K``) and
:func:`hoikit.pipelines.da_pose.run_evaluation`. :func:`add_eval_parser` adds the eval child
(wired by :mod:`hoikit.cli.eval`), :func:`configure_predict` the predict child (registered with
:func:`hoikit.cli.predict.add_predictor`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..pipelines.da_pose.api import DEFAULT_CONTEXT, load_net, photo_box, predict_photo
from ..jobs import ProgressBar
from ._lock import writes_folder
from .predict import _write_json, _write_png

__all__ = ["add_eval_parser", "configure_predict"]


# ----------------------------------------------------------------------------- refinement choice
def _refinement_fields(cfg) -> dict:
    """The config's values of the fields a refinement recipe sets (those of ``REFINEMENTS["eq6"]``)."""
    from ..pipelines.da_pose.refine import REFINEMENTS

    return {k: getattr(cfg, k) for k in REFINEMENTS["eq6"]}


def _refinement_text(cfg) -> str:
    return (f"{cfg.refine_optimizer}, T={cfg.refine_steps}, step {cfg.refine_gamma:g}"
            f"{', confidence weights' if cfg.refine_confidence else ''}{', depth held' if not cfg.refine_depth else ''}"
            f"{f', {cfg.refine_starts} starts' if cfg.refine_starts > 1 else ''}"
            f"{f', fingers held at prox {cfg.refine_prox_articulation:g}' if cfg.refine_optimizer == 'lm' and cfg.refine_prox_articulation is not None else ''}")


def _apply_refinement(net, args: argparse.Namespace) -> None:
    """``--refinement NAME`` replaces the checkpoint's refinement fields by a named recipe
    (:data:`hoikit.pipelines.da_pose.refine.REFINEMENTS`); ``--refine-hold-depth`` then holds the depth."""
    from ..pipelines.da_pose.refine import REFINEMENTS

    if getattr(args, "refinement", None):
        net.cfg = net.cfg.replace(**REFINEMENTS[args.refinement])
    if getattr(args, "refine_hold_depth", False):
        net.cfg = net.cfg.replace(refine_depth=False)


def _add_refinement_arg(p: argparse.ArgumentParser) -> None:
    from ..pipelines.da_pose.refine import REFINEMENTS

    p.add_argument("--refinement", choices=sorted(REFINEMENTS), default=None,
                   help="test-time refinement recipe: eq6 (the paper's Eq. 6: steepest descent, T=50, gamma=0.01) "
                        "or adam (ours: Adam, T=100, lr 0.02, heatmap-confidence weights, depth held) "
                        "or adam24 (adam from 24 starting rotations, the least-energy one kept: better "
                        "Procrustes error, worse root-relative error under severe occlusion) "
                        "or lm (adam's energy under Levenberg-Marquardt, T=8) or lm-fingers (lm with the "
                        "articulation and shape held near the network's: the cpu-occlude and cpu-joint presets'); "
                        "default: the checkpoint's own settings")


# ----------------------------------------------------------------------------- eval
def _eval(args: argparse.Namespace) -> int:
    from ..pipelines.da_pose.evaluate import EvalDataset, metric_table, occlusion_table, run_evaluation
    from ..report import pck_figure

    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit must be >= 1, got {args.limit}")
    if args.report < 0:
        raise ValueError(f"--report must be >= 0 examples, got {args.report}")
    from ..data.checks import check_output_dir

    check_output_dir(args.out, "--out")
    net, step = load_net(args.ckpt, args.device)
    ds = EvalDataset(args.data, net.cfg.image_size, crop=args.crop, context=args.context)
    if args.limit is not None and args.limit < len(ds):
        import torch

        ds = torch.utils.data.Subset(ds, range(args.limit))
    refine = not args.no_refine
    _apply_refinement(net, args)
    print(f"hoikit eval da-pose: {len(ds)} samples of {args.data}, checkpoint step {step} "
          f"({net.cfg.image_size}x{net.cfg.image_size}), "
          f"{'with test-time refinement (' + _refinement_text(net.cfg) + ')' if refine else 'without test-time refinement'}",
          flush=True)

    bar = ProgressBar(len(ds), label="eval", unit="samples")

    def progress(done: int, total: int) -> None:
        bar.advance(done - bar.done)

    run = run_evaluation(net, ds, args.batch_size, refine=refine, keep=args.report, progress=progress)
    bar.close()
    ev = run.evaluation
    header, rows = metric_table(ev)
    w0 = max(len(r[0]) for r in rows)
    print(f"  {'metric':<{w0}}  " + "  ".join(f"{h:>10}" for h in header[1:]))
    for r in rows:
        print(f"  {r[0]:<{w0}}  " + "  ".join(f"{v:10.4f}" if v is not None else f"{'-':>10}" for v in r[1:]))
    if ev.by_occlusion:
        oh, orows = occlusion_table(ev)
        print(f"  {'occlusion':<{w0 - 9}} samples  " + "  ".join(f"{h:>10}" for h in header[1:]) + "   (mean joint error, mm)")
        for r in orows:
            print(f"  {r[0]:<{w0 - 9}} {r[1]:>7}  " + "  ".join(f"{v:10.2f}" if v is not None else f"{'-':>10}" for v in r[2:]))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"checkpoint": str(args.ckpt), "step": step, "data": str(args.data), "refine": refine,
           "refine_depth": net.cfg.refine_depth, "refinement": _refinement_fields(net.cfg),
           "image_size": net.cfg.image_size, "seconds": run.seconds, "seconds_per_frame": run.seconds / ev.samples,
           **ev.to_dict(), "per_sample": run.per_sample()}
    if args.protocol:  # a benchmark's official alignment and units on the final predictions
        from ..metrics.protocols import evaluate

        a, v = run.arrays, "refined" if refine else "no_refine"
        pm, _ = evaluate({"joints": a[f"pred3d_{v}"], "joints_2d": a[f"pred2d_{v}"]},
                         {"joints": a["gt3d"], "joints_2d": a["gt2d"]}, args.protocol)
        print(f"  protocol {args.protocol} ({v}):")
        for k, val in pm.items():
            if k != "samples":
                print(f"    {k:<28} {val:10.4f}")
        doc["protocol"] = {"name": args.protocol, "variant": v, "metrics": pm}
    _write_json(out / "metrics.json", doc)
    print(f"  wrote {out / 'metrics.json'} (inference {1000 * run.seconds / ev.samples:.0f} ms per frame, "
          f"batches of {args.batch_size})")
    t3 = ev.thresholds["pck3d"]
    png = pck_figure({v: (t3, c["pck3d"]) for v, c in ev.curves.items()}, out / "pck.png", title="da-pose 3D PCK (20-50 mm)")
    t2 = ev.thresholds["pck2d"]
    png2 = pck_figure({v: (t2, c["pck2d"]) for v, c in ev.curves.items()}, out / "pck2d.png", title="da-pose 2D PCK",
                      unit="px")
    print(f"  wrote {png} and {png2}")
    if args.report:
        from ..pipelines.da_pose.report import da_pose_report

        html = da_pose_report(run.examples["rgb"], run.examples, out / "report.html", metrics=ev,
                              gt_joints_2d=run.examples["gt2d"], max_examples=args.report, pck_png=png,
                              subtitle=f"{args.ckpt} (step {step}) on {args.data}")
        print(f"  wrote {html}")
    return 0


def add_eval_parser(sub) -> None:
    """Add ``da-pose`` to the ``hoikit eval`` subparsers."""
    from ..metrics.protocols import PROTOCOLS

    p = sub.add_parser("da-pose", help="evaluate a da-pose checkpoint on a dataset folder (Baek et al. CVPR 2020, Fig. 4 metrics)",
                       description="Run Baek et al.'s inference (Sec. 3.5) on a labelled dataset folder and score it: "
                                   "3D PCK 20-50 mm and AUC, 2D PCK 0-30 px and AUC, mean and root-relative joint "
                                   "errors, fingertip variants; for the full model, without test-time refinement and "
                                   "for the initial mesh; binned by occlusion when the data has both hand masks. "
                                   "Prints a table, writes metrics.json, pck.png, pck2d.png and report.html.")
    p.add_argument("--ckpt", type=Path, default=Path("shipped"),
                   help="checkpoint of `hoikit train da-pose` or exported weights (default: the shipped cpu model)")
    p.add_argument("--data", required=True, help="dataset folder with joints (hoikit data generate --preset hoi|paired|"
                                                 "hand-only, or hoikit data convert of a real dataset), or several as "
                                                 "hoi=DIR,hand=DIR")
    p.add_argument("--crop", choices=("auto", "joints", "none"), default="auto",
                   help="auto: crop images not at the model's size to the square around their 2D joints (real "
                        "datasets); joints: crop every sample so; none: refuse other sizes (default auto)")
    p.add_argument("--context", type=float, default=None,
                   help="crop side over the joints' box's longer side (default 1.8, the training crops' framing)")
    p.add_argument("--out", type=Path, default=Path("out/eval_da_pose"), help="output folder (default: out/eval_da_pose)")
    p.add_argument("--no-refine", action="store_true", help="skip Eq. 6's test-time refinement (faster; no 'refined' column)")
    _add_refinement_arg(p)
    p.add_argument("--refine-hold-depth", action="store_true",
                   help="hold the camera depth of p fixed during Eq. 6 (pipeline.refine_depth=false; not in the paper)")
    p.add_argument("--batch-size", type=int, default=8, help="crops per forward pass (default 8)")
    p.add_argument("--limit", type=int, default=None, help="evaluate the first N samples only")
    p.add_argument("--protocol", default=None, choices=list(PROTOCOLS),
                   help="also score the final joints with a benchmark's official protocol (hoikit.metrics.protocols)")
    p.add_argument("--report", type=int, default=4, metavar="N",
                   help="examples shown in report.html (default 4; 0: no report)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N (default auto)")
    p.set_defaults(func=writes_folder(_eval))


# ----------------------------------------------------------------------------- predict
def _predict(args: argparse.Namespace) -> int:
    import numpy as np

    from ..data.checks import check_output_dir
    from ..detect.image import load_image
    from ..detect.reconstruct import DEFAULT_FOV_DEG, default_intrinsics
    from ..hand.joints import KEYPOINT_NAMES
    from ..render import draw_skeleton, to_uint8
    from .hand import export_mesh
    from .predict import _sidecar_K, parse_bbox, parse_K

    K_arg, bbox = parse_K(args.K), parse_bbox(args.bbox)
    fov = DEFAULT_FOV_DEG if args.fov is None else args.fov
    if not 1.0 < fov < 179.0:
        raise ValueError(f"--fov must be in (1, 179) degrees, got {fov}")
    if not args.context > 0:
        raise ValueError(f"--context must be positive, got {args.context}")
    if Path(args.image).is_dir():
        raise ValueError(f"--image {args.image}: is a folder; fix: give one photo (predict da-pose reads one image)")
    img = load_image(args.image)
    rgb = img.rgb
    H, W = rgb.shape[:2]
    photo_box((H, W), bbox, args.context)  # a bad box fails before the model loads
    check_output_dir(args.out, "--out")
    if isinstance(K_arg, str):  # sidecar
        K_arg, cand = _sidecar_K(Path(args.image))
        if K_arg is None:
            raise FileNotFoundError(f"--K sidecar: no <stem>_K.npy beside {args.image}")
        K_src = str(cand)
    else:
        K_src = "--K" if K_arg is not None else f"default: {fov:g} deg horizontal field of view"
    K = np.asarray(K_arg, np.float64) if K_arg is not None else default_intrinsics((H, W), fov).numpy()
    net, step = load_net(args.ckpt, args.device)
    _apply_refinement(net, args)
    r = predict_photo(net, rgb, K, bbox, args.context, refine=not args.no_refine)
    pred = r.raw
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(args.image).stem
    files = {}
    for key, name in (("crop", None), ("x_prime", "x_prime"), ("x_dprime", "x_dprime"), ("z", "z")):
        a = r.crop if name is None else to_uint8(getattr(pred, name)[0])
        files[key] = str(_write_png(out / f"{stem}_{key}.png", a))
    x0, y0, side = r.box
    boxes = [(x0, y0, side, side)] + ([tuple(bbox)] if bbox is not None else [])
    zoom = max(1, math.ceil(480 / max(H, W)))
    files["overlay"] = str(_write_png(out / f"{stem}_overlay.png", draw_skeleton(rgb, r.joints_2d, zoom, boxes=boxes)))
    files["mesh"] = str(export_mesh(r.vertices, r.faces, out / f"{stem}_mesh.obj"))
    e = pred.energy[:, 0]
    spread, warning = r.spread, r.warning
    doc = {
        "image": str(args.image), "image_size": [H, W], "note": img.note, "checkpoint": str(args.ckpt), "step": step,
        "K": K.tolist(), "K_source": K_src, "bbox": list(bbox) if bbox is not None else None,
        "crop_box": [x0, y0, side, side], "context": args.context if bbox is not None else None,
        "K_crop": r.K_crop.tolist(), "model_input_size": net.cfg.image_size, "refined": not args.no_refine,
        "refinement": _refinement_fields(net.cfg) if not args.no_refine else None,
        "refine_energy": [float(e[0]), float(e[-1])], "seconds": r.seconds,
        "joint_names": list(KEYPOINT_NAMES), "frame": "camera (OpenCV: x right, y down, z forward), metres",
        "joints_2d": r.joints_2d.tolist(), "joints_3d": r.joints_3d.tolist(),
        "joints_3d_no_refine": r.joints_3d_no_refine.tolist(),
        "joints_2d_crop": pred.joints_2d[0].detach().cpu().double().tolist(),
        "heatmap_confidence": pred.heatmap_confidence[0].detach().cpu().double().tolist(),
        "parameter_spread": spread, "warning": warning,
        "files": files,
    }
    js = out / f"{stem}_joints.json"
    files["joints"] = str(js)
    if args.report:
        from ..pipelines.da_pose.report import da_pose_report

        x = pred.x_prime.new_tensor(r.crop).permute(2, 0, 1)[None] / 255.0
        files["report"] = str(da_pose_report(x.cpu(), pred, out / f"{stem}_report.html", names=[Path(args.image).name],
                                             subtitle=f"{args.ckpt} (step {step})"))
    _write_json(js, doc)
    root = pred.joints[0, 0].detach().cpu()
    print(f"hoikit predict da-pose: {args.image} ({W}x{H}), crop {side:.0f} px at ({x0:.0f}, {y0:.0f}) -> "
          f"{net.cfg.image_size} px; wrist at {root[2]:.3f} m depth; {1000 * r.seconds:.0f} ms "
          f"({'with' if not args.no_refine else 'without'} refinement); K: {K_src}")
    for k, v in files.items():
        print(f"  {k}: {v}")
    if warning:
        print(f"  warning: {warning}")
    return 0


def configure_predict(p: argparse.ArgumentParser) -> None:
    """Arguments of ``hoikit predict da-pose``."""
    p.add_argument("--ckpt", type=Path, default=Path("shipped"),
                   help="checkpoint of `hoikit train da-pose` or exported weights (default: the shipped cpu model)")
    p.add_argument("--image", type=Path, required=True, help="one photo (any format Pillow reads, at least 16 px a side)")
    p.add_argument("--bbox", default=None, metavar="x,y,w,h", help="box around the hand, pixels (default: the whole image)")
    p.add_argument("--context", type=float, default=DEFAULT_CONTEXT,
                   help=f"crop side over the bbox's longer side (default {DEFAULT_CONTEXT})")
    p.add_argument("--K", default=None, metavar="fx,fy,cx,cy",
                   help="camera intrinsics in pixels, a .npy/.txt 3x3 matrix, or 'sidecar' (<stem>_K.npy beside the "
                        "image); default: a centred camera with --fov")
    p.add_argument("--fov", type=float, default=None, help="horizontal field of view (degrees) without --K (default 65)")
    p.add_argument("--no-refine", action="store_true", help="skip Eq. 6's test-time refinement")
    _add_refinement_arg(p)
    p.add_argument("--report", action="store_true", help="also write <stem>_report.html (images, 3D mesh view)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N (default auto)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.epilog = ("Writes <stem>_crop.png (the model input x), _x_prime.png, _x_dprime.png, _z.png, _overlay.png (the "
                "skeleton on the photo, crop and bbox in yellow), _mesh.obj (camera frame, metres) and _joints.json "
                "(2D in photo pixels, 3D in metres). Exit status 0, or 2 on an error.")
    p.set_defaults(func=writes_folder(_predict))
