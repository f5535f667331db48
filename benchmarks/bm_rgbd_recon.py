"""Speed of seed 001's test-time meshing and network (pipelines/rgbd_recon) on the CPU (and a GPU).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bm_rgbd_recon.py [--resolution 128] [--no-network]

Meshing: marching cubes of an SDF on all ``resolution^3`` grid points (:func:`marching_cubes_dense`)
against the coarse-to-fine extraction that evaluates only cells near the surface
(:func:`marching_cubes_coarse_to_fine`), on

* ``mlp``: an SDF MLP with random weights (4 x 256 softplus layers, geometric initialisation of
  Atzmon & Lipman 2020 plus noise: a random blob) in the cube [-1, 1]^3, the normalised frame of the
  seed's SDF decoders;
* ``hand``: an analytic hand-sized SDF (palm and five finger capsules, 1-Lipschitz) in a 24 cm cube,
  the scale of a hand-object pair;

with the time, the SDF evaluations, their ratio, and the Chamfer distance (cm^2, metres as given)
between the two meshes (the claim: < 1e-4 cm^2, and >= 10x faster).

Network (``--no-network`` skips it): the rgbd_recon model's forward time per image and peak memory
per preset (peak memory: CUDA max allocated on a GPU; on the CPU the process's peak resident set
size, which includes Python and the libraries, so run it first), and the coarse-to-fine meshing of its own SDF decoders (random weights: the surface
may be missing or odd; the time per evaluated point is what matters), with the dense cost
extrapolated from the decoder's measured throughput.
"""

from __future__ import annotations

import argparse
import resource
import sys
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
        cd = chamfer_cm2((c.vertices, c.faces), (d.vertices, d.faces))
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
    from hoikit.pipelines.rgbd_recon.config import CONFIG_PRESETS
    from hoikit.pipelines.rgbd_recon.evaluate import sdf_bounds
    from hoikit.pipelines.rgbd_recon.flops import count_parameters
    from hoikit.pipelines.rgbd_recon.model import RGBDReconNet

    dev = torch.device(device)
    print(f"network per image on {dev} ({torch.get_num_threads()} thread(s)); meshing the model's own decoders at {res}^3")
    print(f"  {'preset':<9} {'size':>5} {'params M':>9} {'forward s':>10} {'peak MB':>8} {'SDF pts/s':>11} "
          f"{'c2f evals':>10} {'c2f s':>7} {'dense s (extrap.)':>18}")
    for name in presets:
        torch.manual_seed(0)
        cfg = CONFIG_PRESETS[name]()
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--no-network", action="store_true")
    ap.add_argument("--presets", default="cpu-tiny,cpu")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()
    if not args.no_network:  # first, so that the CPU's peak RSS is the network's
        network(args.resolution, [p for p in args.presets.split(",") if p], args.device)
    meshing(args.resolution, args.reps)


if __name__ == "__main__":
    main()
