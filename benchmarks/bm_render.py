"""Renderer speed on the CPU: OpenGL (moderngl + EGL) and the soft rasteriser.

    .venv/bin/python benchmarks/bm_render.py [--threads 2] [--repeats 10] [--batches 1 8] [--baseline FILE]

Scene: 256x256, hoikit's built-in hand (1,552 faces) grasping-distance from a 1,280-face sphere
plus a 960-face cylinder (2,240 object faces), camera 0.45 m away. GL: frames per second with
RGB + depth + mask read back. Soft rasteriser: forward and forward + backward (gradient of the
mean silhouette + RGB w.r.t. the hand vertices and colours, or the vertices only) at batch 1 and
8, min and median of ``--repeats`` calls. The forward + backward rows compare the analytic
backward (the default) with autograd through the same maths (``analytic_backward=False``, the
previous implementation) and, with ``--baseline FILE``, with a saved copy of an older
``hoikit/render/soft.py``; the compared calls are interleaved so they see the same machine noise.
Peak memory: resident set of a fresh process around one batch-8 forward + backward.
"""

from __future__ import annotations

import argparse
import importlib.util
import resource
import statistics
import subprocess
import sys
import time

import numpy as np
import torch
import trimesh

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


def load_baseline(path: str):
    """A saved copy of hoikit/render/soft.py, imported beside the current one (relative imports work)."""
    name = "hoikit.render._soft_baseline"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod.soft_render, mod.SoftRasterSettings


def fwd_bwd_fn(render, settings_cls, v, hf, hcol, o, of, ocol, K, colours: bool, **kw):
    def fn():
        vg = v.clone().requires_grad_(True)
        cg = hcol.clone().requires_grad_(colours)
        r = render([(vg, hf, cg, 1), (o, of, ocol, 2)], K, (256, 256), settings_cls(**kw))
        (r.silhouette.mean() + r.rgb.mean()).backward()

    return fn


def interleaved(fns: dict, n: int) -> dict:
    """{name: (min s, median s)} of n calls of each function, after one warm-up call, interleaved."""
    for fn in fns.values():
        fn()
    ts = {k: [] for k in fns}
    for _ in range(n):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            ts[k].append(time.perf_counter() - t0)
    return {k: (min(v), statistics.median(v)) for k, v in ts.items()}


def peak_rss_mb() -> float:
    """Peak resident set of this process (VmHWM: unlike ru_maxrss, not inherited across fork + exec)."""
    try:
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM")) / 1024
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_probe(mode: str) -> None:
    """Run in a fresh process: peak RSS growth (MB) over one batch-8 forward + backward."""
    hv, hf, ov, of, K = scene()
    v, o = hv.expand(8, -1, -1).contiguous(), ov.expand(8, -1, -1).contiguous()
    hcol, ocol = torch.full((len(hv), 3), 0.8), torch.full((len(ov), 3), 0.4)
    kw = {"analytic_backward": mode == "analytic"}
    tiny = fwd_bwd_fn(soft_render, SoftRasterSettings, hv[None], hf, hcol, ov[None], of, ocol, K, True, **kw)
    tiny()  # imports, allocator and thread pools warmed on a batch of 1
    before = peak_rss_mb()
    fwd_bwd_fn(soft_render, SoftRasterSettings, v, hf, hcol, o, of, ocol, K, True, **kw)()
    after = peak_rss_mb()
    print(f"{after - before:.0f} {after:.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=10, help="timed calls per row at batch 1 (batch 8: a third, at least 3)")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8], help="batch sizes of the soft rasteriser rows")
    ap.add_argument("--baseline", help="a saved copy of an older hoikit/render/soft.py to compare forward + backward with")
    ap.add_argument("--memory-probe", choices=["analytic", "autograd"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.memory_probe:
        memory_probe(args.memory_probe)
        return
    hv, hf, ov, of, K = scene()
    print(f"faces: hand {len(hf)}, object {len(of)}; 256x256; torch {torch.__version__}, threads {args.threads}\n")
    print("| renderer | batch | mode | min ms | median ms | median per image ms | vs autograd |")
    print("|---|---:|---|---:|---:|---:|---:|")
    try:
        from hoikit.render.gl import GLRenderer
        from hoikit.render.scene import MeshInstance

        gl = GLRenderer(256, 256)
        meshes = [MeshInstance(hv.numpy(), hf.numpy(), np.full((len(hv), 3), 0.8)), MeshInstance(ov.numpy(), of.numpy(), np.full((len(ov), 3), 0.4))]
        t = interleaved({"gl": lambda: gl.render(meshes, K.numpy())}, 100)["gl"]
        print(f"| OpenGL (llvmpipe), RGB + depth + mask read back | 1 | render | {t[0] * 1000:.2f} | {t[1] * 1000:.2f} "
              f"| {t[1] * 1000:.2f} ({1 / t[1]:.0f} fps) | |")
    except Exception as e:  # noqa: BLE001 - report and go on with the soft rasteriser
        print(f"| OpenGL | - | unavailable: {e} | | | | |")
    baseline = load_baseline(args.baseline) if args.baseline else None
    hcol = torch.full((len(hv), 3), 0.8)
    ocol = torch.full((len(ov), 3), 0.4)
    for B in args.batches:
        v = hv.expand(B, -1, -1).contiguous()
        o = ov.expand(B, -1, -1).contiguous()
        n = args.repeats if B == 1 else max(3, args.repeats // 3)

        def fwd():
            with torch.no_grad():
                soft_render([(v, hf, hcol, 1), (o, of, ocol, 2)], K, (256, 256), SoftRasterSettings())

        def hard():
            soft_render([(v, hf, hcol, 1), (o, of, ocol, 2)], K, (256, 256), SoftRasterSettings(hard=True))

        def row(name, t, ref=None):
            ratio = f"{t[1] / ref[1]:.2f}x" if ref else ""
            print(f"| torch soft rasteriser | {B} | {name} | {t[0] * 1000:.0f} | {t[1] * 1000:.0f} | {t[1] * 1000 / B:.0f} | {ratio} |")

        row("soft forward", interleaved({"f": fwd}, n)["f"])
        for colours in (True, False):
            wrt = "verts + colours" if colours else "verts only"
            fns = {
                "analytic": fwd_bwd_fn(soft_render, SoftRasterSettings, v, hf, hcol, o, of, ocol, K, colours),
                "autograd": fwd_bwd_fn(soft_render, SoftRasterSettings, v, hf, hcol, o, of, ocol, K, colours, analytic_backward=False),
            }
            if baseline:
                fns["baseline"] = fwd_bwd_fn(*baseline, v, hf, hcol, o, of, ocol, K, colours)
            ts = interleaved(fns, n)
            row(f"soft forward + backward ({wrt}), analytic backward", ts["analytic"], ts["autograd"])
            row(f"soft forward + backward ({wrt}), autograd", ts["autograd"], ts["autograd"])
            if baseline:
                row(f"soft forward + backward ({wrt}), baseline {args.baseline}", ts["baseline"], ts["autograd"])
                print(f"|  | {B} | analytic / baseline (medians) | | | | {ts['analytic'][1] / ts['baseline'][1]:.2f}x |")
        row("hard (z-buffer) forward", interleaved({"h": hard}, n)["h"])
    print()
    for mode in ("analytic", "autograd"):
        out = subprocess.run([sys.executable, __file__, "--threads", str(args.threads), "--memory-probe", mode],
                             capture_output=True, text=True, check=True).stdout.split()
        print(f"batch 8 soft forward + backward ({mode}): peak RSS +{out[0]} MB over the warmed process ({out[1]} MB in all)")
    print(f"peak resident memory of this process: {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
