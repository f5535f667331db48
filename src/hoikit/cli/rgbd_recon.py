"""``hoikit predict rgbd-recon`` and ``hoikit eval rgbd-recon``: seed 001's model on an RGB-D frame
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
pixels) and ``<stem>_overlay.png`` (skeleton, box and mesh vertices over the image).

:func:`configure_predict` / :func:`run_predict` and :func:`add_eval_parser` are wired by
:mod:`hoikit.cli.predict` and :mod:`hoikit.cli.eval`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ._lock import writes_folder

__all__ = ["configure_predict", "run_predict", "add_eval_parser", "load_rgb", "load_depth", "check_inputs",
           "prepare_inputs", "load_net", "write_outputs"]


# ----------------------------------------------------------------------------- inputs
def load_rgb(path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file (alpha dropped, greyscale expanded)."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--rgb: no such file {path}")
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError) as e:
        raise ValueError(f"--rgb: {path} is not a readable image ({e})") from None


def load_depth(path, depth_scale: float | None = None, nan_as_missing: bool = False) -> tuple[np.ndarray, float]:
    """A depth map in metres from a 16-bit PNG or an ``.npy`` array; 0 = no measurement.

    Args:
        path: ``.png`` (16-bit, one channel) or ``.npy`` ((H, W) or (H, W, 1)).
        depth_scale: metres per stored unit; default 0.001 for PNGs and integer arrays (millimetres),
            1 for float arrays (metres).
        nan_as_missing: turn NaN / inf into 0 (no measurement) instead of raising.

    Returns:
        ``(depth (H, W) float32 metres, the scale used)``.

    Raises:
        ValueError: unreadable, 8-bit or colour PNG, wrong shape, NaN without ``nan_as_missing``,
            no valid measurement, negative depths, or values implausible in metres.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--depth: no such file {path}")
    if path.suffix.lower() == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise ValueError(f"--depth: {path} is not a readable .npy array ({e})") from None
        if raw.ndim == 3 and raw.shape[-1] == 1:
            raw = raw[..., 0]
        if raw.ndim != 2 or not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)):
            raise ValueError(f"--depth: {path} must hold a numeric (H, W) array, got {raw.dtype} {raw.shape}")
        default = 1.0 if np.issubdtype(raw.dtype, np.floating) else 0.001
    else:
        try:
            with Image.open(path) as im:
                mode = im.mode
                raw = np.asarray(im)
        except (UnidentifiedImageError, OSError) as e:
            raise ValueError(f"--depth: {path} is not a readable image ({e})") from None
        if raw.ndim != 2 or raw.dtype == np.uint8:
            raise ValueError(f"--depth: {path} is a {mode} image {raw.shape} {raw.dtype}; depth needs one 16-bit channel "
                             "(save it as a 16-bit PNG in millimetres or as an .npy array in metres)")
        default = 0.001
    scale = default if depth_scale is None else float(depth_scale)
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"--depth-scale must be a positive number of metres per unit, got {depth_scale!r}")
    d = raw.astype(np.float64) * scale
    bad = ~np.isfinite(d)
    if bad.any():
        if not nan_as_missing:
            raise ValueError(f"--depth: {int(bad.sum())} NaN/inf values in {path}; mark missing measurements with 0 "
                             "or pass --nan-as-missing")
        d[bad] = 0.0
    if (d < 0).any():
        raise ValueError(f"--depth: {int((d < 0).sum())} negative depths in {path}; depth is z in metres, 0 = missing")
    valid = d > 0
    if not valid.any():
        raise ValueError(f"--depth: {path} holds no measurement (every value is 0 or missing); check the file and that "
                         "it is the depth, not a mask")
    med = float(np.median(d[valid]))
    if med > 20.0:
        raise ValueError(f"--depth: median depth {med:.1f} m is implausible; the values look like millimetres: pass "
                         "--depth-scale 0.001")
    if med < 0.02:
        raise ValueError(f"--depth: median depth {med * 1000:.2f} mm is implausible; pass the right --depth-scale "
                         f"(metres per stored unit; used {scale:g})")
    return d.astype(np.float32), scale


def check_inputs(rgb: np.ndarray, depth: np.ndarray, K) -> np.ndarray:
    """Validate a frame; returns K as a (3, 3) float64 array.

    Raises:
        ValueError: missing K, sizes that differ, or a principal point outside the image.
    """
    if K is None:
        raise ValueError("--K fx,fy,cx,cy is required: the model back-projects the depth with the colour camera's "
                         "intrinsics (from its calibration, e.g. the RealSense / Kinect SDK or the dataset's files)")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"--K: expected a 3x3 matrix, got shape {K.shape}")
    H, W = rgb.shape[:2]
    if depth.shape != (H, W):
        raise ValueError(f"--rgb is {W}x{H} but --depth is {depth.shape[1]}x{depth.shape[0]}; the depth must be "
                         "registered to the colour image (same size and camera): align it first (e.g. the sensor "
                         "SDK's depth-to-colour alignment)")
    if not (0 <= K[0, 2] <= W and 0 <= K[1, 2] <= H):
        raise ValueError(f"--K principal point ({K[0, 2]:g}, {K[1, 2]:g}) lies outside the {W}x{H} image; the order "
                         "is fx,fy,cx,cy in pixels of this image")
    return K


def prepare_inputs(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, image_size: int):
    """The model's input tensors: the whole frame resized to ``image_size`` (as the pipeline's
    ``prepare_batch``: antialiased bilinear colour, nearest-neighbour depth, intrinsics through
    :func:`hoikit.geometry.camera.crop_intrinsics`).

    Returns:
        ``(rgb (1, 3, S, S) in [0, 1], depth (1, 1, S, S) metres, K (1, 3, 3))`` float32 tensors.
    """
    import torch
    from torch.nn import functional as F

    from ..geometry.camera import crop_intrinsics

    H, W = rgb.shape[:2]
    S = int(image_size)
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
    d = torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None, None]
    Kt = torch.as_tensor(K, dtype=torch.float32)[None]
    if (H, W) != (S, S):
        Kt = crop_intrinsics(Kt, torch.tensor([[0.0, 0.0, W, H]]), (S, S))
        x = F.interpolate(x, size=(S, S), mode="bilinear", align_corners=False, antialias=True)
        d = F.interpolate(d, size=(S, S), mode="nearest")
    return x, d, Kt


# ----------------------------------------------------------------------------- model
def load_net(path, device: str = "cpu"):
    """``(net, step)``: the :class:`~hoikit.pipelines.rgbd_recon.RGBDReconNet` of a ``hoikit train
    rgbd-recon`` checkpoint or weights file (``"shipped"``: the shipped model), in eval mode.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a checkpoint of this pipeline, or weights that do not fit its config.
    """
    import torch

    from ..pipelines._config import config_from_dict
    from ..pipelines.rgbd_recon.config import RGBDReconConfig
    from ..pipelines.rgbd_recon.model import RGBDReconNet
    from ..pipelines.rgbd_recon.weights import read_weights, resolve_checkpoint
    from ..train import load_checkpoint

    path = resolve_checkpoint(path)
    ckpt = read_weights(path) or load_checkpoint(path)
    cfg = json.loads(ckpt["config"]) if isinstance(ckpt["config"], str) else ckpt["config"]
    pc = cfg.get("pipeline") if isinstance(cfg, dict) else None
    cls = pc.get("_class", "") if isinstance(pc, dict) else ""
    if not cls.endswith("RGBDReconConfig"):
        raise ValueError(f"{path} is not an rgbd-recon checkpoint: its pipeline config is {cls or type(pc).__name__!r} "
                         "(train one with `hoikit train rgbd-recon`)")
    net = RGBDReconNet(config_from_dict(RGBDReconConfig, pc))
    state = (ckpt.get("modules") or {}).get("net")
    if state is None:
        raise ValueError(f"{path} has no 'net' module (modules: {sorted(ckpt.get('modules') or {})})")
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"the weights of {path} do not fit its config: {str(e).splitlines()[0]}") from e
    dev = torch.device("cuda" if device == "auto" and torch.cuda.is_available() else ("cpu" if device == "auto" else device))
    return net.to(dev).eval(), int(ckpt["step"])


# ----------------------------------------------------------------------------- outputs
def write_outputs(out: Path, stem: str, rgb: np.ndarray, K: np.ndarray, gcn, sdf=None, mesh_format: str = "ply",
                  extra: dict | None = None) -> dict[str, str]:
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
    for name, v, f in meshes:
        if len(v) and len(f):
            files[name] = str(export_mesh(v, f, out / f"{stem}_{name}.{mesh_format}"))
    zoom = max(1, int(np.ceil(480 / max(rgb.shape[:2]))))
    files["overlay"] = str(_write_png(out / f"{stem}_overlay.png", draw_overlay(rgb, K, gcn, zoom)))
    doc = {
        "frame": "camera (OpenCV: x right, y down, z forward), metres", "K": K.tolist(),
        "joint_names": list(KEYPOINT_NAMES), "joints_3d": gcn.joints.tolist(), "joints_2d": _project(gcn.joints, K).tolist(),
        "box_corners_3d": None if gcn.corners is None else gcn.corners.tolist(),
        "box_corners_2d": None if gcn.corners is None else _project(gcn.corners, K).tolist(),
        "box_edges": [list(e) for e in BOX_EDGES],
        "object_center": None if gcn.center is None else gcn.center.tolist(),
        "sdf_meshes": None if sdf is None else {"hand_empty": sdf.hand_empty, "object_empty": sdf.object_empty},
        **(extra or {}), "files": files,
    }
    js = out / f"{stem}_pred.json"
    files["pred"] = str(js)
    _write_json(js, doc)
    return files


# ----------------------------------------------------------------------------- predict
def run_predict(args: argparse.Namespace) -> int:
    """``hoikit predict rgbd-recon``."""
    import torch

    from ..pipelines.rgbd_recon.evaluate import reconstructions_from_output
    from .predict import parse_K

    if args.resolution < 3:
        raise ValueError(f"--resolution must be >= 3 grid points per axis, got {args.resolution}")
    rgb = load_rgb(args.rgb)
    depth, scale = load_depth(args.depth, args.depth_scale, args.nan_as_missing)
    K_arg = parse_K(args.K)
    if isinstance(K_arg, str):
        raise ValueError("--K sidecar is not supported here; pass fx,fy,cx,cy or a 3x3 .npy/.txt file")
    K = check_inputs(rgb, depth, K_arg)
    net, step = load_net(args.ckpt, args.device)
    x, d, Kc = prepare_inputs(rgb, depth, K, net.cfg.image_size)
    dev = next(net.parameters()).device
    t0 = time.perf_counter()
    with torch.no_grad():
        out = net(x.to(dev) if net.cfg.uses_rgb else None, d.to(dev) if net.cfg.uses_depth else None, Kc.to(dev))
    t_net = time.perf_counter() - t0
    (gcn,) = reconstructions_from_output(net, out, "gcn")
    sdf, t_mesh = None, 0.0
    if net.scm is not None and not args.no_sdf:
        t0 = time.perf_counter()
        (sdf,) = reconstructions_from_output(net, out, "sdf", resolution=args.resolution, coarse_to_fine=not args.dense)
        t_mesh = time.perf_counter() - t0
    stem = Path(args.rgb).stem
    extra = {"rgb": str(args.rgb), "depth": str(args.depth), "depth_scale": scale, "checkpoint": str(args.ckpt),
             "step": step, "model_input_size": net.cfg.image_size, "seconds_network": t_net,
             "seconds_meshing": t_mesh, "resolution": args.resolution if sdf is not None else None}
    files = write_outputs(Path(args.out), stem, rgb, K, gcn, sdf, args.mesh_format, extra)
    H, W = rgb.shape[:2]
    print(f"hoikit predict rgbd-recon: {args.rgb} ({W}x{H}) -> {net.cfg.image_size} px; wrist at "
          f"{gcn.joints[0, 2]:.3f} m depth; network {1000 * t_net:.0f} ms, meshing {1000 * t_mesh:.0f} ms")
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
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (default cpu)")
    p.set_defaults(func=writes_folder(run_predict))


# ----------------------------------------------------------------------------- eval
def _eval(args: argparse.Namespace) -> int:
    import torch

    from ..data import HOIDataset
    from ..pipelines.rgbd_recon.evaluate import (
        evaluate_reconstructions, ground_truth_from_sample, metric_table, reconstructions_from_output,
    )
    from .predict import _write_json

    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit must be >= 1, got {args.limit}")
    meshers = [m.strip() for m in args.mesher.split(",") if m.strip()]
    if not meshers or any(m not in ("gcn", "sdf") for m in meshers):
        raise ValueError(f"--mesher must be gcn, sdf or gcn,sdf, got {args.mesher!r}")
    net, step = load_net(args.ckpt, args.device)
    if "sdf" in meshers and net.scm is None:
        raise ValueError("--mesher sdf: this checkpoint has no SDF decoders (use_scm=False); use --mesher gcn")
    ds = HOIDataset(args.data)
    n = len(ds) if args.limit is None else min(args.limit, len(ds))
    print(f"hoikit eval rgbd-recon: {n} samples of {args.data}, checkpoint step {step}, meshes {','.join(meshers)}", flush=True)
    if args.report < 0:
        raise ValueError(f"--report must be >= 0 examples, got {args.report}")
    preds = {m: [] for m in meshers}
    gts, inputs, t_net, t_mesh = [], [], 0.0, 0.0
    props: dict[str, list] = {"occluded_joints": [], "hidden_joints": [], "rgb_weight": []}
    dev = next(net.parameters()).device
    for i in range(n):
        s = ds[i]
        rgb, depth = np.asarray(s.rgb), np.asarray(s.depth, np.float32)
        K = check_inputs(rgb, depth, s.K)
        x, d, Kc = prepare_inputs(rgb, depth, K, net.cfg.image_size)
        t0 = time.perf_counter()
        with torch.no_grad():
            out = net(x.to(dev) if net.cfg.uses_rgb else None, d.to(dev) if net.cfg.uses_depth else None, Kc.to(dev))
        t_net += time.perf_counter() - t0
        for m in meshers:
            t0 = time.perf_counter()
            preds[m] += reconstructions_from_output(net, out, m, resolution=args.resolution)
            t_mesh += (time.perf_counter() - t0) if m == "sdf" else 0.0
        gts.append(ground_truth_from_sample(s))
        for k, v in _sample_properties(s).items():
            props[k].append(v)
        props["rgb_weight"].append(None if out.rgb_weight is None else float(out.rgb_weight[0]))
        if i < args.report:
            inputs.append((rgb, depth, K))
        if sys.stderr.isatty():
            print(f"\r  {i + 1}/{n}", end="" if i + 1 < n else "\n", file=sys.stderr, flush=True)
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
           "metrics": {m: {"table": r.table(), **r.to_dict(),
                           "per_sample": {k: [None if not np.isfinite(x) else float(x) for x in v] for k, v in r.per_sample.items()}}
                       for m, r in results.items()},
           "per_sample": props}
    _write_json(out / "metrics.json", json.loads(json.dumps(doc, default=float)))
    print(f"  wrote {out / 'metrics.json'}")
    if inputs:
        _write_report(out, inputs, preds, gts, results, args, step, n, t_net / n)
    return 0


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
    p = sub.add_parser("rgbd-recon", help="evaluate an rgbd-recon checkpoint on a dataset folder (seed 001, Tables 2-4)",
                       description="Run seed 001's model on every sample of a labelled RGB-D folder (hoikit data generate "
                                   "--preset rgbd) and score its GCN and SDF meshes: CDh, Fh@1, Fh@5, CDo, Fo@5, Fo@10, "
                                   "Eh, Eo, Cr, Pd, Iv. Prints a table and writes metrics.json (per-frame scores, and each frame's "
                                   "occluded_joints / hidden_joints for `hoikit eval compare --where`, and the fusion's rgb_weight; "
                                   "report.html with --report N).")
    p.add_argument("--ckpt", type=Path, default=Path("shipped"),
                   help="checkpoint of `hoikit train rgbd-recon` or exported weights (default: the shipped cpu model)")
    p.add_argument("--data", type=Path, required=True, help="dataset folder with rgb, depth, K and 3D labels")
    p.add_argument("--out", type=Path, default=Path("out/eval_rgbd_recon"), help="output folder")
    p.add_argument("--mesher", default="gcn,sdf", help="which meshes to score: gcn, sdf or gcn,sdf (default both)")
    p.add_argument("--resolution", type=int, default=128, help="marching-cubes grid points per axis (default 128)")
    p.add_argument("--frame", choices=("hand_root", "camera"), default="hand_root",
                   help="hand_root: the ObMan/DexYCB protocol (each side centred on its wrist); camera: absolute")
    p.add_argument("--samples", type=int, default=30000, help="surface samples per mesh for CD / F-score (default 30000)")
    p.add_argument("--limit", type=int, default=None, help="evaluate the first N samples only")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (default cpu)")
    p.add_argument("--report", type=int, default=0, metavar="N",
                   help="also write report.html showing the first N samples (meshes in 3D, contact maps; default 0: none)")
    p.set_defaults(func=writes_folder(_eval))
