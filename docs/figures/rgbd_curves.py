"""Learning curves of ``rgbd_recon`` recipes: held-out error against frames seen and against the
training's wall-clock time. Draws docs/figures/rgbd_curves.png.

The sparse and GCN-vertex panels read the in-training evaluations of a run (``kind: eval`` records
of its ``log.jsonl``, written every ``eval_every`` steps on ``pipeline.eval_data``); the Chamfer
panels read ``hoikit eval rgbd-recon --mesher gcn --out`` folders of the run's checkpoints on the
same frames. Each ``--run`` is ``LABEL=LOG[:EVAL_GLOB]``; each ``--reference`` is
``LABEL=EVAL_DIR``, a ``hoikit eval rgbd-recon`` folder drawn as a level line (e.g. an earlier
model on the same frames)::

    .venv/bin/python docs/figures/rgbd_curves.py \\
        --run "cpu preset, 20,000 frames=rgbd/c20k/log.jsonl:rgbd/eval/c20k_*_val_gcn" \\
        --reference "1,200-frame model=rgbd/eval/shipped6000_val_gcn" --out docs/figures/rgbd_curves.png
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

#: (source, key, axis label, (target, halfway mark) or None): "log" keys are in-training metrics,
#: "eval" keys are the ``hoikit eval rgbd-recon`` table's (GCN meshes). The targets are those set
#: for the ``cpu`` recipe on held-out frames; the halfway marks halve the 1,200-frame model's errors.
PANELS = (
    ("log", "hand_joint_err_rr_cm", "Eh, wrist-aligned joints (cm)", (1.2, 1.2)),
    ("log", "object_center_err_cm", "object centre, camera frame (cm)", None),
    ("log", "joints2d_err_px", "2D joints at 128 x 128 (px)", None),
    ("eval", "cd_hand_cm2", "CDh, GCN meshes (cm²)", (1.0, 1.6)),
    ("eval", "cd_object_cm2", "CDo, GCN meshes (cm²)", (3.0, 5.5)),
    ("log", "hand_vertex_err_cm", "hand vertices, GCN (cm)", None),
)
#: in-training keys and the ``hoikit eval rgbd-recon`` key of the same quantity (the hand_root frame
#: centres both sides on their wrists: Eh there is the wrist-aligned joint error)
SAME_AS_EVAL = {"hand_joint_err_rr_cm": "hand_joint_error_cm"}


def _log(path: str) -> tuple[dict[int, float], int, dict[int, dict]]:
    """``({step: seconds}, batch size, {step: in-training eval metrics})`` of a training log."""
    recs = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    train = [r for r in recs if r.get("kind") == "train" and "time_s" in r]
    times, offset, last = {0: 0.0}, 0.0, 0.0
    for r in train:  # a run continued with --resume last restarts its clock: add the segments up
        t = float(r["time_s"])
        if t < last:
            offset += last
        last = t
        times[int(r["step"])] = offset + t
    batch = next((round(r["samples_per_s"] * r["step_s"]) for r in train if r.get("samples_per_s") and r.get("step_s")), 0)
    evals = {int(r["step"]): r["metrics"] for r in recs if r.get("kind") == "eval"}
    return times, batch, evals


def _eval_dir(d: str) -> tuple[int | None, dict]:
    doc = json.loads((Path(d) / "metrics.json").read_text())
    gcn = doc.get("gcn", doc.get("metrics", {}).get("gcn", {}))
    return doc.get("step"), gcn


def _clock(times: dict[int, float], step: int) -> float:
    k = min(times, key=lambda s: abs(s - step))
    return times[k] / 60


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", required=True, help="LABEL=LOG[:EVAL_GLOB]")
    ap.add_argument("--reference", action="append", default=[], help="LABEL=EVAL_DIR, drawn as a level line")
    ap.add_argument("--title", default="held-out validation frames (unseen object pool)")
    ap.add_argument("--out", default="docs/figures/rgbd_curves.png")
    args = ap.parse_args()
    fig, axes = plt.subplots(2, len(PANELS), figsize=(3.3 * len(PANELS), 6.6))
    for spec in args.run:
        label, rest = spec.split("=", 1)
        log, _, pattern = rest.partition(":")
        times, batch, evals = _log(log)
        evs = sorted((s, m) for s, m in (_eval_dir(d) for d in glob.glob(pattern)) if s is not None) if pattern else []
        for col, (src, key, name, _) in enumerate(PANELS):
            pts = ([(s, m[key]) for s, m in sorted(evals.items()) if key in m] if src == "log"
                   else [(s, m[key]) for s, m in evs if key in m])
            if not pts:
                continue
            steps, vals = zip(*pts)
            axes[0, col].plot([s * batch / 1000 for s in steps], vals, "o-", ms=3, label=label)
            axes[1, col].plot([_clock(times, s) for s in steps], vals, "o-", ms=3, label=label)
    for spec in args.reference:
        label, d = spec.split("=", 1)
        _, gcn = _eval_dir(d)
        for col, (src, key, _, _) in enumerate(PANELS):
            v = gcn.get(key if src == "eval" else SAME_AS_EVAL.get(key, ""))
            if v is not None:
                for row in (0, 1):
                    axes[row, col].axhline(v, ls="--", color="gray", lw=1, label=label)
    for col, (_, _, name, target) in enumerate(PANELS):
        for row, xl in ((0, "training frames seen (thousands)"), (1, "training wall-clock (min, 2 CPU cores)")):
            ax = axes[row, col]
            if target is not None:
                ax.axhline(target[0], ls=":", color="green", lw=1, label="target")
                if target[1] != target[0]:
                    ax.axhline(target[1], ls="-.", color="orange", lw=1, label="halfway mark")
            ax.set_xlabel(xl, fontsize=8)
            ax.set_ylabel(name, fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(args.title)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
