"""Does a da_pose checkpoint's articulation carry information? Scale g_HME's articulation entries
(x path) by alpha in [0, 1.25] and score the hands after Procrustes alignment on a dataset folder;
alpha = 0 is the mean pose's fingers on the model's own rotation and shape. Also the correlation
of each of the 45 predicted finger angles with the label (folders with ``hand_pose``).
Draws docs/figures/da_pose_articulation.png and prints a table.

    .venv/bin/python docs/figures/da_pose_articulation.py --data data/test_paired --data data/test_hand --num 100 \\
        --ckpt "no prior (d4c0e04)=OLD_WEIGHTS.pt" --ckpt "estimator, prior=RUN_PRIOR/checkpoints/step_00004000.pt" \\
        --ckpt "estimator, prior + aligned 0.05=RUN_ALIGNED/checkpoints/step_00004000.pt" \\
        --ckpt "shipped (prior + twin)=shipped" --out docs/figures/da_pose_articulation.png

(OLD_WEIGHTS.pt: ``git show d4c0e04:src/hoikit/pipelines/da_pose/shipped/da_pose_cpu.pt > OLD_WEIGHTS.pt``;
RUN_PRIOR / RUN_ALIGNED: the hand-only trainings of docs/experiments.md, 2026-12-24.)
"""

from __future__ import annotations

import argparse

import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hoikit.cli.da_pose import load_net  # noqa: E402
from hoikit.data import HOIDataset, read_manifest  # noqa: E402
from hoikit.metrics import mpjpe  # noqa: E402
from hoikit.pipelines.da_pose.evaluate import EvalDataset, _collate  # noqa: E402

ALPHAS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25)


def articulation_curve(path: str, data: str, num: int) -> dict:
    """``{"alpha": [...], "pa_mm": [...], "corr_median": float | None}`` of one checkpoint."""
    net, _ = load_net(path)
    net.eval()
    S = net.cfg.image_size
    ds = EvalDataset(data, S)
    n = min(num, len(ds))
    P, G, K = [], [], []
    with torch.no_grad():
        for i0 in range(0, n, 20):
            b = _collate([ds[i] for i in range(i0, min(n, i0 + 20))])
            f = net.fpe(b["rgb"])
            P.append(net.hme(f.features, f.heatmaps))
            G.append(b["joints_3d"])
            K.append(b["K"])
    P, G, K = torch.cat(P), torch.cat(G).double().numpy(), torch.cat(K)
    lay = net.hme.layout
    sl = slice(lay.rotation, lay.rotation + lay.articulation)
    pa = []
    for a in ALPHAS:
        p = P.clone()
        p[:, sl] *= a
        with torch.no_grad():
            j = net.hme.decode(p, K, S).joints.double().numpy()
        pa.append(mpjpe(j, G, align="procrustes"))
    corr = None
    if "hand_pose" in set(read_manifest(data).get("fields") or ()):
        raw = HOIDataset(data, fields=["hand_pose"])
        gt = np.stack([raw[i].to_dict()["hand_pose"] for i in range(n)])[:, 3:48]
        with torch.no_grad():
            pr = net.hme.finger_pose(P[:, sl]).double().numpy()
        c = [np.corrcoef(gt[:, k], pr[:, k])[0, 1] for k in range(45) if gt[:, k].std() > 0 and pr[:, k].std() > 0]
        corr = float(np.median(c)) if c else None
    return {"alpha": list(ALPHAS), "pa_mm": pa, "corr_median": corr}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", action="append", required=True, help="dataset folder (repeatable: one panel each)")
    ap.add_argument("--ckpt", action="append", required=True, help="LABEL=CHECKPOINT (repeatable)")
    ap.add_argument("--num", type=int, default=100)
    ap.add_argument("--out", default="docs/figures/da_pose_articulation.png")
    a = ap.parse_args()
    torch.set_num_threads(1)
    fig, axes = plt.subplots(1, len(a.data), figsize=(5.0 * len(a.data), 3.8), squeeze=False)
    for ax, data in zip(axes[0], a.data):
        print(f"\n{data}, first {a.num} samples, x path, Procrustes-aligned error (mm):\n")
        print("| checkpoint | " + " | ".join(f"alpha {x:g}" for x in ALPHAS) + " | finger-angle correlation, median |")
        print("|---" * (len(ALPHAS) + 2) + "|")
        for spec in a.ckpt:
            label, path = spec.split("=", 1)
            r = articulation_curve(path, data, a.num)
            ax.plot(r["alpha"], r["pa_mm"], marker="o", label=label)
            corr = "n/a" if r["corr_median"] is None else f"{r['corr_median']:.2f}"
            print(f"| {label} | " + " | ".join(f"{x:.1f}" for x in r["pa_mm"]) + f" | {corr} |")
        ax.set_xlabel("articulation scale alpha (0: mean-pose fingers, 1: as predicted)")
        ax.set_ylabel("Procrustes-aligned joint error (mm)")
        ax.set_title(f"x path, first {a.num} samples of {data.rstrip('/').split('/')[-1]}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)
    print("wrote", a.out)


if __name__ == "__main__":
    main()
