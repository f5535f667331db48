"""Draw the x-path meshes (g_HME on g_FPE(x)) of da_pose checkpoints beside the ground-truth hand,
seen from the crop's camera, for the first samples of a dataset folder: docs/figures/da_pose_meshes.png.

    .venv/bin/python docs/figures/da_pose_meshes.py --data data/test_paired \
        --ckpt "no prior (the weights of d4c0e04)=OLD_WEIGHTS.pt" \
        --ckpt "estimator with the prior=runs/da/prior_a/checkpoints/step_00004000.pt" \
        --ckpt "shipped (prior + twin)=shipped" --out docs/figures/da_pose_meshes.png

(OLD_WEIGHTS.pt: ``git show d4c0e04:src/hoikit/pipelines/da_pose/shipped/da_pose_cpu.pt > OLD_WEIGHTS.pt``.)
"""

from __future__ import annotations

import argparse

import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from hoikit.cli.da_pose import load_net  # noqa: E402
from hoikit.data import HOIDataset  # noqa: E402
from hoikit.pipelines.da_pose.evaluate import EvalDataset, _collate, parameter_spread  # noqa: E402


def _draw(ax, verts: np.ndarray, faces: np.ndarray, title: str) -> None:
    v = verts - verts.mean(0)
    ax.add_collection3d(Poly3DCollection(v[faces], facecolor=(0.85, 0.62, 0.5), edgecolor=(0.3, 0.2, 0.2, 0.15),
                                         linewidth=0.1))
    for set_lim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        set_lim(-0.1, 0.1)
    ax.view_init(-90, -90)  # looking down the camera's +z, image x right and y down
    ax.set_title(title, fontsize=8)
    ax.axis("off")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--ckpt", action="append", required=True, help="LABEL=CHECKPOINT (repeatable)")
    ap.add_argument("--num", type=int, default=4)
    ap.add_argument("--out", default="docs/figures/da_pose_meshes.png")
    a = ap.parse_args()
    models = [c.split("=", 1) for c in a.ckpt]
    raw = HOIDataset(a.data)
    n = min(a.num, len(raw))
    rows = 2 + len(models)
    fig = plt.figure(figsize=(2.6 * n, 2.5 * rows))
    for label, path in models:
        net, _ = load_net(path)
        net.eval()
        S = net.cfg.image_size
        b = _collate([EvalDataset(a.data, S)[i] for i in range(n)])
        with torch.no_grad():
            fpe = net.fpe(b["rgb"])
            p = net.hme(fpe.features, fpe.heatmaps)
            m = net.hme.decode(p, b["K"], S)
        faces = net.hme.hand.faces.numpy()
        spread = parameter_spread(p.double().numpy(), net.hme.layout)
        r = 2 + models.index([label, path])
        for c in range(n):
            _draw(fig.add_subplot(rows, n, r * n + c + 1, projection="3d"), m.vertices[c].double().numpy(), faces,
                  f"{label}" + (f"\nart. {spread['param_articulation_ms']:.2f}, shape {spread['param_shape_ms']:.1f}"
                                if c == 0 else ""))
    for c in range(n):
        s = raw[c]
        ax = fig.add_subplot(rows, n, c + 1)
        ax.imshow(np.asarray(s.rgb))
        ax.set_title(f"input {c}", fontsize=8)
        ax.axis("off")
        _draw(fig.add_subplot(rows, n, n + c + 1, projection="3d"), np.asarray(s.hand_vertices), faces,
              "ground truth")
    fig.tight_layout()
    fig.savefig(a.out, dpi=60)
    print(a.out)


if __name__ == "__main__":
    main()
