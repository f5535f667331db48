"""PCK curve figures (in the style of Fig. 4 of Baek et al., CVPR 2020)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .mesh_figure import save_figure

__all__ = ["pck_figure"]


def pck_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path, title: str = "",
               unit: str = "mm") -> Path:
    """Plot PCK curves (fraction of joints within a threshold) with their AUC in the legend.

    Args:
        curves: name -> (thresholds (T,), pck (T,)).
        path: PNG path (written atomically).
        title: figure title.
        unit: threshold unit for the x label.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 4.0))
    for name, (t, p) in curves.items():
        t, p = np.asarray(t, float), np.asarray(p, float)
        a = float(np.trapezoid(p, t) / (t[-1] - t[0])) if len(t) > 1 else float("nan")
        ax.plot(t, p, lw=2, label=f"{name} (AUC={a:.3f})")
    ax.set_xlabel(f"error threshold ({unit})")
    ax.set_ylabel("3D PCK" if unit == "mm" else "PCK")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if title:
        ax.set_title(title)
    return save_figure(fig, path, dpi=100)
