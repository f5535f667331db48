"""Synthetic data engine throughput: samples per second end to end, and where the time goes.

    .venv/bin/python benchmarks/bm_data.py [--preset paired] [--num 512] [--workers 1 2] [--size 256]

Generates ``--num`` samples of a preset (default ``paired`` at 256x256: HOI + hand-only renders,
depth, masks, 500 + 500 SDF points per surface + 500 uniform, grasp synthesis included) into a
temporary store once per worker count, and prints a markdown table: samples/s, grasp acceptance,
and the per-sample split between grasping, scene set-up, rendering, labels, SDF samples and
writing (single-process run). The ratio compares each run with one worker. Each worker process
builds a pooled object's SDF grid and distance tree the first time it draws it (64 objects, ~45 ms
each), so runs much shorter than the default 512 samples measure mostly that warm-up.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import torch

from hoikit.data.synth.generate import generate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paired")
    ap.add_argument("--num", type=int, default=512)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--shard-size", type=int, default=64)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"preset {args.preset}, {args.num} samples at {args.size}x{args.size}\n")
    rows, base = [], None
    for w in args.workers:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            wr = generate(Path(d) / "ds", args.num, preset=args.preset, seed=0, workers=w, shard_size=args.shard_size,
                          progress=False, image_size=args.size)
            dt = time.perf_counter() - t0
            size_mb = sum(p.stat().st_size for p in (Path(d) / "ds" / "shards").iterdir()) / 2**20
        st = wr.stats
        rate = args.num / dt
        base = base or rate
        acc = st.get("grasps", 0) / st["grasp_attempts"] if st.get("grasp_attempts") else float("nan")
        rows.append((w, rate, rate / base, acc, size_mb / args.num, st))
    print("| workers | samples/s | vs 1 worker | grasp acceptance | MB/sample |")
    print("|---|---|---|---|---|")
    for w, rate, ratio, acc, mb, _ in rows:
        print(f"| {w} | {rate:.1f} | {ratio:.2f}x | {acc:.1%} | {mb:.2f} |")
    st = rows[0][5]
    n = st["samples"]
    total = sum(st.get(k, 0.0) for k in ("grasp_s", "scene_s", "render_s", "labels_s", "sdf_s"))
    wall = 1.0 / rows[0][1]
    print("\nper-sample split (1 worker), ms:")
    print("| grasp | scene | render | labels | sdf | write + other | total |")
    print("|---|---|---|---|---|---|---|")
    parts = [st.get(k, 0.0) / n * 1000 for k in ("grasp_s", "scene_s", "render_s", "labels_s", "sdf_s")]
    print("| " + " | ".join(f"{p:.1f}" for p in parts) + f" | {(wall - total / n) * 1000:.1f} | {wall * 1000:.1f} |")


if __name__ == "__main__":
    main()
