"""What ``TrainConfig.deterministic`` (torch's deterministic kernels) costs and buys on the CPU.

    .venv/bin/python benchmarks/bm_deterministic.py [--pipelines da-pose rgbd-recon sparse-view]
                                                   [--steps 40] [--check-steps 12]

For each pipeline's ``cpu-tiny`` preset, on tiny generated data (64x64, in a temporary folder) and
with torch's default intra-op threads:

1. Exactness: two straight runs of ``--check-steps`` steps with ``deterministic`` off, and two with
   it on; how many of the final weight tensors differ between the two runs, and by how much.
2. Cost: one trainer runs ``--steps`` steps with the deterministic kernels switched on and off
   step by step (A B B A ...), so both modes see the same machine noise; the table gives the median
   step time of each and the median of the paired ratios (deterministic / default).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

from hoikit.data.synth.generate import generate
from hoikit.train import Trainer, get_pipeline, resolve_config

TINY = dict(image_size=64, sdf_inside=40, sdf_outside=40, sdf_uniform=40, num_objects=4)


def make_data(root: Path) -> dict[str, dict[str, str]]:
    """The tiny datasets and each pipeline's overrides that point at them."""
    for preset, num, extra in (("hand-only", 8, {}), ("hoi", 8, {}), ("paired", 8, {}), ("rgbd", 8, {}),
                               ("multiview", 2, {"num_views": 3, "content": "hand"})):
        generate(root / preset, num, preset=preset, progress=False, **{**TINY, **extra})
    return {
        "da-pose": {"pipeline.train_data": f"hand={root / 'hand-only'},hoi={root / 'hoi'},paired={root / 'paired'}"},
        "rgbd-recon": {"pipeline.train_data": str(root / "rgbd")},
        "sparse-view": {"pipeline.train_data": str(root / "multiview"), "pipeline.eval_views": "1",
                        "pipeline.image_size": "0"},
    }


def trainer(name: str, sets: dict, steps: int, out: Path, deterministic: bool) -> Trainer:
    e = get_pipeline(name)
    cfg = resolve_config(e.name, "cpu-tiny", {**sets, "steps": str(steps), "out_dir": str(out), "progress": "false",
                                              "tensorboard": "false", "eval_every": "0",
                                              "deterministic": str(deterministic).lower()})
    return Trainer(cfg, e.factory, name=e.name)


def weights(tr: Trainer) -> dict[str, torch.Tensor]:
    return {f"{k}.{n}": v.detach().clone() for k, m in tr.modules.items() for n, v in m.state_dict().items()}


def exactness(name: str, sets: dict, steps: int, tmp: Path, deterministic: bool) -> tuple[int, int, float]:
    runs = []
    for i in range(2):
        tr = trainer(name, sets, steps, tmp / f"{name}-{int(deterministic)}-{i}", deterministic)
        tr.fit()
        runs.append(weights(tr))
    a, b = runs
    diff = [k for k in a if not torch.equal(a[k], b[k])]
    mx = max((float((a[k].double() - b[k].double()).abs().max()) for k in diff), default=0.0)
    return len(diff), len(a), mx


def cost(name: str, sets: dict, steps: int, tmp: Path) -> tuple[float, float, float]:
    tr = trainer(name, sets, steps + 1, tmp / f"{name}-cost", False)
    tr._start()
    tr._train_step()  # warm-up
    times: dict[bool, list[float]] = {False: [], True: []}
    before = torch.are_deterministic_algorithms_enabled()
    try:
        for i in range(steps):
            det = bool(i % 2) ^ bool((i // 2) % 2)  # A B B A
            torch.use_deterministic_algorithms(det, warn_only=True)
            t0 = time.perf_counter()
            tr._train_step()
            times[det].append(time.perf_counter() - t0)
    finally:
        torch.use_deterministic_algorithms(before)
        tr.close()
    pairs = [b / a for a, b in zip(times[False], times[True])]
    return statistics.median(times[False]), statistics.median(times[True]), statistics.median(pairs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pipelines", nargs="+", default=["da-pose", "rgbd-recon", "sparse-view"])
    ap.add_argument("--steps", type=int, default=40, help="timed steps (half in each mode)")
    ap.add_argument("--check-steps", type=int, default=12, help="steps of each exactness run")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} intra-op threads")
    print("| pipeline | default: tensors differing between 2 runs (max) | deterministic: differing | "
          "step, default | step, deterministic | paired ratio |")
    print("|---|---|---|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        overrides = make_data(tmp / "data")
        for name in args.pipelines:
            e0 = exactness(name, overrides[name], args.check_steps, tmp, False)
            e1 = exactness(name, overrides[name], args.check_steps, tmp, True)
            t0, t1, r = cost(name, overrides[name], args.steps, tmp)
            print(f"| {name} | {e0[0]}/{e0[1]} ({e0[2]:.1e}) | {e1[0]}/{e1[1]} ({e1[2]:.1e}) | {t0 * 1e3:.0f} ms | "
                  f"{t1 * 1e3:.0f} ms | {r:.3f}x |", flush=True)


if __name__ == "__main__":
    main()
