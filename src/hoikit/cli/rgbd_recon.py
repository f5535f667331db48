"""``hoikit predict rgbd-recon`` and ``hoikit eval rgbd-recon``: the Sensors 2026 RGB-D method on an RGB-D frame
or on a labelled dataset folder.

    hoikit predict rgbd-recon --rgb frame.png --depth frame_depth.png --K 615,615,320,240 --ckpt C --out out/pred
    hoikit eval rgbd-recon --ckpt C --data bench/rgbd --out out/eval_rgbd

Inputs (predict): ``--rgb`` any image Pillow reads; ``--depth`` a 16-bit PNG (depth sensors' usual
millimetres: ``--depth-scale`` defaults to 0.001 m per unit) or an ``.npy`` array (float: metres,
scale 1; integer: millimetres, scale 0.001), registered to the colour image (same size); 0 = no
measurement. ``--K fx,fy,cx,cy`` (or a 3x3 .npy/.txt) is required: depth is back-projected with it.
The whole frame is resized to the model's input size (as in training; intrinsics follow).

Outputs: ``<stem>_hand.ply`` / ``<stem>_object.ply`` (the dense GCN meshes), with the SDF decoders
also ``<stem>_hand_sdf.ply`` / ``<stem>_object_sdf.ply`` (marching cubes, 128^3 coarse-to-fine),
``<stem>_pred.json`` (joints, box corners, object centre in the camera frame, metres, and their
pixels) and ``<stem>_overlay.png`` (skeleton, box and mesh vertices over the image). With the
depth-consistent refinement (``--refine depth``, the default) also ``<stem>_hand_refined.ply`` /
``<stem>_object_refined.ply`` and the refined joints, box and centre under ``refined`` in the JSON;
the overlay then draws the refined reconstruction.

:func:`configure_predict` / :func:`run_predict` and :func:`add_eval_parser` are wired by
:mod:`hoikit.cli.predict` and :mod:`hoikit.cli.eval`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..pipelines.rgbd_recon.api import RGBDReconModel, check_inputs, load_depth, load_net, load_rgb, prepare_inputs
from ..pipelines.rgbd_recon.refine import DEPTH_REFINEMENTS
from ..jobs import ProgressBar
from ._lock import writes_folder

__all__ = ["configure_predict", "run_predict", "add_eval_parser", "write_outputs"]


# ----------------------------------------------------------------------------- outputs
def write_outputs(out: Path, stem: str, rgb: np.ndarray, K: np.ndarray, gcn, sdf=None, mesh_format: str = "ply",
                  extra: dict | None = None, refined=None) -> dict[str, str]:
    """Write meshes, ``<stem>_pred.json`` and ``<stem>_overlay.png``; returns name -> path."""
    from ..hand.joints import KEYPOINT_NAMES
    from ..pipelines.rgbd_recon.report import BOX_EDGES, _project, draw_overlay
    from .hand import export_mesh
    from .predict import _write_json, _write_png

    if mesh_format not in ("ply", "obj"):
        raise ValueError(f"mesh format must be 'ply' or 'obj', got {mesh_format!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    meshes = [("hand", gcn.hand_vertices, gcn.hand_faces), ("object", gcn.object_vertices, gcn.object_faces)]
    if sdf is not None:
        meshes += [("hand_sdf", sdf.hand_vertices, sdf.hand_faces), ("object_sdf", sdf.object_vertices, sdf.object_faces)]
    if refined is not None:
        meshes += [("hand_refined", refined.hand_vertices, refined.hand_faces),
                   ("object_refined", refined.object_vertices, refined.object_faces)]
    for name, v, f in meshes:
        if len(v) and len(f):
            files[name] = str(export_mesh(v, f, out / f"{stem}_{name}.{mesh_format}"))
    zoom = max(1, int(np.ceil(480 / max(rgb.shape[:2]))))
    shown = refined if refined is not None else gcn  # the final output
    files["overlay"] = str(_write_png(out / f"{stem}_overlay.png", draw_overlay(rgb, K, shown, zoom)))
    doc = {
        "frame": "camera (OpenCV: x right, y down, z forward), metres", "K": K.tolist(),
        "joint_names": list(KEYPOINT_NAMES), "joints_3d": gcn.joints.tolist(), "joints_2d": _project(gcn.joints, K).tolist(),
        "box_corners_3d": None if gcn.corners is None else gcn.corners.tolist(),
        "box_corners_2d": None if gcn.corners is None else _project(gcn.corners, K).tolist(),
        "box_edges": [list(e) for e in BOX_EDGES],
        "object_center": None if gcn.center is None else gcn.center.tolist(),
        "sdf_meshes": None if sdf is None else {"hand_empty": sdf.hand_empty, "object_empty": sdf.object_empty},
        "refined": None if refined is None else {
            "joints_3d": refined.joints.tolist(), "joints_2d": _project(refined.joints, K).tolist(),
            "box_corners_3d": None if refined.corners is None else refined.corners.tolist(),
            "object_center": None if refined.center is None else refined.center.tolist()},
        **(extra or {}), "files": files,
    }
    js = out / f"{stem}_pred.json"
    files["pred"] = str(js)
    _write_json(js, doc)
    return files


# ----------------------------------------------------------------------------- predict
def run_predict(args: argparse.Namespace) -> int:
    """``hoikit predict rgbd-recon``."""
    from ..data.checks import check_output_dir
    from ..pipelines.rgbd_recon.evaluate import check_mesh_resolution
    from .predict import parse_K

    check_mesh_resolution(args.resolution, "--resolution")
    check_output_dir(args.out, "--out")
    rgb = load_rgb(args.rgb)
    depth, scale = load_depth(args.depth, args.depth_scale, args.nan_as_missing)
    K_arg = parse_K(args.K)
    if isinstance(K_arg, str):
        raise ValueError("--K sidecar is not supported here; pass fx,fy,cx,cy or a 3x3 .npy/.txt file")
    K = check_inputs(rgb, depth, K_arg)
    model = RGBDReconModel(*load_net(args.ckpt, args.device), str(args.ckpt))
    rec = model.predict(rgb, depth, K, sdf=not args.no_sdf, resolution=args.resolution, coarse_to_fine=not args.dense,
                        refine=args.refine)
    net, step, gcn, sdf = model.net, model.step, rec.gcn, rec.sdf
    t_net, t_mesh = rec.seconds_network, rec.seconds_meshing
    stem = Path(args.rgb).stem
    extra = {"rgb": str(args.rgb), "depth": str(args.depth), "depth_scale": scale, "checkpoint": str(args.ckpt),
             "step": step, "model_input_size": net.cfg.image_size, "seconds_network": t_net,
             "seconds_meshing": t_mesh, "resolution": args.resolution if sdf is not None else None,
             "refine": args.refine, "seconds_refine": rec.seconds_refine}
    if rec.refinement is not None:
        extra.update(refine_hand_points=rec.refinement.hand_points, refine_object_points=rec.refinement.object_points)
    files = write_outputs(Path(args.out), stem, rgb, K, gcn, sdf, args.mesh_format, extra, refined=rec.refined)
    H, W = rgb.shape[:2]
    print(f"hoikit predict rgbd-recon: {args.rgb} ({W}x{H}) -> {net.cfg.image_size} px; wrist at "
          f"{gcn.joints[0, 2]:.3f} m depth; network {1000 * t_net:.0f} ms, meshing {1000 * t_mesh:.0f} ms"
          + (f", depth refinement {1000 * rec.seconds_refine:.0f} ms" if rec.refined is not None else ""))
    for k, v in files.items():
        print(f"  {k}: {v}")
    return 0


def configure_predict(p: argparse.ArgumentParser) -> None:
    """Arguments of ``hoikit predict rgbd-recon`` (and ``set_defaults(func=run_predict)``)."""
    p.add_argument("--rgb", type=Path, required=True, help="colour image (any format Pillow reads)")
    p.add_argument("--depth", type=Path, required=True,
                   help="depth registered to --rgb: 16-bit PNG (millimetres by default) or .npy (float metres / int mm)")
    p.add_argument("--K", default=None, metavar="fx,fy,cx,cy", help="colour intrinsics in pixels, or a 3x3 .npy/.txt (required)")
    p.add_argument("--depth-scale", type=float, default=None,
                   help="metres per depth unit (default 0.001 for PNG and integer .npy, 1 for float .npy)")
    p.add_argument("--nan-as-missing", action="store_true", help="treat NaN/inf depth as no measurement instead of failing")
    p.add_argument("--ckpt", type=Path, default=Path("shipped"),
                   help="checkpoint of `hoikit train rgbd-recon` or exported weights (default: the shipped cpu model)")
    p.add_argument("--out", type=Path, default=Path("out/predict_rgbd_recon"), help="output folder")
    p.add_argument("--mesh-format", choices=("ply", "obj"), default="ply", help="mesh file format (default ply)")
    p.add_argument("--resolution", type=int, default=128, help="marching-cubes grid points per axis (default 128)")
    p.add_argument("--dense", action="store_true", help="evaluate the SDF on the full grid (default: coarse-to-fine)")
    p.add_argument("--no-sdf", action="store_true", help="write the GCN meshes only (skip marching cubes)")
    p.add_argument("--refine", default="depth", choices=("none", *DEPTH_REFINEMENTS),
                   help="depth (default): also fit the hand model to the depth after the network and write "
                        "<stem>_hand_refined / <stem>_object_refined meshes; none: the network's meshes only")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (default cpu)")
    p.set_defaults(func=writes_folder(run_predict))


# ----------------------------------------------------------------------------- eval
def _eval(args: argparse.Namespace) -> int:
    import torch

    from ..data import HOIDataset
    from ..data.checks import check_output_dir
    from ..pipelines.rgbd_recon.evaluate import (
        check_mesh_resolution, evaluate_reconstructions, ground_truth_from_sample, metric_table,
        reconstructions_from_output,
    )
    from ..pipelines.rgbd_recon.refine import refine_reconstruction, resolve_depth_refinement
    from .predict import _write_json

    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit must be >= 1, got {args.limit}")
    if args.report < 0:
        raise ValueError(f"--report must be >= 0 examples, got {args.report}")
    meshers = [m.strip() for m in args.mesher.split(",") if m.strip()]
    if not meshers or any(m not in ("gcn", "sdf", "refined") for m in meshers) or len(set(meshers)) < len(meshers):
        raise ValueError(f"--mesher must be a comma list of gcn, sdf and refined (e.g. gcn,sdf), got {args.mesher!r}")
    refine_cfg = resolve_depth_refinement(args.refine) if "refined" in meshers else None
    if "sdf" in meshers:
        check_mesh_resolution(args.resolution, "--resolution")
    check_output_dir(args.out, "--out")
    ds = HOIDataset(args.data)
    if len(ds) == 0:
        raise ValueError(f"--data {args.data}: the dataset holds no samples")
    _frame_of(ds[0], args.data, 0)  # a folder without depth fails here, before the model loads
    net, step = load_net(args.ckpt, args.device)
    if "sdf" in meshers and net.scm is None:
        raise ValueError("--mesher sdf: this checkpoint has no SDF decoders (use_scm=False); use --mesher gcn")
    n = len(ds) if args.limit is None else min(args.limit, len(ds))
    print(f"hoikit eval rgbd-recon: {n} samples of {args.data}, checkpoint step {step}, meshes {','.join(meshers)}", flush=True)
    preds = {m: [] for m in meshers}
    gts, inputs, t_net, t_mesh, t_ref = [], [], 0.0, 0.0, 0.0
    props: dict[str, list] = {"occluded_joints": [], "hidden_joints": [], "rgb_weight": []}
    dev = next(net.parameters()).device
    bar = ProgressBar(n, label="eval", unit="frames")
    for i in range(n):
        s = ds[i]
        rgb, depth, K = _frame_of(s, args.data, i)
        x, d, Kc = prepare_inputs(rgb, depth, K, net.cfg.image_size)
        t0 = time.perf_counter()
        with torch.no_grad():
            out = net(x.to(dev) if net.cfg.uses_rgb else None, d.to(dev) if net.cfg.uses_depth else None, Kc.to(dev))
        t_net += time.perf_counter() - t0
        for m in meshers:
            t0 = time.perf_counter()
            if m == "refined":
                (gcn,) = reconstructions_from_output(net, out, "gcn")
                preds[m].append(refine_reconstruction(gcn, d[0, 0], Kc[0], out.uv[0, :21].cpu(), refine_cfg)[0])
                t_ref += time.perf_counter() - t0
                continue
            preds[m] += reconstructions_from_output(net, out, m, resolution=args.resolution)
            t_mesh += (time.perf_counter() - t0) if m == "sdf" else 0.0
        gts.append(ground_truth_from_sample(s))
        for k, v in _sample_properties(s).items():
            props[k].append(v)
        props["rgb_weight"].append(None if out.rgb_weight is None else float(out.rgb_weight[0]))
        if i < args.report:
            inputs.append((rgb, depth, K))
        bar.advance(1)
    bar.close()
    results = {m: evaluate_reconstructions(preds[m], gts, frame=args.frame, n_samples=args.samples) for m in meshers}
    print(metric_table({f"{m} meshes": r for m, r in results.items()}))
    for m, r in results.items():
        if r.hand_failures or r.object_failures:
            print(f"  {m}: {r.hand_failures} empty hand and {r.object_failures} empty object meshes (left out of CD/F)")
    gt_gap = _gaps_cm(gts)
    for m, r in results.items():
        print(f"  {m}: hand-object gap (smallest signed distance of a hand vertex to the object, mm) "
              f"{_quartiles(10 * r.per_sample['hand_object_gap_cm'])}; ground truth {_quartiles(10 * gt_gap)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"checkpoint": str(args.ckpt), "step": step, "data": str(args.data), "samples": n, "frame": args.frame,
           "resolution": args.resolution, "seconds_network_per_frame": t_net / n, "seconds_meshing_per_frame": t_mesh / n,
           "refine": args.refine if "refined" in meshers else None, "seconds_refine_per_frame": t_ref / n,
           "metrics": {m: {"table": r.table(), **r.to_dict(),
                           "per_sample": {k: [None if not np.isfinite(x) else float(x) for x in v] for k, v in r.per_sample.items()}}
                       for m, r in results.items()},
           "per_sample": props}
    _write_json(out / "metrics.json", json.loads(json.dumps(doc, default=float)))
    print(f"  wrote {out / 'metrics.json'}")
    if inputs:
        _write_report(out, inputs, preds, gts, results, args, step, n, t_net / n)
    return 0


def _frame_of(s, data, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rgb, depth, K)`` of a single-view RGB-D sample, checked (:func:`check_inputs`)."""
    if s.rgb is None or s.depth is None or np.ndim(s.rgb) != 3:
        lacking = [k for k in ("rgb", "depth") if getattr(s, k) is None] or ["a single view"]
        raise ValueError(f"--data {data}: sample {i} lacks {' and '.join(lacking)}; fix: evaluate on single-view RGB-D "
                         "data (hoikit data generate --preset rgbd, or a converted dataset with depth)")
    rgb, depth = np.asarray(s.rgb), np.asarray(s.depth, np.float32)
    try:
        return rgb, depth, check_inputs(rgb, depth, s.K)
    except ValueError as e:
        raise ValueError(f"--data {data}: sample {i}: {e}") from None


def _sample_properties(s) -> dict[str, float | None]:
    """Properties of one evaluation frame, not of a model, for ``hoikit eval compare --where``.

    ``occluded_joints``: joints the object hides (:func:`~hoikit.pipelines.rgbd_recon.batch.object_occluded_joints`,
    the label behind the adaptive fusion's mask, Eq. 3: more than five and the mask tends to 0);
    ``hidden_joints``: joints hidden by anything, the hand itself included (the data's visibility).
    None where the sample lacks visibility labels or the object mask. (Beside these the document
    records the model's ``rgb_weight`` per frame: the adaptive fusion's RGB mask, None without it.)
    """
    from ..pipelines.rgbd_recon.batch import object_occluded_joints

    vis = getattr(s, "joint_visible", None)
    if vis is None:
        return {"occluded_joints": None, "hidden_joints": None}
    hidden = float((~np.asarray(vis, bool)).sum())
    mask = getattr(s, "mask_object", None)
    occ = None if mask is None else float(object_occluded_joints(s.joints_2d, vis, mask).sum())
    return {"occluded_joints": occ, "hidden_joints": hidden}


def _gaps_cm(recs) -> np.ndarray:
    """Per reconstruction: the smallest signed distance of a hand vertex to the object surface, cm."""
    from ..metrics.contact import M_TO_CM, signed_distance

    return np.array([signed_distance(r.hand_vertices, r.object_vertices, r.object_faces, allow_open=True).min() * M_TO_CM
                     for r in recs])


def _quartiles(x: np.ndarray) -> str:
    x = x[np.isfinite(x)]
    if not len(x):
        return "n/a"
    q = np.percentile(x, [25, 50, 75])
    return f"median {q[1]:+.1f} (quartiles {q[0]:+.1f} / {q[2]:+.1f})"


def _write_report(out: Path, inputs, preds, gts, results, args, step: int, n: int, t_net: float) -> None:
    from ..pipelines.rgbd_recon.evaluate import TABLE_COLUMNS, evaluate_reconstructions
    from ..pipelines.rgbd_recon.report import ReportExample, rgbd_recon_report

    def sample_row(r, i):
        ps = r.per_sample
        row = {name: float(ps[a][i]) if a in ps else None for name, a in TABLE_COLUMNS}
        row["Cr"] = 100.0 * float(ps["in_contact"][i]) if "in_contact" in ps else None
        return row

    examples = [ReportExample(rgb, depth, K, {m: preds[m][i] for m in preds}, gts[i],
                              {m: sample_row(results[m], i) for m in results}, title=f"Sample {i}")
                for i, (rgb, depth, K) in enumerate(inputs)]
    gt_self = evaluate_reconstructions(gts, gts, frame=args.frame, n_samples=min(args.samples, 2000))
    rows = {f"{m} meshes": r for m, r in results.items()} | {"ground truth": gt_self}
    note = (f"{n} samples of {args.data}; checkpoint {args.ckpt} (step {step}); frame {args.frame}; marching cubes "
            f"{args.resolution}^3; network {t_net * 1000:.0f} ms per frame on {args.device}. The ground-truth row scores "
            "the true meshes against themselves: its Cr / Pd / Iv are the data's own contact and penetration.")
    path = rgbd_recon_report(out / "report.html", examples, rows, subtitle=f"{n} samples, checkpoint step {step}", note=note)
    print(f"  wrote {path}")


def add_eval_parser(sub) -> None:
    """Add ``rgbd-recon`` to the ``hoikit eval`` subparsers."""
    p = sub.add_parser("rgbd-recon", help="evaluate an rgbd-recon checkpoint on a dataset folder (Sensors 2026 RGB-D method, Tables 2-4)",
                       description="Run the RGB-D method's model on every sample of a labelled RGB-D folder (hoikit data generate "
                                   "--preset rgbd) and score its GCN and SDF meshes: CDh, Fh@1, Fh@5, CDo, Fo@5, Fo@10, "
                                   "Eh, Eo, Cr, Pd, Iv. Prints a table and writes metrics.json (per-frame scores, and each frame's "
                                   "occluded_joints / hidden_joints for `hoikit eval compare --where`, and the fusion's rgb_weight; "
                                   "report.html with --report N).")
    p.add_argument("--ckpt", type=Path, default=Path("shipped"),
                   help="checkpoint of `hoikit train rgbd-recon` or exported weights (default: the shipped cpu model)")
    p.add_argument("--data", type=Path, required=True, help="dataset folder with rgb, depth, K and 3D labels")
    p.add_argument("--out", type=Path, default=Path("out/eval_rgbd_recon"), help="output folder")
    p.add_argument("--mesher", default="gcn,sdf,refined",
                   help="which meshes to score, a comma list of gcn, sdf and refined (the GCN reconstruction after the "
                        "depth-consistent refinement of --refine; default all three)")
    p.add_argument("--refine", default="depth", choices=tuple(DEPTH_REFINEMENTS),
                   help="the refinement recipe of --mesher refined (default depth)")
    p.add_argument("--resolution", type=int, default=128, help="marching-cubes grid points per axis (default 128)")
    p.add_argument("--frame", choices=("hand_root", "camera"), default="hand_root",
                   help="hand_root: the ObMan/DexYCB protocol (each side centred on its wrist); camera: absolute")
    p.add_argument("--samples", type=int, default=30000, help="surface samples per mesh for CD / F-score (default 30000)")
    p.add_argument("--limit", type=int, default=None, help="evaluate the first N samples only")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (default cpu)")
    p.add_argument("--report", type=int, default=0, metavar="N",
                   help="also write report.html showing the first N samples (meshes in 3D, contact maps; default 0: none)")
    p.set_defaults(func=writes_folder(_eval))
