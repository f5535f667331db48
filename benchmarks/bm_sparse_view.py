"""Volume rendering speed of the scenes of Qu et al. (ICCV 2023): empty-space skipping vs uniform
dense sampling.

    .venv/bin/python benchmarks/bm_sparse_view.py [--threads 1] [--size 256] [--repeats 3] [--neural-rays 2048]
        [--fit-iterations 5]

Scene: a hand grasping-distance from a ball, 256x256, camera 0.45 m away. The accuracy part uses
analytic SDF fields (a capsule skeleton around the 20 bones of
``hoikit.hand.kinematics.forward_kinematics`` in a relaxed pose, smooth-min union, colours per
finger; a striped ball), so that a ground truth can be rendered: the reference is dense sampling
with 512 + 512 points per ray over [near, far]. Rows:

- skip: ``render_sdf_fields`` with per-field boxes (the hand's joints' box + 3.5 cm, the ball's
  box + 1 cm) and the default 64 + 64 samples in 4 up-sampling rounds;
- dense N + N: no boxes, N coarse + N up-sampled points per ray over [near, far] = [0.2, 0.8] m.

For each row: time per view (median of ``--repeats``), PSNR against the reference, field point
evaluations. The speed-up is that of skip over the cheapest dense row whose PSNR is within 0.1 dB
of skip's (or better). A neural row times the same scene with Qu et al.'s networks (the ``cpu``
preset's HandField and ObjectField, untrained: geometric initialisation), skip vs dense 64 + 64,
on ``--neural-rays`` random rays scaled to a full view. With CUDA, the skip and dense 64 + 64
analytic rows are timed on the GPU too.

Fitting speed (``--fit-iterations``; 0 skips it): steps per second of the online stage
(:func:`hoikit.pipelines.sparse_view.fit_frame`, 512 rays per step over 3 views, interaction loss
on) on frame 3 of the seq0 sequence (``--preset sequence --num 16 --seed 0 --set paired=true --set
image_size=192``, generated into a temporary folder), with the shipped neural models
(``shipped:seq0-hand`` + ``shipped:seq0-object``) and with the analytic fallback scene.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hoikit.hand.kinematics import BONE_PARENT_JOINT, canonical_params, forward_kinematics
from hoikit.metrics.image import psnr
from hoikit.render.volume import camera_rays, render_sdf_fields

NEAR, FAR = 0.2, 0.8
FINGER_COLOURS = torch.tensor([[0.85, 0.55, 0.45], [0.9, 0.6, 0.5], [0.8, 0.5, 0.4], [0.75, 0.45, 0.38], [0.7, 0.42, 0.35]])


def hand_pose():
    th = canonical_params(1, torch.float64)
    th[0, 16:26:2] = 0.35  # level-1 flexion
    th[0, 26:36] = 0.45  # level 2-3 flexion
    th[0, 6:9] = torch.tensor([-0.02, 0.07, 0.45])
    L = torch.tensor([0.04, 0.035, 0.03, 0.025] * 5, dtype=torch.float64)[None]
    L[0, 4::4] = 0.09
    return forward_kinematics(th, L).joints[0]


class CapsuleHand:
    """Smooth union (k = 5 mm) of capsules of radius 9 mm (palm bones 12 mm) around the bones."""

    def __init__(self, joints, device):
        par = torch.tensor(BONE_PARENT_JOINT)
        self.a, self.b = joints[par].float().to(device), joints[1:].float().to(device)
        self.r = torch.tensor([0.012 if i % 4 == 0 else 0.009 for i in range(20)], device=device)
        self.col = FINGER_COLOURS.repeat_interleave(4, 0).to(device)
        lo, hi = joints.min(0).values.float(), joints.max(0).values.float()
        self.box = torch.stack([lo - 0.035, hi + 0.035]).to(device)

    def _d(self, x):
        ab = self.b - self.a
        t = (((x[:, None] - self.a) * ab).sum(-1) / (ab * ab).sum(-1)).clamp(0, 1)
        return (x[:, None] - self.a - t[..., None] * ab).norm(dim=-1) - self.r

    def sdf(self, x):
        return -0.005 * torch.logsumexp(-self._d(x) / 0.005, -1)

    def __call__(self, x, d):
        dist = self._d(x)
        w = torch.softmax(-dist / 0.005, -1)
        return -0.005 * torch.logsumexp(-dist / 0.005, -1), w @ self.col


class StripedBall:
    def __init__(self, c, r, device):
        self.c, self.r = torch.tensor(c, device=device), r
        self.box = torch.stack([self.c - r - 0.01, self.c + r + 0.01])

    def sdf(self, x):
        return (x - self.c).norm(dim=-1) - self.r

    def __call__(self, x, d):
        s = 0.5 + 0.5 * torch.sin(150 * (x[:, 1] - self.c[1]))
        col = torch.stack([0.2 + 0.6 * s, 0.3 + 0.2 * s, 0.8 - 0.5 * s], -1)
        return self.sdf(x), col


def view(size, device):
    f = 1.1 * size
    K = torch.tensor([[f, 0.0, (size - 1) / 2], [0.0, f, (size - 1) / 2], [0.0, 0.0, 1.0]], device=device)
    return camera_rays(K, torch.eye(4, device=device), size, size)


def render(o, d, fields, n, skip, chunk=2048, inv_s=4000.0, up_steps=4):
    rgb = []
    evals = 0
    bounds = [f.box for f in fields] if skip else None
    with torch.no_grad():
        for i in range(0, o.shape[0], chunk):
            out = render_sdf_fields(o[i:i + chunk], d[i:i + chunk], fields, inv_s, near=NEAR, far=FAR, n_samples=n,
                                    n_importance=n, up_steps=up_steps, bounds=bounds, background=torch.ones(3, device=o.device))
            rgb.append(out.rgb)
            evals += out.num_evaluations
    return torch.cat(rgb), evals


def timed(fn, repeats):
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def analytic_rows(size, repeats, device, dense_ns=(16, 32, 64, 128, 256)):
    o, d = view(size, device)
    fields = [CapsuleHand(hand_pose(), device), StripedBall([0.03, 0.02, 0.42], 0.03, device)]
    img = lambda rgb: rgb.T.reshape(1, 3, size, size).clamp(0, 1).double().cpu()  # noqa: E731
    t0 = time.perf_counter()
    ref, _ = render(o, d, fields, 512, False, chunk=512, up_steps=8)
    t_ref = time.perf_counter() - t0
    rows = []
    for n in (64, 16):
        t, (rgb, ev) = timed(lambda: render(o, d, fields, n, True), repeats)
        rows.append((f"skip {n} + {n}", t, psnr(img(rgb), img(ref)).item(), ev))
    for n in dense_ns:
        t, (rgb, ev) = timed(lambda: render(o, d, fields, n, False), max(1, repeats if n < 256 else 1))
        rows.append((f"dense {n} + {n}", t, psnr(img(rgb), img(ref)).item(), ev))
    return rows, t_ref


def neural_rows(size, n_rays, device):
    from hoikit.hand.kinematics import joints_to_params
    from hoikit.pipelines.sparse_view import PRESETS, HOIScene, HandPose, ObjectPose, build_scene

    torch.manual_seed(0)
    cfg = PRESETS["cpu"]["pipeline"]
    hand = build_scene(cfg, "hand").hand
    obj = build_scene(cfg, "object", torch.tensor([[-0.03] * 3, [0.03] * 3]), 0.03).obj
    scene = HOIScene(hand, obj).to(device).eval()
    th, L = joints_to_params(hand_pose()[None].float())
    hp = HandPose(th[0].to(device), L[0].to(device))
    op = ObjectPose(torch.tensor([1.0, 0, 0, 0, 1, 0], device=device), torch.tensor([0.03, 0.02, 0.42], device=device))
    o, d = view(size, device)
    g = torch.Generator().manual_seed(0)
    sel = torch.randperm(o.shape[0], generator=g)[:n_rays].to(device)
    scale = o.shape[0] / n_rays
    out = {}
    for name, skip in (("skip 64 + 64", True), ("dense 64 + 64", False)):
        t0 = time.perf_counter()
        with torch.no_grad():
            for i in range(0, n_rays, 1024):
                scene.render(o[sel[i:i + 1024]], d[sel[i:i + 1024]], hp, op, skip=skip, near=NEAR, far=FAR,
                             n_samples=64, n_importance=64, up_steps=4)
        out[name] = (time.perf_counter() - t0) * scale
    return out


def fit_rows(iterations: int, rays: int = 512) -> dict[str, float]:
    """Steps per second of :func:`fit_frame` with the neural and the analytic scene (module docstring)."""
    import tempfile

    from hoikit.data.synth.generate import generate
    from hoikit.pipelines.sparse_view import (AnalyticHOIScene, FitConfig, HOIScene, fit_frame, load_frame, load_scene,
                                              noisy_init, split_views)
    from hoikit.pipelines.sparse_view.fit import object_points_of

    with tempfile.TemporaryDirectory() as tmp:
        generate(tmp, 16, preset="sequence", seed=0, progress=False, paired=True, image_size=192)
        frame = load_frame(tmp, 3)
    fitv, _ = split_views(frame.views, 3)
    h0, o0 = noisy_init(frame.gt, 8.0, 10.0, 10.0, seed=0)
    hand, _, _ = load_scene("shipped:seq0-hand")
    obj, _, _ = load_scene("shipped:seq0-object")
    scenes = {"neural (shipped seq0 models)": HOIScene(hand=hand.hand, obj=obj.obj),
              "analytic fallback": AnalyticHOIScene.for_views(frame.views, frame.gt.object_vertices_local, frame.gt.object_faces)}
    out = {}
    for name, scene in scenes.items():
        object_points_of(scene)  # the one-off marching cubes of the neural object, outside the timing
        fit_frame(scene, fitv, h0, o0, FitConfig(iterations=1, rays_per_step=rays))  # warm-up
        t0 = time.perf_counter()
        fit_frame(scene, fitv, h0, o0, FitConfig(iterations=iterations, rays_per_step=rays))
        out[name] = iterations / (time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dense", type=int, nargs="+", default=[16, 32, 64, 128, 256], help="N of the dense N + N rows")
    ap.add_argument("--neural-rays", type=int, default=2048, help="rays of the neural row (0: skip the row)")
    ap.add_argument("--fit-iterations", type=int, default=5, help="timed fitting steps per scene (0: skip)")
    ap.add_argument("--no-render", action="store_true", help="only the fitting speed")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    if args.fit_iterations:
        fr = fit_rows(args.fit_iterations)
        print(f"\n## online fitting, seq0 frame 3 (192x192, 3 views, 512 rays per step), CPU, {args.threads} thread(s)\n")
        print("| scene | steps / s | s / step |")
        print("|---|---:|---:|")
        for k, v in fr.items():
            print(f"| {k} | {v:.2f} | {1 / v:.2f} |")
    for dev in ([] if args.no_render else devices):
        name = torch.cuda.get_device_name() if dev == "cuda" else f"CPU, {args.threads} thread(s)"
        rows, t_ref = analytic_rows(args.size, args.repeats, dev, args.dense)
        print(f"\n## analytic hand + ball, {args.size}x{args.size}, {name}, torch {torch.__version__} (reference: {t_ref:.1f} s)\n")
        print("| sampling | s / view | PSNR vs reference dB | field evaluations |")
        print("|---|---:|---:|---:|")
        for r in rows:
            print(f"| {r[0]} | {r[1]:.3f} | {r[2]:.2f} | {r[3]:,} |")
        dense = [r for r in rows if r[0].startswith("dense")]
        for skip in (r for r in rows if r[0].startswith("skip")):
            ok = [r for r in dense if r[2] >= skip[2] - 0.1]
            if ok:
                best = min(ok, key=lambda r: r[1])
                print(f"\n{skip[0]} vs the cheapest dense row at equal PSNR ({best[0]}, {best[2]:.2f} dB vs {skip[2]:.2f} dB): "
                      f"{best[1] / skip[1]:.1f}x faster")
            else:
                worst = dense[-1]
                print(f"\n{skip[0]}: no dense row reaches its PSNR within 0.1 dB; the densest ({worst[0]}, {worst[2]:.2f} dB "
                      f"vs {skip[2]:.2f} dB) is {worst[1] / skip[1]:.1f}x slower (a lower bound of the speed-up)")
        if args.neural_rays:
            nt = neural_rows(args.size, args.neural_rays, dev)
            print(f"\nneural fields (cpu preset networks), {args.neural_rays} random rays scaled to a view: "
                  + ", ".join(f"{k} {v:.1f} s / view" for k, v in nt.items())
                  + f" ({nt['dense 64 + 64'] / nt['skip 64 + 64']:.1f}x)")


if __name__ == "__main__":
    main()
