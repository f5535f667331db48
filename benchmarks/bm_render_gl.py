"""GL renderer frames per second on the CPU (Mesa llvmpipe through EGL), 256x256 by default.

    .venv/bin/python benchmarks/bm_render_gl.py [--size 256] [--frames 200] [--threads 2]

Scene: hoikit's built-in hand (778 vertices, 1552 faces) at 0.4 m plus an object of about 2,000
faces (a trimesh cylinder, 500 sections: 2,000 faces) beside it, per-vertex colours, the default lights.
Every frame re-poses the hand (a new vertex array, so vertex normals and the upload are timed)
and reads back RGB + depth + mask (and, in a second row, normals too). Prints the median frame
time over ``--frames`` frames after a warm-up and the frames per second, against the issue's
target of 100 fps on 2 cores. ``--threads`` sets llvmpipe's LP_NUM_THREADS and torch's threads.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("LP_NUM_THREADS", str(args.threads))  # read by Mesa when the context starts

    import numpy as np
    import torch
    import trimesh

    from hoikit.hand import HandModel
    from hoikit.render.gl import GLRenderer
    from hoikit.render.scene import MeshInstance

    torch.set_num_threads(args.threads)
    hand = HandModel()
    g = torch.Generator().manual_seed(0)
    poses = 0.3 * torch.randn(args.frames + args.warmup, 48, generator=g)
    with torch.no_grad():
        verts = hand(poses).vertices.numpy()
    verts = verts - verts.mean(1, keepdims=True) + np.array([0.0, 0.0, 0.4])
    faces = hand.faces.numpy()
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=500)
    obj_v = np.asarray(cyl.vertices) + np.array([0.06, 0.0, 0.45])
    obj_c = np.tile([[0.2, 0.5, 0.8]], (len(obj_v), 1))
    hand_c = np.tile([[0.9, 0.7, 0.6]], (len(faces), 1))
    S = args.size
    f = 1.2 * S
    K = np.array([[f, 0.0, (S - 1) / 2], [0.0, f, (S - 1) / 2], [0.0, 0.0, 1.0]])
    r = GLRenderer(S, S)

    def frame(i: int, normals: bool) -> float:
        t0 = time.perf_counter()
        out = r.render([MeshInstance(verts[i], faces, hand_c), MeshInstance(obj_v, cyl.faces, obj_c)], K, normals=normals)
        dt = time.perf_counter() - t0
        assert out.mask.max() == 2
        return dt

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"LP_NUM_THREADS={os.environ['LP_NUM_THREADS']}, torch threads {args.threads}")
    print(f"GL: {r.context.info['GL_RENDERER']} / {r.context.info['GL_VERSION']}")
    print(f"scene: hand {len(faces)} faces + cylinder {len(cyl.faces)} faces, {S}x{S}\n")
    print("| read back | median ms/frame | fps | target fps | ratio to target |")
    print("|---|---:|---:|---:|---:|")
    for normals, label in ((False, "RGB + depth + mask"), (True, "RGB + depth + mask + normals")):
        for i in range(args.warmup):
            frame(i, normals)
        ms = statistics.median(frame(args.warmup + i, normals) for i in range(args.frames)) * 1000.0
        print(f"| {label} | {ms:.2f} | {1000.0 / ms:.0f} | 100 | {1000.0 / ms / 100.0:.2f} |")
    r.close()


if __name__ == "__main__":
    main()
