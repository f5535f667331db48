"""Learning curves of ``da_pose`` recipes: held-out error against images seen and against the
training's wall-clock time, from ``hoikit eval da-pose`` runs on a run's checkpoints.
Draws docs/figures/da_pose_curves.png.

Each ``--run`` is ``LABEL=LOG:EVAL_GLOB[:PATH]``: the run's ``log.jsonl`` (images seen per step
and wall-clock time; ``LOG_A+LOG_B`` for a run branched from another), a glob of the ``hoikit
eval da-pose --out`` folders of its checkpoints on one validation set (``GLOB_A+GLOB_B`` for
several), and the prediction path to plot (``init_refined``, ``init_mesh``, ``refined``; default
``init_refined``)::

    .venv/bin/python docs/figures/da_pose_curves.py \\
        --run "hourglass estimator (cpu preset), hand-only val=da/hg_hand/log.jsonl:da/eval/hg*_val_hand" \\
        --run "hourglass estimator (cpu preset), HOI val=da/hg_hand/log.jsonl:da/eval/hg*_val_paired" \\
        --reference "CPM model of 2026-12-24, HOI val=da/eval/cpm_val_paired:init_refined" --out docs/figures/da_pose_curves.png
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

#: (metrics key, axis label, the issue's target) of the three panels.
PANELS = (("mpjpe_root_mm", "root-relative error (mm)", 20.0), ("mpjpe_pa_mm", "Procrustes-aligned error (mm)", 10.0),
          ("err2d_px", "2D error at 128 x 128 (px)", 4.0))


def _log(paths: str) -> tuple[dict[int, float], dict[int, float]]:
    """``({step: wall-clock seconds}, {step: images seen})`` of a training log, or of ``+``-joined
    logs of runs each branched from the one before (``--resume ... --branch``): a later log's clock
    and images continue from the earlier one's at its first step, at its own batch size."""
    times, images = {0: 0.0}, {0: 0.0}
    for path in paths.split("+"):
        every = [json.loads(line) for line in Path(path).read_text().splitlines()]
        recs = [r for r in every if r.get("kind") == "train" and "time_s" in r]
        if not recs:
            continue
        batch = next((round(r["samples_per_s"] * r["step_s"]) for r in recs if r.get("samples_per_s") and r.get("step_s")), 0)
        start = next((int(r["step"]) for r in every if r.get("kind") == "start"), 0)  # the step a branch starts at
        base = max(k for k in times if k <= start)
        t0, i0 = times[base], images[base]
        for r in recs:
            st = int(r["step"])
            times[st], images[st] = t0 + float(r["time_s"]), i0 + (st - base) * batch
    return times, images


def _points(eval_glob: str, path: str) -> list[tuple[int, dict]]:
    out = []
    for d in sorted(glob.glob(eval_glob)):
        f = Path(d) / "metrics.json"
        if f.is_file():
            doc = json.loads(f.read_text())
            out.append((int(doc["step"]), doc["metrics"][path]))
    return sorted(out, key=lambda t: t[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", required=True, help="LABEL=LOG:EVAL_GLOB[:PATH]")
    ap.add_argument("--reference", action="append", default=[], help="LABEL=EVAL_DIR[:PATH], drawn as a level line")
    ap.add_argument("--title", default="held-out validation images")
    ap.add_argument("--out", default="docs/figures/da_pose_curves.png")
    args = ap.parse_args()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for spec in args.run:
        label, rest = spec.split("=", 1)
        parts = rest.split(":")
        log, pattern, path = parts[0], parts[1], parts[2] if len(parts) > 2 else "init_refined"
        times, images = _log(log)
        pts = []
        for pat in pattern.split("+"):
            pts += _points(pat, path)
        if not pts:
            raise SystemExit(f"--run {spec}: no metrics.json under {pattern}")
        pts.sort(key=lambda t: t[0])
        steps = [s for s, _ in pts]
        near = lambda d, s: d[min(d, key=lambda k: abs(k - s))]  # noqa: E731
        for col, (key, name, target) in enumerate(PANELS):
            ys = [m[key] for _, m in pts]
            axes[0, col].plot([near(images, s) / 1000 for s in steps], ys, "o-", label=label)
            axes[1, col].plot([near(times, s) / 3600 for s in steps], ys, "o-", label=label)
    for spec in args.reference:
        label, rest = spec.split("=", 1)
        d, _, path = rest.partition(":")
        m = json.loads((Path(d) / "metrics.json").read_text())["metrics"][path or "refined"]
        for col, (key, _, _) in enumerate(PANELS):
            for row in (0, 1):
                axes[row, col].axhline(m[key], ls="--", color="gray", lw=1)
                axes[row, col].text(axes[row, col].get_xlim()[0], m[key], f" {label}", va="bottom", fontsize=7,
                                    color="gray")
    for col, (key, name, target) in enumerate(PANELS):
        for row, xl in ((0, "images seen (thousands)"), (1, "training wall-clock (hours, 2 CPU cores)")):
            ax = axes[row, col]
            ax.axhline(target, ls=":", color="green", lw=1)
            ax.set_xlabel(xl)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
    axes[0, 0].plot([], [], ls=":", color="green", label="target (hand-only images)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(args.title)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
