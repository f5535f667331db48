"""Draw rgbd_recon's GCN hand and the same hand after the depth-consistent refinement beside the
ground truth, from the camera and from the side, for the first frames of a dataset folder:
docs/figures/rgbd_refine.png.

    .venv/bin/python docs/figures/rgbd_refine.py --data data/rgbd_val --num 4 --out docs/figures/rgbd_refine.png

Each mesh is drawn in its own wrist-centred frame (the frame the hand Chamfer distance and Eh are
scored in); the ground-truth hand is the grey wireframe, the titles give each hand's CDh (cm^2).
"""

from __future__ import annotations

import argparse

import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from hoikit.data import HOIDataset  # noqa: E402
from hoikit.pipelines.rgbd_recon import (  # noqa: E402
    check_inputs, ground_truth_from_sample, load_net, prepare_inputs, reconstructions_from_output, refine_reconstruction,
    resolve_depth_refinement, sample_metrics,
)


def _draw(ax, rec, gt, title: str, side: bool) -> None:
    v = rec.hand_vertices - rec.joints[0]
    g = gt.hand_vertices - gt.joints[0]
    ax.add_collection3d(Poly3DCollection(v[rec.hand_faces], facecolor=(0.85, 0.62, 0.5), edgecolor=(0.3, 0.2, 0.2, 0.12),
                                         linewidth=0.1, alpha=0.9))
    e = np.concatenate([gt.hand_faces[:, [0, 1]], gt.hand_faces[:, [1, 2]]])
    ax.add_collection3d(Line3DCollection(g[e], colors=(0.2, 0.2, 0.25, 0.25), linewidths=0.3))
    c = 0.5 * (g.min(0) + g.max(0))
    for i, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        set_lim(c[i] - 0.1, c[i] + 0.1)
    if side:
        ax.view_init(0, 0)  # from the camera's +x: depth runs left-right
    else:
        ax.view_init(-90, -90)  # down the camera's +z, image x right and y down
    ax.set_title(title, fontsize=8)
    ax.axis("off")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--ckpt", default="shipped")
    ap.add_argument("--refine", default="depth")
    ap.add_argument("--num", type=int, default=4)
    ap.add_argument("--first", type=int, default=0, help="index of the first frame drawn")
    ap.add_argument("--out", default="docs/figures/rgbd_refine.png")
    a = ap.parse_args()
    net, _ = load_net(a.ckpt)
    cfg = resolve_depth_refinement(a.refine)
    ds = HOIDataset(a.data)
    idx = list(range(a.first, min(a.first + a.num, len(ds))))
    fig = plt.figure(figsize=(12.5, 2.6 * len(idx)))
    for r, i in enumerate(idx):
        s = ds[i]
        depth = np.asarray(s.depth, np.float32)
        x, d, K = prepare_inputs(s.rgb, depth, check_inputs(s.rgb, depth, s.K), net.cfg.image_size)
        with torch.no_grad():
            out = net(x, d, K)
        (gcn,) = reconstructions_from_output(net, out, "gcn")
        ref, _ = refine_reconstruction(gcn, d[0, 0], K[0], out.uv[0, :21], cfg)
        gt = ground_truth_from_sample(s)
        cd = {k: sample_metrics(rec, gt, n_samples=5000, contact=False)["cd_hand_cm2"] for k, rec in
              (("net", gcn), ("ref", ref))}
        ax = fig.add_subplot(len(idx), 5, 5 * r + 1)
        ax.imshow(s.rgb)
        ax.set_title(f"{a.data.rstrip('/').split('/')[-1]} frame {i}", fontsize=8)
        ax.axis("off")
        for c, (rec, label, side) in enumerate(((gcn, "network", False), (gcn, "network, side", True),
                                                (ref, "refined", False), (ref, "refined, side", True))):
            key = "net" if rec is gcn else "ref"
            _draw(fig.add_subplot(len(idx), 5, 5 * r + 2 + c, projection="3d"), rec, gt,
                  f"{label}: CDh {cd[key]:.2f}", side)
    fig.tight_layout()
    fig.savefig(a.out, dpi=72)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
