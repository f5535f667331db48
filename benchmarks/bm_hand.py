"""HandModel forward speed on the CPU against smplx's MANO layer, in the same run.

    .venv/bin/python benchmarks/bm_hand.py [--threads 2] [--repeats 30]

Both models load one pickle in the official MANO schema with random contents (hoikit's test
fixture; no MANO data involved), so they do the same work: shape and pose blend shapes (135
pose correctives), 16-joint kinematics and LBS. hoikit's built-in model (no pose correctives) is
timed too. Prints a markdown table: median milliseconds per call and hoikit/smplx ratios.
"""

from __future__ import annotations

import argparse
import pickle
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "hand"))
from mano_fixture import make_mano_dict  # noqa: E402

from hoikit.hand import HandModel  # noqa: E402


def timeit_interleaved(fns: list, repeats: int) -> list[float]:
    """Median milliseconds of each function, calls interleaved so machine noise hits all alike."""
    for f in fns:
        for _ in range(3):
            f()
    ts = [[] for _ in fns]
    for _ in range(repeats):
        for i, f in enumerate(fns):
            t0 = time.perf_counter()
            f()
            ts[i].append(time.perf_counter() - t0)
    return [statistics.median(t) * 1000.0 for t in ts]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    import smplx

    tmp = Path(tempfile.mkdtemp())
    pkl = tmp / "MANO_RIGHT.pkl"
    with open(pkl, "wb") as fh:
        pickle.dump(make_mano_dict(seed=0), fh, protocol=2)
    ref = smplx.MANO(str(pkl), is_rhand=True, use_pca=False, flat_hand_mean=True)
    ours_mano = HandModel(model=pkl)
    ours_builtin = HandModel()

    # Same numbers from both implementations of the same file.
    g = torch.Generator().manual_seed(0)
    pose = 0.5 * torch.randn(4, 48, generator=g)
    betas = torch.randn(4, 10, generator=g)
    with torch.no_grad():
        a = ours_mano(pose, betas).vertices
        b = ref(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=betas).vertices
    diff = (a - b).abs().max().item()

    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, threads {args.threads}")
    print(f"max |hoikit - smplx| vertex difference on the same file: {diff:.2e} m\n")
    print("| batch | mode | smplx MANO ms | hoikit (MANO file) ms | ratio | hoikit built-in ms | ratio |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for B in args.batches:
        pose = 0.5 * torch.randn(B, 48, generator=g)
        betas = torch.randn(B, 10, generator=g)
        for mode in ("no_grad", "grad"):
            def run_ref():
                if mode == "no_grad":
                    with torch.no_grad():
                        ref(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=betas)
                else:
                    p = pose.clone().requires_grad_(True)
                    ref(global_orient=p[:, :3], hand_pose=p[:, 3:], betas=betas).vertices.sum().backward()

            def run(model):
                def f():
                    if mode == "no_grad":
                        with torch.no_grad():
                            model(pose, betas)
                    else:
                        p = pose.clone().requires_grad_(True)
                        model(p, betas).vertices.sum().backward()
                return f

            t_ref, t_mano, t_bi = timeit_interleaved([run_ref, run(ours_mano), run(ours_builtin)], args.repeats)
            label = "forward" if mode == "no_grad" else "forward + backward"
            print(f"| {B} | {label} | {t_ref:.2f} | {t_mano:.2f} | {t_mano / t_ref:.2f} | {t_bi:.2f} | {t_bi / t_ref:.2f} |")


if __name__ == "__main__":
    main()
