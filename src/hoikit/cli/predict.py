"""``hoikit predict ...``: run hoikit on real photos.

``predict`` is a command group: ``hand`` (MediaPipe keypoints + HandModel fitting) is its first
child; later pipelines add theirs (``predict da-pose`` ...) with :func:`add_predictor`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..jobs import ProgressBar, atomic_write_json
from ._lock import writes_folder

__all__ = ["add_parser", "add_predictor", "predict_hand", "parse_K", "parse_bbox", "IMAGE_SUFFIXES"]

#: File suffixes taken as images in ``--dir`` mode.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".gif", ".ppm", ".pgm")

_PREDICTORS: list = []  # (name, help, configure(parser)) registered by add_predictor


def add_predictor(name: str, help: str, configure) -> None:
    """Register ``hoikit predict NAME``: ``configure(parser)`` adds its arguments and ``set_defaults(func=...)``."""
    _PREDICTORS.append((name, help, configure))


# ----------------------------------------------------------------------------- argument parsing
def _floats(text: str, n: int, what: str, form: str) -> list[float]:
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise ValueError(f"{what} must be {n} comma-separated numbers {form}, got {text!r}") from None
    if len(vals) != n:
        raise ValueError(f"{what} must be {n} comma-separated numbers {form}, got {len(vals)}: {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what} {text}: NaN or inf among the numbers; fix: give {n} finite numbers {form}")
    return vals


def parse_K(text: str | None):
    """``--K``: None, "fx,fy,cx,cy", a .npy / .txt file holding a 3x3 matrix, or "sidecar"."""
    import numpy as np

    if text is None or text == "sidecar":
        return text
    p = Path(text)
    if p.suffix in (".npy", ".txt") or p.exists():
        if not p.is_file():
            raise FileNotFoundError(f"--K file not found: {p}")
        K = np.load(p) if p.suffix == ".npy" else np.loadtxt(p)
        K = np.asarray(K, dtype=np.float64).reshape(-1)
        if K.shape != (9,):
            raise ValueError(f"--K file {p} must hold a 3x3 matrix, got {K.size} numbers")
        K = K.reshape(3, 3)
        if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"--K file {p}: the matrix must be finite with positive focal lengths K[0,0], K[1,1]; "
                             f"got {K.tolist()}")
        return K
    fx, fy, cx, cy = _floats(text, 4, "--K", "fx,fy,cx,cy (pixels)")
    if fx <= 0 or fy <= 0:
        raise ValueError(f"--K focal lengths must be positive, got fx={fx:g}, fy={fy:g}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def parse_bbox(text: str | None):
    """``--bbox``: None or "x,y,w,h" pixels."""
    if text is None:
        return None
    x, y, w, h = _floats(text, 4, "--bbox", "x,y,w,h (pixels)")
    if w <= 0 or h <= 0:
        raise ValueError(f"--bbox width and height must be positive, got w={w:g}, h={h:g}")
    return (x, y, w, h)


def _sidecar_K(path: Path):
    """``<stem>_K.npy`` beside an image (a trailing ``_img`` of the stem is dropped first)."""
    import numpy as np

    stem = path.stem[:-4] if path.stem.endswith("_img") else path.stem
    for cand in (path.with_name(f"{stem}_K.npy"), path.with_name(f"{path.stem}_K.npy")):
        if cand.is_file():
            return np.load(cand).astype(np.float64).reshape(3, 3), cand
    return None, None


# ----------------------------------------------------------------------------- output
def _write_json(path: Path, obj) -> None:
    atomic_write_json(path, obj)


def _write_png(path: Path, rgb) -> Path:
    from PIL import Image

    tmp = path.with_name(path.stem + ".tmp.png")
    Image.fromarray(rgb).save(tmp)
    tmp.replace(path)
    return path


def _process(path: Path, out: Path, K, bbox, max_hands: int, fov: float, names: set) -> dict:
    """Detect, fit and write one image; returns its record for the summary."""
    import torch

    from ..detect import detect_hands, load_image
    from ..detect.overlay import draw_overlay
    from ..detect.reconstruct import ReconstructConfig, reconstruct_hand
    from .hand import export_mesh

    rec = {"image": str(path), "hands": [], "note": None, "error": None}
    try:
        img = load_image(path)
    except (ValueError, FileNotFoundError) as e:
        rec["error"] = str(e)
        return rec
    rec["note"] = img.note
    H, W = img.rgb.shape[:2]
    rec["size"] = [H, W]
    K_used, K_src = K, "--K" if K is not None else None
    if isinstance(K, str) and K == "sidecar":
        K_used, cand = _sidecar_K(path)
        K_src = str(cand) if cand is not None else None
    if K_used is None:
        K_src = f"default: {fov:g} deg horizontal field of view"
    rec["K_source"] = K_src
    t0 = time.perf_counter()
    try:
        dets = detect_hands(img.rgb, bbox=bbox, max_hands=max_hands)
    except ValueError as e:  # a bbox outside this image
        rec["error"] = str(e)
        return rec
    t1 = time.perf_counter()
    recs = reconstruct_hand(img.rgb, K=K_used, detections=dets, config=ReconstructConfig(fov_deg=fov)) if len(dets) else []
    t2 = time.perf_counter()
    rec.update(detect_s=t1 - t0, fit_s=t2 - t1, attempts=dets.attempts)
    base = path.stem
    k = 2
    while base in names:  # a.jpg and a.png in one folder
        base = f"{path.stem}_{k}"
        k += 1
    names.add(base)
    overlay = draw_overlay(img.rgb, recs, K=recs[0].K if recs else None)
    _write_png(out / f"{base}_overlay.png", overlay)
    rec["overlay"] = str(out / f"{base}_overlay.png")
    for i, r in enumerate(recs):
        obj = export_mesh(r.vertices.detach().double().numpy(), r.faces.numpy(), out / f"{base}_hand{i}_{r.side}.obj")
        js = out / f"{base}_hand{i}_{r.side}.json"
        d = r.to_dict()
        d.update(image=str(path), image_size=[H, W], K_source=K_src, mesh=str(obj), detect_s=t1 - t0)
        _write_json(js, d)
        rec["hands"].append({"side": r.side, "json": str(js), "obj": str(obj), "attempt": r.detection.attempt,
                             "reprojection_px": r.reprojection_px, "depth_m": float(torch.as_tensor(r.trans)[2])})
    return rec


def predict_hand(images: list[Path], out: Path, K=None, bbox=None, max_hands: int = 2, fov: float | None = None,
                 progress: bool = True, stream=None) -> dict:
    """Run detection + fitting over ``images``, writing overlays, OBJs and JSONs into ``out``.

    Returns the summary (also written to ``out/summary.json``).
    """
    from ..detect import require_mediapipe
    from ..detect.reconstruct import DEFAULT_FOV_DEG

    require_mediapipe()
    fov = DEFAULT_FOV_DEG if fov is None else fov
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stream = stream or sys.stderr
    bar = ProgressBar(len(images), stream=stream, enabled=progress and len(images) > 1, label="predict",
                      unit="images")
    names: set = set()
    records = []
    for p in images:
        r = _process(p, out, K, bbox, max_hands, fov, names)
        records.append(r)
        if r["error"]:
            bar.message(f"hoikit: skipped {p}: {r['error']}")
        else:
            if r["note"]:
                bar.message(f"hoikit: note: {p.name}: {r['note']}")
            if not r["hands"]:
                bar.message(f"hoikit: no hand found in {p} (tried {len(r['attempts'])} attempts: {', '.join(r['attempts'])})")
        bar.advance(1, f"{p.name}: {len(r['hands'])} hand(s)" if not r["error"] else f"{p.name}: skipped")
    bar.close()
    ok = [r for r in records if not r["error"]]
    with_hand = [r for r in ok if r["hands"]]
    n_hands = sum(len(r["hands"]) for r in ok)
    summary = {
        "images": len(records), "readable": len(ok), "with_hand": len(with_hand), "hands": n_hands,
        "detection_rate": len(with_hand) / len(ok) if ok else 0.0,
        "mean_s_per_image": sum(r["detect_s"] + r["fit_s"] for r in ok) / len(ok) if ok else 0.0,
        "mean_detect_s_per_image": sum(r["detect_s"] for r in ok) / len(ok) if ok else 0.0,
        "mean_fit_s_per_hand": sum(r["fit_s"] for r in ok) / n_hands if n_hands else 0.0,
        "mean_reprojection_px": (sum(h["reprojection_px"] for r in ok for h in r["hands"]) / n_hands) if n_hands else None,
        "records": records,
    }
    _write_json(out / "summary.json", summary)
    return summary


def _collect(args) -> list[Path]:
    if args.image is not None:
        if args.image.is_dir():
            raise ValueError(f"--image {args.image}: is a folder; fix: use --dir {args.image} for a folder of photos")
        return [args.image]
    d = args.dir
    if not d.exists():
        raise FileNotFoundError(f"no such folder: {d}")
    if not d.is_dir():
        raise ValueError(f"--dir {d} is a file; use --image for one image")
    files = sorted(p for p in d.iterdir() if p.is_file() and not p.name.startswith("."))
    images = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES]
    if not images:
        raise ValueError(f"no images in {d} (looked for {', '.join(IMAGE_SUFFIXES)}; found {len(files)} other files)")
    return images


def _video(args: argparse.Namespace) -> int:
    """``predict hand --video / --frames / --camera``: a thin layer over :func:`hoikit.detect.predict_video`."""
    from ..data.checks import check_output_dir
    from ..detect import MediaPipeUnavailable, VideoConfig, predict_video, require_mediapipe

    if args.bbox is not None:
        raise ValueError("--bbox applies to photos; a video's hands are found and tracked in every frame (drop --bbox)")
    if args.K == "sidecar":
        raise ValueError("--K sidecar applies to photos; give the video's camera as fx,fy,cx,cy or a 3x3 .npy/.txt file")
    K = parse_K(args.K)
    if args.max_hands < 1:
        raise ValueError(f"--max-hands must be at least 1, got {args.max_hands}")
    if args.fov is not None and not 1.0 < args.fov < 179.0:
        raise ValueError(f"--fov must be in (1, 179) degrees, got {args.fov}")
    source = args.video if args.video is not None else args.frames if args.frames is not None else args.camera
    smoothing = args.smoothing or ("causal" if args.camera is not None else "offline")
    cfg = VideoConfig(smoothing=smoothing, max_hands=args.max_hands)
    if args.fov is not None:
        cfg.reconstruct.fov_deg = args.fov
    if args.camera is not None and args.max_frames is None:
        raise ValueError("--camera needs --max-frames N (the frames are kept for the overlay video)")
    check_output_dir(args.out, "--out")
    try:
        require_mediapipe()
    except MediaPipeUnavailable as e:
        print(f"hoikit: error: {e}", file=sys.stderr)
        return 2
    s = predict_video(source, args.out, K=K, config=cfg, fps=args.fps, max_frames=args.max_frames, start=args.start,
                      step=args.step, overlay=not args.no_overlay, exports=not args.no_exports, report=not args.no_report,
                      progress=not args.quiet)
    lengths = ", ".join(f"{k} ({s['sides'][k]}): {n} frames" for k, n in s["track_lengths"].items())
    print(f"hoikit predict hand: {s['frames']} frames, {s['frames_with_hand']} with a hand, {s['tracks']} track(s)"
          f"{' [' + lengths + ']' if lengths else ''}; {smoothing} smoothing; {s['processing_fps']:.1f} frames/s; "
          f"wrote {Path(args.out) / 'summary.json'}")
    if not s["tracks"]:
        print(f"hoikit: no hand found in any of the {s['frames']} frames", file=sys.stderr)
    return 0 if s["tracks"] else 1


def _hand(args: argparse.Namespace) -> int:
    from ..data.checks import check_output_dir
    from ..detect import MediaPipeUnavailable

    if args.video is not None or args.frames is not None or args.camera is not None:
        return _video(args)
    for flag, v in (("--smoothing", args.smoothing), ("--max-frames", args.max_frames), ("--fps", args.fps)):
        if v is not None:
            raise ValueError(f"{flag} applies to --video, --frames and --camera, not to photos")
    images = _collect(args)
    K = parse_K(args.K)
    bbox = parse_bbox(args.bbox)
    if args.max_hands < 1:
        raise ValueError(f"--max-hands must be at least 1, got {args.max_hands}")
    if args.fov is not None and not 1.0 < args.fov < 179.0:
        raise ValueError(f"--fov must be in (1, 179) degrees, got {args.fov}")
    if args.image is not None:  # one image: its errors before any output
        from ..detect import detection_attempts, load_image

        size = load_image(args.image).rgb.shape[:2]
        if bbox is not None:
            try:
                detection_attempts(size, bbox)
            except ValueError as e:
                raise ValueError(f"--bbox {args.bbox}: {e}; fix: give x,y,w,h of the hand in this image's pixels") from None
    check_output_dir(args.out, "--out")
    others = 0
    if args.dir is not None:
        others = sum(1 for p in args.dir.iterdir() if p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES and not p.name.startswith("."))
    try:
        s = predict_hand(images, args.out, K=K, bbox=bbox, max_hands=args.max_hands, fov=args.fov, progress=not args.quiet)
    except MediaPipeUnavailable as e:
        print(f"hoikit: error: {e}", file=sys.stderr)
        return 2
    if others:
        print(f"hoikit: ignored {others} file(s) in {args.dir} without an image suffix", file=sys.stderr)
    if args.image is not None and s["readable"] == 0:
        print(f"hoikit: error: {s['records'][0]['error']}", file=sys.stderr)
        return 2
    for r in s["records"]:
        for h in r["hands"]:
            print(f"  {Path(r['image']).name}: {h['side']} hand, reprojection {h['reprojection_px']:.2f} px, "
                  f"depth {h['depth_m']:.2f} m (attempt {h['attempt']}) -> {h['json']}")
    mean_fit = f"{1000 * s['mean_fit_s_per_hand']:.0f} ms/hand" if s["hands"] else "-"
    print(f"hoikit predict hand: {s['with_hand']}/{s['readable']} images with a hand ({100 * s['detection_rate']:.0f}% detection rate), "
          f"{s['hands']} hand(s), mean {s['mean_s_per_image']:.2f} s/image "
          f"(detection {s['mean_detect_s_per_image']:.2f} s/image, fitting {mean_fit}); "
          f"{s['images'] - s['readable']} unreadable; wrote {Path(args.out) / 'summary.json'}")
    if s["readable"] == 0:
        return 2
    return 0 if s["hands"] else 1


def _configure_hand(h: argparse.ArgumentParser) -> None:
    src = h.add_mutually_exclusive_group(required=True)
    src.add_argument("--image", type=Path, help="one photo (any format Pillow reads)")
    src.add_argument("--dir", type=Path, help="a folder of photos (files with an image suffix)")
    src.add_argument("--video", type=Path, help="a video file (any container OpenCV reads): hands tracked and smoothed over its frames")
    src.add_argument("--frames", type=Path, help="a folder of a video's frames (sorted by name, natural order)")
    src.add_argument("--camera", type=int, metavar="N", help="a live webcam, OpenCV index N (needs --max-frames)")
    h.add_argument("--K", default=None, metavar="fx,fy,cx,cy",
                   help="camera intrinsics in pixels, or a .npy/.txt 3x3 matrix, or 'sidecar' (use <stem>_K.npy beside "
                        "each image); default: a centred camera with --fov")
    h.add_argument("--bbox", default=None, metavar="x,y,w,h", help="where the hand is, pixels (crops around it are tried first)")
    h.add_argument("--out", type=Path, required=True, help="output folder")
    h.add_argument("--max-hands", type=int, default=2, help="at most this many hands per image (default 2)")
    h.add_argument("--fov", type=float, default=None, help="horizontal field of view (degrees) when --K is not given (default 65)")
    h.add_argument("--quiet", action="store_true", help="no progress bar")
    v = h.add_argument_group("video (--video, --frames, --camera)")
    v.add_argument("--smoothing", choices=("none", "causal", "offline"), default=None,
                   help="none: every frame fitted alone; causal: 1-euro-filtered keypoints and warm-started fits (live); "
                        "offline: a windowed fit with an acceleration term (default for files and folders; causal for a camera)")
    v.add_argument("--max-frames", type=int, default=None, help="read at most this many frames")
    v.add_argument("--start", type=int, default=0, help="first frame to read (default 0)")
    v.add_argument("--step", type=int, default=1, help="read every N-th frame (default 1)")
    v.add_argument("--fps", type=float, default=None, help="frame rate of --frames (default 30) or instead of the container's")
    v.add_argument("--no-overlay", action="store_true", help="do not write overlay.mp4")
    v.add_argument("--no-exports", action="store_true", help="do not write the per-track BVH and glTF files")
    v.add_argument("--no-report", action="store_true", help="do not write report.html")
    h.set_defaults(func=writes_folder(_hand))


add_predictor("hand", "3D hand meshes from photos: MediaPipe keypoints + HandModel fit", _configure_hand)


def _configure_da_pose(p: argparse.ArgumentParser) -> None:
    from .da_pose import configure_predict

    configure_predict(p)


add_predictor("da-pose", "Baek et al.'s domain-adapted 3D hand pose and mesh from a photo (a trained checkpoint)",
              _configure_da_pose)


def _configure_rgbd_recon(p: argparse.ArgumentParser) -> None:
    from .rgbd_recon import configure_predict

    configure_predict(p)


add_predictor("rgbd-recon", "the Sensors 2026 RGB-D method's hand and object meshes, joints and box from an RGB-D frame (a trained checkpoint)",
              _configure_rgbd_recon)


def add_parser(sub) -> None:
    names = [n for n, _, _ in _PREDICTORS]
    p = sub.add_parser("predict", help="run hoikit on real photos: " + ", ".join(names),
                       description="Predictions on real images; one subcommand per model.")
    ps = p.add_subparsers(dest="predict_cmd", required=True, metavar="{" + ",".join(names) + "}")
    for name, help_, configure in _PREDICTORS:
        c = ps.add_parser(name, help=help_, description=help_ + ".",
                          epilog="Photos: writes per image <stem>_overlay.png and per hand <stem>_hand<i>_<side>.obj / .json, "
                                 "plus summary.json. Videos: tracks.json, frames/frame_<n>.json, overlay.mp4, "
                                 "track<id>_<side>.bvh / .glb, report.html and summary.json. "
                                 "Exit status: 0 hands found, 1 no hand in any image or frame, 2 error."
                          if name == "hand" else None)
        configure(c)
