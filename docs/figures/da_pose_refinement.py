"""What the test-time refinement does: for a few held-out images, the label's skeleton, the peaks of
the heatmaps h'' that the refinement fits, p(0) (no refinement), p(T) under Eq. 6 (the paper's
steepest descent) and under the ``adam`` recipe, each with its mean 2D error in the title.
Draws docs/figures/da_pose_refinement.png.

    .venv/bin/python docs/figures/da_pose_refinement.py --data data/test_paired --num 6 \\
        --ckpt shipped --out docs/figures/da_pose_refinement.png
"""

from __future__ import annotations

import argparse

import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hoikit.cli.da_pose import load_net  # noqa: E402
from hoikit.pipelines.da_pose import REFINEMENTS, infer  # noqa: E402
from hoikit.pipelines.da_pose.evaluate import EvalDataset, _collate  # noqa: E402
from hoikit.report.samples import draw_skeleton  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default="shipped")
    ap.add_argument("--data", required=True)
    ap.add_argument("--num", type=int, default=6)
    ap.add_argument("--out", default="docs/figures/da_pose_refinement.png")
    args = ap.parse_args()
    net, step = load_net(args.ckpt)
    net.eval()
    cfg0 = net.cfg
    ds = EvalDataset(args.data, cfg0.image_size)
    b = _collate([ds[i] for i in range(min(args.num, len(ds)))])
    runs = {}
    for name in ("eq6", "adam"):
        net.cfg = cfg0.replace(**REFINEMENTS[name])
        runs[name] = infer(net, b["rgb"], b["K"])
    p0 = runs["adam"]
    gt = b["joints_2d"].numpy()
    cols = [("label", gt), ("peaks of h'' (the target)", p0.heatmap_joints.numpy()),
            ("p(0), no refinement", project_joints(net, p0.params_init, b["K"])),
            ("p(T), Eq. 6 (T=50, 0.01)", runs["eq6"].joints_2d.numpy()), ("p(T), adam (T=100)", runs["adam"].joints_2d.numpy())]
    n = gt.shape[0]
    fig, axes = plt.subplots(n, len(cols), figsize=(2.2 * len(cols), 2.3 * n))
    img = b["rgb"].permute(0, 2, 3, 1).numpy()
    for i in range(n):
        for c, (title, j) in enumerate(cols):
            ax = axes[i, c]
            ax.imshow(img[i])
            draw_skeleton(ax, j[i])
            err = np.linalg.norm(j[i] - gt[i], axis=-1).mean()
            ax.set_title(title if c == 0 else f"{title}\n{err:.1f} px", fontsize=7)
            ax.set_xlim(0, img.shape[2]); ax.set_ylim(img.shape[1], 0); ax.axis("off")
    fig.suptitle(f"da_pose test-time refinement ({args.ckpt}, step {step}; {args.data}; mean 2D error to the label)", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=80)
    from PIL import Image  # a 256-colour palette: the noisy backgrounds make a full-colour PNG ~4x larger

    Image.open(args.out).convert("RGB").quantize(256).save(args.out, optimize=True)
    print(f"wrote {args.out}")


def project_joints(net, params, K) -> np.ndarray:
    from hoikit.geometry.camera import project

    with torch.no_grad():
        return project(net.hme.decode(params, K, net.cfg.image_size).joints, K).numpy()


if __name__ == "__main__":
    main()
