"""Speed of the Sensors 2026 RGB-D method's test-time meshing and network (pipelines/rgbd_recon) on
the CPU (and a GPU).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bm_rgbd_recon.py [--resolution 128] [--no-network]
        [--no-meshing] [--ckpt shipped [--frames 3] [--dense] [--unfolded] [--band 1] [--chunk N] [--refine depth]]
        [--device cpu|cuda]
    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bm_rgbd_recon.py --train-step [--presets cpu] [--batch 8] [--reps 3]
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bm_rgbd_recon.py --shrink-wrap [--objects 3] [--reps 3]

Meshing: marching cubes of an SDF on all ``resolution^3`` grid points (:func:`marching_cubes_dense`)
against the coarse-to-fine extraction that evaluates only cells near the surface
(:func:`marching_cubes_coarse_to_fine`), on

* ``mlp``: an SDF MLP with random weights (4 x 256 softplus layers, geometric initialisation of
  Atzmon & Lipman 2020 plus noise: a random blob) in the cube [-1, 1]^3, the normalised frame of the
  RGB-D paper's SDF decoders;
* ``hand``: an analytic hand-sized SDF (palm and five finger capsules, 1-Lipschitz) in a 24 cm cube,
  the scale of a hand-object pair;

with the time, the SDF evaluations, their ratio, and the Chamfer distance (cm^2, metres as given)
between the two meshes' vertex sets (0 for the same mesh; sampled surfaces would add the metric's
sampling floor), the claim being < 1e-4 cm^2 and >= 10x faster.

Network (``--no-network`` skips it): the rgbd_recon model's forward time per image and peak memory
per preset (peak memory: CUDA max allocated on a GPU; on the CPU the process's peak resident set
size, which includes Python and the libraries, so run it first), and the coarse-to-fine meshing of its own SDF decoders (random weights: the surface
may be missing or odd; the time per evaluated point is what matters), with the dense cost
extrapolated from the decoder's measured throughput.

Trained model (``--ckpt``, e.g. ``shipped``): what one image costs with real weights, on the first
``--frames`` frames of the held-out benchmark (regenerated in a temporary folder: the rgbd preset,
seed 1, object_seed 1, 128x128, the same frames as ``data/rgbd_eval`` of docs/results.md).
Per frame: the network's forward (median of 3), then the coarse-to-fine marching cubes of the
hand and the object SDF at ``--resolution`` (the eval's default mesher), each timed once; the
per-image total is forward + both meshes, the paper's 3.429 s (RTX 4090) is of the same pipeline.
``--dense`` also meshes both SDFs on every grid point and reports the speed-up and whether the two
meshes are the same (identical vertices and faces, and their vertex sets' Chamfer distance): the coarse-to-fine
guarantee assumes a ``--band``-Lipschitz SDF, which a trained decoder need not be.
``--unfolded`` also meshes both SDFs coarse-to-fine through the decoders' module forward (the
image feature computed per point, the naive form) instead of ``sdf_fn``'s
:class:`~hoikit.pipelines.rgbd_recon.FoldedSDF`, with the speed-up, whether the faces are the
same, and the largest vertex difference (float rounding only).
``--chunk N`` also meshes both SDFs with ``sdf_fn(..., chunk=N)`` points per decoder call
instead of its default, with the speed-up of the default and whether the meshes are the same (the
values do not depend on the chunk; the time does, through the CPU's caches).
``--refine depth`` also times the depth-consistent refinement of the GCN reconstruction
(:func:`~hoikit.pipelines.rgbd_recon.refine_reconstruction`) and its start fit alone (the hand model
fitted to the network's joints and vertices), and the image's total with it.

Training step (``--train-step``): forward, every loss term and backward of one batch of
``--batch`` real training frames (the rgbd preset, seed 0, regenerated in a temporary folder) per
preset, with the vertex-penetration queries running one SDF decoder each (the code) against both
decoders with one result kept (the naive form, before 2026-12-24); the two are the same to the
bit (tests), so only the time differs. A third column runs the code's form under bf16 autocast
(``hoikit train --precision bf16``). Median of ``--reps``, the forms interleaved.

Object labels (``--shrink-wrap``): the ray casting of the template shrink-wrap
(:func:`~hoikit.pipelines.rgbd_recon.graphs.shrink_wrap`, one ray per template vertex from the
object's centre, 1,000 rays) on the data engine's objects (every family, ``--objects`` seeds
each): the cone-culled test against testing every (ray, triangle) pair (the form before
2026-12-24), with the largest difference of the farthest hits.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds  # noqa: E402

from hoikit.geometry.isosurface import marching_cubes_coarse_to_fine, marching_cubes_dense  # noqa: E402
from hoikit.metrics import chamfer_cm2  # noqa: E402


class RandomSDFMLP(nn.Module):
    """Geometric-initialised SDF MLP (about |x| - 0.5) with noise on the last layer."""

    def __init__(self, hidden: int = 256, layers: int = 4, noise: float = 0.3, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        dims = [3] + [hidden] * layers + [1]
        self.lins = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        with torch.no_grad():
            for i, lin in enumerate(self.lins):
                if i < len(self.lins) - 1:
                    lin.weight.copy_(torch.randn(lin.weight.shape, generator=g) * (2 / dims[i + 1]) ** 0.5)
                    lin.bias.zero_()
                else:
                    lin.weight.copy_((np.pi / dims[i]) ** 0.5 + torch.randn(lin.weight.shape, generator=g) * noise / dims[i] ** 0.5)
                    lin.bias.fill_(-0.5)

    def forward(self, x):
        for lin in self.lins[:-1]:
            x = nn.functional.softplus(lin(x), beta=100)
        return self.lins[-1](x).squeeze(-1)


def _capsule(p, a, b, r):
    a, b = torch.as_tensor(a, dtype=p.dtype), torch.as_tensor(b, dtype=p.dtype)
    ab = b - a
    t = ((p - a) @ ab / (ab @ ab)).clamp(0, 1)
    return (p - a - t[:, None] * ab).norm(dim=1) - r


def hand_sdf(p):
    """Palm + five fingers as a union of capsules, metres (about 17 cm long)."""
    parts = [_capsule(p, [0.0, -0.02, 0], [0.0, 0.02, 0], 0.02)]
    for y, length in zip((-0.03, -0.015, 0.0, 0.015, 0.03), (0.05, 0.07, 0.08, 0.075, 0.06)):
        parts.append(_capsule(p, [0.02, y * 0.8, 0], [0.02 + length, y, 0.005], 0.007))
    return torch.stack(parts, 0).min(0).values


def meshing(res: int, reps: int) -> None:
    cases = {
        "mlp": (RandomSDFMLP().eval(), [[-1.0] * 3, [1.0] * 3]),
        "hand": (hand_sdf, [[-0.07, -0.12, -0.12], [0.17, 0.12, 0.12]]),
    }
    print(f"meshing at {res}^3 ({res ** 3:,} grid points), CPU, {torch.get_num_threads()} thread(s)")
    print(f"  {'sdf':<6} {'dense s':>9} {'c2f s':>8} {'speed-up':>9} {'dense evals':>12} {'c2f evals':>10} "
          f"{'ratio':>7} {'faces':>7} {'Chamfer cm2':>12}")
    for name, (fn, bounds) in cases.items():
        out = {}

        def dense():
            out["d"] = marching_cubes_dense(fn, bounds, res)

        def c2f():
            out["c"] = marching_cubes_coarse_to_fine(fn, bounds, res, base=16)

        n = 1 if name == "mlp" else reps
        td = median_seconds(dense, n) if name != "mlp" else _once(dense)
        tc = median_seconds(c2f, n)
        d, c = out["d"], out["c"]
        cd = chamfer_cm2(c.vertices, d.vertices)  # the vertex sets: 0 for the same mesh, no sampling floor
        print(f"  {name:<6} {td:9.3f} {tc:8.3f} {td / tc:8.1f}x {d.n_evaluations:12,} {c.n_evaluations:10,} "
              f"{d.n_evaluations / c.n_evaluations:6.1f}x {len(c.faces):7,} {cd:12.2e}")


def _once(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def network(res: int, presets: list[str], device: str) -> None:
    # ---- the rgbd_recon network (engineer A's model): imported, not edited -------------------
    from hoikit.pipelines.rgbd_recon import PRESETS
    from hoikit.pipelines.rgbd_recon.evaluate import sdf_bounds
    from hoikit.pipelines.rgbd_recon.flops import count_parameters
    from hoikit.pipelines.rgbd_recon.model import RGBDReconNet

    dev = torch.device(device)
    print(f"network per image on {dev} ({torch.get_num_threads()} thread(s)); meshing the model's own decoders at {res}^3")
    print(f"  {'preset':<9} {'size':>5} {'params M':>9} {'forward s':>10} {'peak MB':>8} {'SDF pts/s':>11} "
          f"{'c2f evals':>10} {'c2f s':>7} {'dense s (extrap.)':>18}")
    for name in presets:
        torch.manual_seed(0)
        cfg = PRESETS[name]["pipeline"]
        net = RGBDReconNet(cfg).to(dev).eval()
        S = cfg.image_size
        K = torch.tensor([[[1.2 * S, 0, S / 2], [0, 1.2 * S, S / 2], [0, 0, 1]]], device=dev)
        rgb = torch.rand(1, 3, S, S, device=dev)
        depth = 0.45 + 0.05 * torch.rand(1, 1, S, S, device=dev)
        if dev.type == "cuda":
            torch.cuda.reset_peak_memory_stats(dev)
        with torch.no_grad():
            t_fwd = median_seconds(lambda: net(rgb, depth, K), 3)
            out = net(rgb, depth, K)
        peak = torch.cuda.max_memory_allocated(dev) / 2**20 if dev.type == "cuda" else _rss_mb()
        row = f"  {name:<9} {S:5d} {count_parameters(net) / 1e6:9.2f} {t_fwd:10.3f} {peak:8.0f}"
        if net.scm is None:
            print(row + "   (no SDF decoders)")
            continue
        fn = net.sdf_fn(out, 0, "hand")
        b = sdf_bounds(out.hand_vertices[0], out.object_vertices[0], out.joints[0], out.corners[0])
        pts = torch.as_tensor(b[0] + np.random.default_rng(0).random((100_000, 3)) * (b[1] - b[0]), dtype=torch.float32, device=dev)
        rate = 100_000 / median_seconds(lambda: fn(pts), 2)
        t0 = time.perf_counter()
        m = marching_cubes_coarse_to_fine(fn, b, res, base=16, device=dev)
        t_c2f = time.perf_counter() - t0
        print(row + f" {rate:11,.0f} {m.n_evaluations:10,} {t_c2f:7.2f} {res ** 3 / rate:18.2f}"
              + ("   (no surface: untrained decoder)" if m.empty else ""))


def _unfolded_fn(net, out, part: str, chunk: int = 65536):
    """One image's SDF through ``net.scm``'s module forward (the naive form of ``sdf_fn``)."""
    from hoikit.pipelines.rgbd_recon import SDFContext

    c = out.context
    one = SDFContext([m[:1] for m in c.maps], c.global_feat[:1], c.K[:1], c.hand_rotation[:1], c.hand_center[:1],
                     c.object_center[:1])

    def fn(p):
        with torch.no_grad():
            res = [net.scm(p[i: i + chunk][None].to(c.K.dtype), one, which=part)[0 if part == "hand" else 1][0]
                   for i in range(0, len(p), chunk)]
        return torch.cat(res)

    return fn


def trained(ckpt: str, frames: int, res: int, device: str, dense: bool, band: float = 1.0,
            unfolded: bool = False, refine: str | None = None, chunk: int | None = None) -> None:
    from hoikit.cli.rgbd_recon import check_inputs, load_net, prepare_inputs
    from hoikit.data import HOIDataset
    from hoikit.data.synth.generate import generate
    from hoikit.pipelines.rgbd_recon.evaluate import sdf_bounds

    dev = torch.device(device)
    net, step = load_net(ckpt, device)
    if net.scm is None:
        raise SystemExit(f"{ckpt} has no SDF decoders (use_scm=False): nothing to mesh")
    with tempfile.TemporaryDirectory() as d:
        generate(d, frames, preset="rgbd", seed=1, progress=False, object_seed=1, image_size=128)
        ds = HOIDataset(d)
        samples = [ds[i] for i in range(frames)]
    print(f"trained model {ckpt} (step {step}) on {dev} ({torch.get_num_threads()} thread(s)), held-out frames, "
          f"meshes at {res}^3, band {band:g}")
    head = (f"  {'frame':>5} {'forward s':>10} {'hand c2f s':>11} {'obj c2f s':>10} {'image s':>8} {'c2f evals':>10} "
            f"{'peak MB':>8}")
    if dense:
        head += f" {'dense s':>8} {'speed-up':>9} {'same mesh':>10} {'Chamfer cm2':>12}"
    if unfolded:
        head += f" {'unfolded s':>10} {'speed-up':>9} {'same faces':>10} {'Chamfer cm2':>12}"
    if chunk:
        head += f" {'chunk ' + str(chunk) + ' s':>13} {'speed-up':>9} {'same mesh':>10}"
    if refine:
        head += f" {'refine s':>9} {'start fit s':>11} {'refined image s':>16}"
    print(head)
    for i, smp in enumerate(samples):
        rgb, depth = np.asarray(smp.rgb), np.asarray(smp.depth, np.float32)
        K = check_inputs(rgb, depth, smp.K)
        x, dep, Kc = (t.to(dev) for t in prepare_inputs(rgb, depth, K, net.cfg.image_size))
        args = (x if net.cfg.uses_rgb else None, dep if net.cfg.uses_depth else None, Kc)
        if dev.type == "cuda":
            torch.cuda.reset_peak_memory_stats(dev)
        with torch.no_grad():
            t_fwd = median_seconds(lambda: net(*args), 3)
            out = net(*args)
        b = sdf_bounds(out.hand_vertices[0], out.object_vertices[0], out.joints[0], out.corners[0])
        t_c2f, meshes, n_c2f = {}, {}, 0
        for part in ("hand", "object"):
            fn = net.sdf_fn(out, 0, part)
            t0 = time.perf_counter()
            meshes[part] = marching_cubes_coarse_to_fine(fn, b, res, base=16, band=band, device=dev)
            t_c2f[part] = time.perf_counter() - t0
            n_c2f += meshes[part].n_evaluations
        peak = torch.cuda.max_memory_allocated(dev) / 2**20 if dev.type == "cuda" else _rss_mb()
        row = (f"  {i:5d} {t_fwd:10.3f} {t_c2f['hand']:11.2f} {t_c2f['object']:10.2f} "
               f"{t_fwd + t_c2f['hand'] + t_c2f['object']:8.2f} {n_c2f:10,} {peak:8.0f}")
        if dense:
            t_dense, same, cds = 0.0, True, []
            for part in ("hand", "object"):
                fn = net.sdf_fn(out, 0, part)
                t0 = time.perf_counter()
                md = marching_cubes_dense(fn, b, res, device=dev)
                t_dense += time.perf_counter() - t0
                mc = meshes[part]
                same &= (mc.vertices.shape == md.vertices.shape and np.array_equal(mc.vertices, md.vertices)
                         and np.array_equal(mc.faces, md.faces))
                cds.append(chamfer_cm2(mc.vertices, md.vertices)  # vertex sets, as above
                           if len(mc.faces) and len(md.faces) else float("nan"))
            row += (f" {t_dense:8.2f} {t_dense / (t_c2f['hand'] + t_c2f['object']):8.1f}x {'yes' if same else 'NO':>10} "
                    f"{max(cds):12.2e}")
        if unfolded:
            t_unf, same, cds = 0.0, True, []
            for part in ("hand", "object"):
                t0 = time.perf_counter()
                mu = marching_cubes_coarse_to_fine(_unfolded_fn(net, out, part), b, res, base=16, band=band, device=dev)
                t_unf += time.perf_counter() - t0
                mc = meshes[part]
                same &= mc.faces.shape == mu.faces.shape and np.array_equal(mc.faces, mu.faces)
                cds.append(chamfer_cm2(mc.vertices, mu.vertices) if len(mc.faces) and len(mu.faces) else float("nan"))
            row += (f" {t_unf:10.2f} {t_unf / (t_c2f['hand'] + t_c2f['object']):8.2f}x {'yes' if same else 'NO':>10} "
                    f"{max(cds):12.2e}")
        if chunk:
            t_ch, same = 0.0, True
            for part in ("hand", "object"):
                t0 = time.perf_counter()
                mk = marching_cubes_coarse_to_fine(net.sdf_fn(out, 0, part, chunk=chunk), b, res, base=16, band=band,
                                                   device=dev)
                t_ch += time.perf_counter() - t0
                mc = meshes[part]
                same &= (mc.vertices.shape == mk.vertices.shape and np.array_equal(mc.vertices, mk.vertices)
                         and np.array_equal(mc.faces, mk.faces))
            row += f" {t_ch:13.2f} {t_ch / (t_c2f['hand'] + t_c2f['object']):8.2f}x {'yes' if same else 'NO':>10}"
        if refine:
            import dataclasses

            from hoikit.pipelines.rgbd_recon import reconstructions_from_output, refine_reconstruction
            from hoikit.pipelines.rgbd_recon.refine import resolve_depth_refinement

            cfg = resolve_depth_refinement(refine)
            (gcn,) = reconstructions_from_output(net, out, "gcn")
            t_ref = {}
            start = dataclasses.replace(cfg, steps=0, object_steps=0, object_deform_steps=0)
            for name, c in (("full", cfg), ("start", start)):
                t0 = time.perf_counter()
                refine_reconstruction(gcn, dep[0, 0].cpu(), Kc[0].cpu(), out.uv[0, :21].cpu(), c)
                t_ref[name] = time.perf_counter() - t0
            row += (f" {t_ref['full']:9.2f} {t_ref['start']:11.2f} "
                    f"{t_fwd + t_c2f['hand'] + t_c2f['object'] + t_ref['full']:16.2f}")
        print(row, flush=True)


def train_step(presets: list[str], batch: int, reps: int, device: str) -> None:
    from hoikit.data.synth.generate import generate
    from hoikit.pipelines.rgbd_recon.batch import RGBDDataset, collate, prepare_batch
    from hoikit.pipelines.rgbd_recon import PRESETS
    from hoikit.pipelines.rgbd_recon.model import RGBDReconNet
    from hoikit.pipelines.rgbd_recon.pipeline import compute_losses

    dev = torch.device(device)
    with tempfile.TemporaryDirectory() as d:
        generate(d, batch, preset="rgbd", seed=0, progress=False, image_size=128)
        ds = RGBDDataset(d)
        raw = collate([ds[i] for i in range(batch)])
    print(f"training step (forward, all loss terms, backward) of {batch} frames on {dev} "
          f"({torch.get_num_threads()} thread(s)), median of {reps}")
    print(f"  {'preset':<9} {'size':>5} {'one decoder s':>14} {'both decoders s':>16} {'ratio':>6} {'bf16 s':>7} "
          f"{'fp32 / bf16':>11}")
    for name in presets:
        torch.manual_seed(0)
        cfg = PRESETS[name]["pipeline"]
        net = RGBDReconNet(cfg).to(dev).train()
        g = torch.Generator().manual_seed(0)
        b = prepare_batch(raw, cfg.image_size, cfg.sdf_points, generator=g)
        b = type(b)(**{k: v.to(dev) if isinstance(v, torch.Tensor) else v for k, v in vars(b).items()})
        one_decoder = net.sdf

        def both_decoders(points, out, frozen=False, which="both"):  # the naive form: run both, keep one
            return one_decoder(points, out, frozen=frozen)

        def step(bf16: bool = False):
            net.zero_grad(set_to_none=True)
            with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
                loss = compute_losses(net, b, cfg)[1].total
            loss.backward()

        times = {"one": [], "both": [], "bf16": []}
        forms = {"one": (one_decoder, False), "both": (both_decoders, False), "bf16": (one_decoder, True)}
        for fn, bf16 in forms.values():  # warm-up
            net.sdf = fn
            step(bf16)
        for _ in range(reps):
            for form, (fn, bf16) in forms.items():
                net.sdf = fn
                times[form].append(median_seconds(lambda: step(bf16), 1))
        net.sdf = one_decoder
        t1, t2, t3 = (float(np.median(times[k])) for k in ("one", "both", "bf16"))
        print(f"  {name:<9} {cfg.image_size:5d} {t1:14.3f} {t2:16.3f} {t2 / t1:5.2f}x {t3:7.3f} {t1 / t3:10.2f}x", flush=True)


def shrink_wrap_rays(objects: int, reps: int) -> None:
    from hoikit.data.synth.objects import FAMILIES, make_object
    from hoikit.pipelines.rgbd_recon import graphs as G

    h = G.object_hierarchy()
    d = h.template[-1].double().numpy()
    d = d - d.mean(0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    print(f"shrink-wrap ray casting, {len(d)} rays per object, {torch.get_num_threads()} thread(s), median of {reps}")
    print(f"  {'family':<10} {'faces':>6} {'culled ms':>10} {'all pairs ms':>13} {'ratio':>6} {'max |dt| m':>11}")
    tot = {"c": 0.0, "a": 0.0}
    for fam in FAMILIES:
        tc = ta = 0.0
        worst = 0.0
        for seed in range(objects):
            ob = make_object(fam, seed)
            v, f = np.asarray(ob.vertices, np.float64), np.asarray(ob.faces, np.int64)
            c, tri = 0.5 * (v.min(0) + v.max(0)), v[f]
            tc += median_seconds(lambda: G._ray_hits(c, d, tri), reps)
            ta += median_seconds(lambda: G._ray_hits_all_pairs(c, d, tri), reps)
            worst = max(worst, float(np.nanmax(np.abs(G._ray_hits(c, d, tri)[1] - G._ray_hits_all_pairs(c, d, tri)[1]),
                                                initial=0.0)))
        tot["c"] += tc
        tot["a"] += ta
        print(f"  {fam:<10} {len(f):6d} {1e3 * tc / objects:10.1f} {1e3 * ta / objects:13.1f} {ta / tc:5.1f}x {worst:11.1e}",
              flush=True)
    print(f"  {'all':<10} {'':>6} {1e3 * tot['c'] / (objects * len(FAMILIES)):10.1f} "
          f"{1e3 * tot['a'] / (objects * len(FAMILIES)):13.1f} {tot['a'] / tot['c']:5.1f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--no-network", action="store_true")
    ap.add_argument("--no-meshing", action="store_true", help="skip the dense vs coarse-to-fine comparison on the test SDFs")
    ap.add_argument("--presets", default="cpu-tiny,cpu")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--ckpt", help="also time a trained model (a checkpoint, or 'shipped') on held-out frames")
    ap.add_argument("--frames", type=int, default=3, help="held-out frames for --ckpt (default 3)")
    ap.add_argument("--dense", action="store_true", help="with --ckpt: also mesh densely and compare")
    ap.add_argument("--unfolded", action="store_true",
                    help="with --ckpt: also mesh through the decoders' module forward (the naive form) and compare")
    ap.add_argument("--band", type=float, default=1.0,
                    help="with --ckpt: the coarse-to-fine band, the Lipschitz bound assumed (default 1, the eval's)")
    ap.add_argument("--chunk", type=int, default=None,
                    help="with --ckpt: also mesh both SDFs with sdf_fn's chunk of this many points (e.g. 65536) and compare")
    ap.add_argument("--refine", default=None, help="with --ckpt: also time the depth-consistent refinement of this "
                    "recipe (e.g. depth) and its start fit alone")
    ap.add_argument("--train-step", action="store_true", help="time only the training step (one SDF decoder against both)")
    ap.add_argument("--batch", type=int, default=8, help="frames per training step for --train-step (the cpu preset's 8)")
    ap.add_argument("--shrink-wrap", action="store_true", help="time only the object labels' ray casting")
    ap.add_argument("--objects", type=int, default=3, help="objects per family for --shrink-wrap (default 3)")
    args = ap.parse_args()
    if args.shrink_wrap:
        shrink_wrap_rays(args.objects, args.reps)
        return
    if args.train_step:
        train_step([p for p in args.presets.split(",") if p], args.batch, args.reps, args.device)
        return
    if not args.no_network:  # first, so that the CPU's peak RSS is the network's
        network(args.resolution, [p for p in args.presets.split(",") if p], args.device)
    if args.ckpt:
        trained(args.ckpt, args.frames, args.resolution, args.device, args.dense, args.band, args.unfolded, args.refine,
                args.chunk)
    if not args.no_meshing:
        meshing(args.resolution, args.reps)


if __name__ == "__main__":
    main()
