"""Speed of the da_pose model (Baek et al., CVPR 2020) on the CPU: per-frame inference with and
without the test-time refinement (Eq. 6, T = 50), and training images/s of one joint-phase step, at
the ``cpu`` (128x128) and ``paper`` (256x256) presets with random weights.

    .venv/bin/python benchmarks/bm_da_pose.py [--threads 2] [--repeats 3] [--batch 8] [--presets cpu paper] [--silhouette] [--twin]
        [--refinements eq6 adam] [--device cpu|cuda]

``--refinements eq6 adam`` times the inference under each named refinement recipe
(:data:`hoikit.pipelines.da_pose.REFINEMENTS`: the paper's Eq. 6, T = 50; ours, Adam, T = 100) in
the same run; by default each preset's own recipe. ``--silhouette`` adds, per preset, the training step with the optional silhouette term
(``w_silhouette=1``) rendered at full and at half resolution, against the step without it in the
same run. ``--twin`` adds the step with the optional twin term (``w_twin=1``: one more g_FPE +
g_HME forward, without gradient, of the batch's paired twins x_*), against the same step without
it; the batch cycles hand, HOI, paired, so 2 of 8 samples are paired, about the share in the
``cpu`` preset's balanced batches (4 of 16).

Inference is :func:`hoikit.pipelines.da_pose.infer` on one crop (batch 1, no grad): x -> x' -> x''
-> p(0) -> the refinement -> z. A training step is what the shared trainer does in the joint
phase, minus data loading and logging: the generator's pass and losses (L_Heat, L_Pos, L_Img),
backward and AdamW step, then the discriminators' L_d, backward and step, on a pre-collated batch of
synthetic samples; the presets that paste occluders (``cpu-occlude``, ``cpu-joint``) cut them from
8 generated HOI frames in a temporary folder. Each figure is the median of ``--repeats`` timed calls after one warm-up call.
Baek et al. report 600 ms per frame on a GTX 1080 Ti (GPU); the target is under
60 ms per frame with refinement on an H100 (``--device cuda``; GPU times are read after a CUDA
synchronisation, see ``_timing.py``).
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds  # noqa: E402

from hoikit.pipelines.da_pose import (  # noqa: E402
    PRESETS, REFINEMENTS, DAPosePipeline, RandomHOIDataset, collate, infer,
)
from hoikit.pipelines.da_pose.pipeline import GENERATOR_LOSSES  # noqa: E402
from hoikit.train import StepContext  # noqa: E402
from hoikit.train.data import move_to  # noqa: E402


_OCCLUDERS: dict[int, str] = {}


def _occluder_folder(size: int) -> str:
    """A small HOI folder (8 frames, seed 0) in a temporary directory, for the presets that paste occluders."""
    if size not in _OCCLUDERS:
        import atexit
        import shutil
        import tempfile

        from hoikit.data.synth.generate import generate

        d = tempfile.mkdtemp(prefix="bm_da_pose_occluders_")
        atexit.register(shutil.rmtree, d, True)
        generate(d, 8, preset="hoi", seed=0, progress=False, image_size=size)
        _OCCLUDERS[size] = d
    return _OCCLUDERS[size]


def bench(preset: str, batch: int, repeats: int, device: str = "cpu", train: bool = True,
          **changes) -> tuple[float, float, float, int]:
    """(ms per frame with refinement, without, training images/s (nan without ``train``), parameters
    of the generator side) on ``device``; ``changes`` replace fields of the preset's config."""
    torch.manual_seed(0)
    dev = torch.device(device)
    cfg = PRESETS[preset]["pipeline"].replace(**changes)
    if cfg.occluder_prob > 0 and not cfg.occluder_data:  # the occluder presets cut objects from an HOI folder
        cfg = cfg.replace(occluder_data=_occluder_folder(cfg.image_size))
    pipe = DAPosePipeline(cfg)
    for m in pipe.modules().values():
        m.to(dev)
    data = move_to(collate([RandomHOIDataset(batch, cfg.image_size, seed=0)[i] for i in range(batch)]), dev)
    net = pipe.net.eval()
    x, K = data["rgb"][:1], data["K"][:1]
    with_ref = median_seconds(lambda: infer(net, x, K, refine=True), repeats)
    without = median_seconds(lambda: infer(net, x, K, refine=False), repeats)
    n_par = sum(p.numel() for p in net.parameters())
    if not train:
        return with_ref * 1e3, without * 1e3, float("nan"), n_par

    net.train()
    groups = pipe.optimizers()
    opt = {k: torch.optim.AdamW(v, lr=1e-4) for k, v in groups.items()}
    joint = GENERATOR_LOSSES + ("d",)
    step = [0]

    def train_step() -> None:
        step[0] += 1
        for name in ("generator", "discriminator"):
            ctx = StepContext(step[0], 0, "joint", name, joint, dev)
            losses = pipe.training_step(data, ctx)
            loss = sum(v for k, v in losses.items() if k in joint)
            opt[name].zero_grad(set_to_none=True)
            loss.backward()
            opt[name].step()

    t = median_seconds(train_step, repeats)
    return with_ref * 1e3, without * 1e3, batch / t, n_par


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=8, help="training batch (default 8)")
    ap.add_argument("--presets", nargs="+", default=["cpu", "paper"], choices=sorted(PRESETS))
    ap.add_argument("--silhouette", action="store_true", help="also time training with the silhouette term")
    ap.add_argument("--twin", action="store_true", help="also time training with the twin term (w_twin=1)")
    ap.add_argument("--refinements", nargs="+", default=None, choices=sorted(REFINEMENTS),
                    help="time inference under these refinement recipes (default: each preset's own)")
    ap.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    where = torch.cuda.get_device_name(dev) if dev.type == "cuda" else (platform.processor() or platform.machine())
    print(f"machine: {where}, torch {torch.__version__}, device {dev}, threads {args.threads}, "
          f"median of {args.repeats} after 1 warm-up\n")
    print(f"| preset | input | params (M) | inference ms/frame, refined | refinement steps T | inference ms/frame, no refine | "
          f"refinement share | training images/s (joint step, batch {args.batch}) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name in args.presets:
        ref, noref, ips, n_par = bench(name, args.batch, args.repeats, args.device)
        c = PRESETS[name]["pipeline"]
        print(f"| {name} | {c.image_size}x{c.image_size} | {n_par / 1e6:.1f} | {ref:.0f} | {c.refine_steps} | {noref:.0f} | "
              f"{(ref - noref) / ref:.0%} | {ips:.2f} |", flush=True)
        for r in args.refinements or ():
            ref_r, noref_r, _, _ = bench(name, args.batch, args.repeats, args.device, train=False, **REFINEMENTS[r])
            print(f"|   {name}, refinement {r} | | | {ref_r:.0f} | {REFINEMENTS[r]['refine_steps']} | {noref_r:.0f} | "
                  f"{(ref_r - noref_r) / ref_r:.0%} | |", flush=True)
        if args.silhouette:
            for d in (1, 2):
                _, _, ips_s, _ = bench(name, args.batch, args.repeats, args.device, w_silhouette=1.0,
                                    silhouette_downsample=d)
                print(f"|   {name} + silhouette term at 1/{d} | | | | | | | {ips_s:.2f} ({ips / ips_s:.2f}x the step time) |",
                      flush=True)
        if args.twin:
            _, _, ips_t, _ = bench(name, args.batch, args.repeats, args.device, w_twin=1.0)
            print(f"|   {name} + twin term | | | | | | | {ips_t:.2f} ({ips / ips_t:.2f}x the step time) |", flush=True)


if __name__ == "__main__":
    main()
