"""Ablation figures: each variant's paired difference to a base model, with its interval."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .mesh_figure import save_figure

__all__ = ["ablation_figure"]


def ablation_figure(table, path: str | Path, title: str = "", columns: int = 4) -> Path:
    """Draw an :class:`~hoikit.metrics.AblationTable` as a forest plot: one panel per score, one
    row per variant, the mean difference ``variant - base`` as a dot and its interval as a bar
    (dark where the interval excludes 0, grey where it does not), a line at 0.

    Args:
        table: the :func:`~hoikit.metrics.ablation_table` result.
        path: PNG path (written atomically).
        title: figure title.
        columns: panels per row.

    Returns:
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    scores, rows = table.scores, table.rows
    if not scores or not rows:
        raise ValueError("ablation_figure: the table has no score or no variant")
    ncol = max(1, min(columns, len(scores)))
    nrow = int(np.ceil(len(scores) / ncol))
    h = 0.9 + 0.32 * len(rows)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.1 * ncol, h * nrow), squeeze=False)
    y = np.arange(len(rows))[::-1]
    for k, s in enumerate(scores):
        ax = axes[k // ncol][k % ncol]
        for yi, r in zip(y, rows):
            c = r.cells[s]
            if c is None:
                ax.text(0.0, yi, "–", ha="center", va="center", color="0.5")
                continue
            col = "#1f3b73" if c.significant else "0.6"
            ax.plot([c.lo, c.hi], [yi, yi], color=col, lw=2.2, solid_capstyle="butt")
            ax.plot([c.mean], [yi], "o", color=col, ms=5)
        ax.axvline(0.0, color="#b22222", lw=1, alpha=0.8)
        ax.set_yticks(y)
        ax.set_yticklabels([r.name for r in rows] if k % ncol == 0 else [""] * len(rows), fontsize=8)
        ax.set_ylim(-0.6, len(rows) - 0.4)
        ax.tick_params(axis="x", labelsize=7)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.grid(axis="x", alpha=0.3)
        ax.set_title(f"{s}\n{table.base}: {table.base_means[s]:.3g}", fontsize=8)
    for k in range(len(scores), nrow * ncol):
        axes[k // ncol][k % ncol].axis("off")
    level = next((c.level for r in rows for c in r.cells.values() if c is not None), 0.95)
    fig.suptitle(title or f"variant - {table.base}: mean and {100 * level:g} % paired-bootstrap interval", fontsize=9)
    return save_figure(fig, path, dpi=110)
