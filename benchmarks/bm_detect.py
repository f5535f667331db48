"""Real photos in: time per image of MediaPipe detection and of the HandModel fit, separately, CPU.

    .venv/bin/python benchmarks/bm_detect.py [--threads 2] [--repeats 5] [--images DIR ...]

Default inputs: the development photos in ../shared/real_images (hand_crops: 224 x 224 with their
K; hoi: 1080 x 1080 egocentric frames). Detection is timed per image over its whole retry
schedule (the attempts until one finds a hand, all of them when none does); fitting per hand
(``fit_hands``: initialisation + Levenberg-Marquardt; the mesh skinning of the result included).
Both are medians over ``--repeats`` after a warm-up (``_timing.median_seconds``). Wall time on a
shared machine varies with its load, so process CPU time is printed beside it.
Target: fitting under 100 ms per hand on 2 cores.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds  # noqa: E402

from hoikit.detect import detect_hands, load_image, require_mediapipe  # noqa: E402
from hoikit.detect.reconstruct import ReconstructConfig, as_intrinsics, fit_hands, hand_model  # noqa: E402

REAL = Path(__file__).resolve().parents[2] / "shared" / "real_images"


def _cpu_ms(fn, n: int) -> float:
    fn()
    ts = []
    for _ in range(n):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return statistics.median(ts) * 1000.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--images", type=Path, nargs="+", default=[REAL / "hand_crops", REAL / "hoi"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    require_mediapipe()
    import mediapipe

    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, mediapipe {mediapipe.__version__}, "
          f"threads {args.threads}")
    print("\n| images | n | found | detect ms/image (wall) | detect ms (CPU) | fit ms/hand (wall) | fit ms/hand (CPU) | reprojection px |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for folder in args.images:
        if not folder.is_dir():
            print(f"| {folder} | (missing) | | | | | | |")
            continue
        paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        det_w, det_c, fit_w, fit_c, reproj, found = [], [], [], [], [], 0
        cfg = ReconstructConfig()
        for p in paths:
            rgb = load_image(p).rgb
            kfile = p.with_name(p.stem.removesuffix("_img") + "_K.npy")
            K = as_intrinsics(np.load(kfile) if kfile.is_file() else None, rgb.shape[:2], cfg.fov_deg)
            det_w.append(median_seconds(lambda: detect_hands(rgb), args.repeats) * 1000.0)
            det_c.append(_cpu_ms(lambda: detect_hands(rgb), args.repeats))
            dets = detect_hands(rgb)
            found += bool(dets)
            for d in dets:
                model = hand_model(d.side)
                call = lambda: fit_hands(model, d.keypoints_2d[None].double(), d.world_landmarks[None].double(), K[None], cfg)  # noqa: E731
                fit_w.append(median_seconds(call, args.repeats) * 1000.0)
                fit_c.append(_cpu_ms(call, args.repeats))
                reproj.append(float(call().reprojection_px[0]))
        med = lambda xs: f"{statistics.median(xs):.0f}" if xs else "-"  # noqa: E731
        mean = lambda xs: f"{np.mean(xs):.2f}" if xs else "-"  # noqa: E731
        print(f"| {folder.name} | {len(paths)} | {found} | {med(det_w)} | {med(det_c)} | {med(fit_w)} | {med(fit_c)} | {mean(reproj)} |")
    print("\nmedians over images (detection) and hands (fitting); reprojection: mean over hands.")


if __name__ == "__main__":
    main()
