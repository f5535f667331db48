"""Speed of the HALO-style kinematics and of keypoint fitting on the CPU.

    .venv/bin/python benchmarks/bm_kinematics.py [--threads 2]

Rows: joints_to_params (analytic inverse; with its Levenberg-Marquardt refinement) and
forward_kinematics at batch 1024; a 2D fit of one hand (Levenberg-Marquardt, 6 hypotheses;
Adam for comparison) as steps per second and wall time, with the reprojection error reached.
"""

from __future__ import annotations

import argparse
import time

import torch
from _timing import median_seconds as med

from hoikit.geometry import project
from hoikit.hand import KeypointFitConfig, HandModel, fit_to_keypoints, forward_kinematics, joints_to_params
from hoikit.hand.limits import joint_limits, local_to_pose


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    hand = HandModel()
    g = torch.Generator().manual_seed(0)
    lim = joint_limits()
    u = 0.1 + 0.8 * torch.rand(1024, 15, 3, generator=g)
    pose = local_to_pose(lim[..., 0] + u * (lim[..., 1] - lim[..., 0]), hand.joint_frames, torch.randn(1024, 3, generator=g))
    J = hand(pose).joints.detach()
    th, L = joints_to_params(J, refine_steps=0)
    print(f"torch {torch.__version__}, threads {args.threads}\n")
    print("| operation | batch | ms |")
    print("|---|---:|---:|")
    print(f"| joints_to_params, analytic | 1024 | {1000 * med(lambda: joints_to_params(J, refine_steps=0), 10):.1f} |")
    print(f"| joints_to_params + 15 LM steps | 1024 | {1000 * med(lambda: joints_to_params(J), 3):.0f} |")
    print(f"| forward_kinematics | 1024 | {1000 * med(lambda: forward_kinematics(th, L), 10):.1f} |")
    print(f"| joints_to_params (analytic) + forward_kinematics | 1024 | {1000 * med(lambda: forward_kinematics(*joints_to_params(J, refine_steps=0)), 10):.1f} |")
    th_r, L_r = joints_to_params(J)
    err = (forward_kinematics(th_r, L_r).joints - J).norm(dim=-1) * 1000
    print(f"\nrepresentation error of the built-in hand (1024 poses inside its limits): mean {err.mean():.2f} mm, "
          f"95th percentile of the per-hand mean {err.mean(1).quantile(0.95):.2f} mm, max {err.max():.1f} mm")
    K = torch.tensor([[[600.0, 0.0, 128.0], [0.0, 600.0, 128.0], [0.0, 0.0, 1.0]]])
    gt = hand(pose[:1], trans=torch.tensor([[0.0, 0.0, 0.5]])).joints.detach()
    uv = project(gt, K)
    print("\n| 2D fit of one hand | steps | wall s | steps/s | mean reprojection error px |")
    print("|---|---:|---:|---:|---:|")
    for name, cfg in (("Levenberg-Marquardt, 6 hypotheses (default)", KeypointFitConfig()),
                      ("Adam, 6 hypotheses", KeypointFitConfig(optimizer="adam", steps=500))):
        t0 = time.perf_counter()
        fit = fit_to_keypoints(hand, keypoints_2d=uv, K=K, config=cfg)
        dt = time.perf_counter() - t0
        print(f"| {name} | {cfg.steps} | {dt:.2f} | {cfg.steps / dt:.1f} | {fit.joint_error.mean():.3f} |")


if __name__ == "__main__":
    main()
