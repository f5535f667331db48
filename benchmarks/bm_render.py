"""Renderer speed on the CPU: OpenGL (moderngl + EGL) and the soft rasteriser.

    .venv/bin/python benchmarks/bm_render.py [--threads 2]

Scene: 256x256, hoikit's built-in hand (1,552 faces) grasping-distance from a 1,280-face sphere
plus a 960-face cylinder (2,240 object faces), camera 0.45 m away. GL: frames per second with
RGB + depth + mask read back. Soft rasteriser: forward and forward + backward (gradient of the
mean silhouette + RGB w.r.t. the hand vertices and colours) at batch 1 and 8, and peak memory.
"""

from __future__ import annotations

import argparse
import resource

import numpy as np
import torch
import trimesh
from _timing import median_seconds as med

from hoikit.hand import HandModel, named_pose
from hoikit.render import SoftRasterSettings, soft_render


def scene():
    hand = HandModel()
    pose = named_pose("relaxed", hand.joint_frames, global_orient=torch.tensor([[-np.pi / 2, 0.0, 0.0]]))
    hv = hand(pose, trans=torch.tensor([[-0.08, 0.0, 0.45]])).vertices[0].detach()
    sph = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.08, sections=240)
    sv = torch.tensor(sph.vertices, dtype=torch.float32) + torch.tensor([0.02, 0.02, 0.40])
    cv = torch.tensor(cyl.vertices, dtype=torch.float32) + torch.tensor([-0.03, 0.04, 0.42])
    K = torch.tensor([[600.0, 0.0, 127.5], [0.0, 600.0, 127.5], [0.0, 0.0, 1.0]])
    obj_v = torch.cat([sv, cv])
    obj_f = torch.cat([torch.tensor(sph.faces), torch.tensor(cyl.faces) + len(sv)])
    return hv, hand.faces, obj_v, obj_f, K


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    hv, hf, ov, of, K = scene()
    print(f"faces: hand {len(hf)}, object {len(of)}; 256x256; torch {torch.__version__}, threads {args.threads}\n")
    print("| renderer | batch | mode | ms per call | per image ms |")
    print("|---|---:|---|---:|---:|")
    try:
        from hoikit.render.gl import GLRenderer
        from hoikit.render.scene import MeshInstance

        gl = GLRenderer(256, 256)
        meshes = [MeshInstance(hv.numpy(), hf.numpy(), np.full((len(hv), 3), 0.8)), MeshInstance(ov.numpy(), of.numpy(), np.full((len(ov), 3), 0.4))]
        t = med(lambda: gl.render(meshes, K.numpy()), 100)
        print(f"| OpenGL (llvmpipe), RGB + depth + mask read back | 1 | render | {t * 1000:.2f} | {t * 1000:.2f} ({1 / t:.0f} fps) |")
    except Exception as e:  # noqa: BLE001 - report and go on with the soft rasteriser
        print(f"| OpenGL | - | unavailable: {e} | | |")
    hcol = torch.full((len(hv), 3), 0.8)
    ocol = torch.full((len(ov), 3), 0.4)
    for B in (1, 8):
        v = hv.expand(B, -1, -1).contiguous()
        o = ov.expand(B, -1, -1).contiguous()

        def fwd():
            with torch.no_grad():
                soft_render([(v, hf, hcol, 1), (o, of, ocol, 2)], K, (256, 256), SoftRasterSettings())

        def fwd_bwd():
            vg = v.clone().requires_grad_(True)
            cg = hcol.clone().requires_grad_(True)
            r = soft_render([(vg, hf, cg, 1), (o, of, ocol, 2)], K, (256, 256), SoftRasterSettings())
            (r.silhouette.mean() + r.rgb.mean()).backward()

        def hard():
            soft_render([(v, hf, hcol, 1), (o, of, ocol, 2)], K, (256, 256), SoftRasterSettings(hard=True))

        n = 7 if B == 1 else 3
        for name, fn in (("soft forward", fwd), ("soft forward + backward", fwd_bwd), ("hard (z-buffer) forward", hard)):
            t = med(fn, n)
            print(f"| torch soft rasteriser | {B} | {name} | {t * 1000:.0f} | {t * 1000 / B:.0f} |")
    print(f"\npeak resident memory of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
