"""Figures of dataset samples: a contact sheet of one sample and a dataset's statistics."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data.schema import HOISample
from ..render.skeleton import BONES, FINGER_COLORS
from .mesh_figure import save_figure

__all__ = ["plot_skeleton", "contact_sheet", "dataset_stats", "stats_figure"]


def plot_skeleton(ax, joints_2d: np.ndarray, visible: np.ndarray | None = None) -> None:
    """Plot (21, 2) hoikit-order joints and bones on a matplotlib axis, in the finger colours of
    :func:`hoikit.render.draw_skeleton` (joints not ``visible`` hollow and red)."""
    j = np.asarray(joints_2d)
    for p, k in BONES:
        ax.plot([j[p, 0], j[k, 0]], [j[p, 1], j[k, 1]], color=np.asarray(FINGER_COLORS[(k - 1) // 4]) / 255.0, lw=1.2)
    vis = np.ones(21, bool) if visible is None else np.asarray(visible, bool)
    ax.scatter(j[vis, 0], j[vis, 1], s=9, c="white", edgecolors="black", linewidths=0.5, zorder=3)
    ax.scatter(j[~vis, 0], j[~vis, 1], s=9, facecolors="none", edgecolors="red", linewidths=0.8, zorder=3)


def _panels(s: HOISample, view: int | None):
    pick = (lambda a: a) if view is None else (lambda a: a[view])
    out = []
    for name in ("rgb", "rgb_hand_only", "depth", "depth_clean", "depth_hand_only", "mask_hand", "mask_object", "mask_hand_full"):
        a = getattr(s, name)
        if a is not None:
            out.append((name, pick(a)))
    return out


def contact_sheet(sample: HOISample, path: str | Path, max_views: int = 8, title: str | None = None) -> Path:
    """A figure of every image and mask of a sample (one row per view), with the 2D joints on the RGB.

    Args:
        sample: the sample.
        path: output figure, in the format of its suffix (:func:`~hoikit.report.save_figure`).
        max_views: rows drawn for a multi-view sample.
        title: figure title (default: the sample's id, source and object family).

    Returns:
        the written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nv = sample.num_views()
    views = [None] if nv is None else list(range(min(nv, max_views)))
    rows = [_panels(sample, v) for v in views]
    if not rows[0]:
        raise ValueError("the sample holds no image field to draw")
    ncol = max(len(r) for r in rows)
    fig, axes = plt.subplots(len(rows), ncol, figsize=(2.2 * ncol, 2.3 * len(rows)), squeeze=False)
    for r, (v, panels) in enumerate(zip(views, rows)):
        for c in range(ncol):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(panels):
                continue
            name, a = panels[c]
            if name.startswith("depth"):
                valid = a > 0
                ax.imshow(np.where(valid, a, np.nan), cmap="viridis")
                if valid.any():
                    name += f" {a[valid].min():.2f}-{a[valid].max():.2f} m"
            elif name.startswith("mask"):
                ax.imshow(a, cmap="gray", vmin=0, vmax=1)
            else:
                ax.imshow(a)
            if name in ("rgb", "rgb_hand_only") and sample.joints_2d is not None:
                j = sample.joints_2d if v is None else sample.joints_2d[v]
                vis = None if sample.joint_visible is None else (sample.joint_visible if v is None else sample.joint_visible[v])
                plot_skeleton(ax, j, vis if name == "rgb" else None)
                H, W = a.shape[:2]
                ax.set_xlim(-0.5, W - 0.5)
                ax.set_ylim(H - 0.5, -0.5)
            ax.set_title(name if v is None else f"v{v} {name}", fontsize=7)
    if title is None:
        bits = [f"sample {sample.sample_id}" if sample.sample_id is not None else "sample", sample.source or ""]
        if sample.object_family:
            bits.append(sample.object_family)
        if sample.sequence_id is not None:
            bits.append(f"seq {sample.sequence_id} frame {sample.frame_index}")
        title = "  ".join(b for b in bits if b)
    fig.suptitle(title, fontsize=9)
    return save_figure(fig, path, dpi=110)


def dataset_stats(ds, limit: int | None = None, contact_mm: float = 2.0) -> dict:
    """Statistics of a dataset of :class:`HOISample` (an ``HOIDataset``).

    Returns a dict with, over the first ``limit`` samples: ``samples``; ``occlusion`` (per-sample
    hidden fraction of the hand silhouette, from ``mask_hand`` vs ``mask_hand_full`` when stored);
    ``joint_visible`` (mean visible fraction per joint, (21,)); ``families`` (count per object
    family); ``contact`` (per sample: hand vertices within ``contact_mm`` of the object, fraction;
    ``penetration_mm``: the deepest hand vertex inside the object, from the stored 1,000-vertex
    object mesh).

    Raises:
        ValueError: a ``limit`` below 1.
    """
    from ..data.synth.sdf import mesh_sdf

    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1):
        raise ValueError(f"--limit {limit}: expected at least 1 sample; fix: leave it out for every sample")
    n = len(ds) if limit is None else min(limit, len(ds))
    occ, vis, fams, contact, pen = [], [], {}, [], []
    for i in range(n):
        s = ds[i]
        if s.mask_hand is not None and s.mask_hand_full is not None:
            full = float(s.mask_hand_full.sum())
            occ.append(1.0 - float(s.mask_hand.sum()) / full if full else 0.0)
        if s.joint_visible is not None:
            v = s.joint_visible
            vis.append(v.mean(0) if v.ndim == 2 else v.astype(np.float64))
        if s.object_family is not None:
            fams[s.object_family] = fams.get(s.object_family, 0) + 1
        if s.hand_vertices is not None and s.object_vertices is not None and s.object_faces is not None:
            sd = mesh_sdf(s.hand_vertices, s.object_vertices, s.object_faces)
            contact.append(float((np.abs(sd) < contact_mm / 1000.0).mean()))
            pen.append(float(max(0.0, -sd.min()) * 1000.0))
    return {
        "samples": n,
        "occlusion": np.asarray(occ),
        "joint_visible": np.mean(vis, 0) if vis else None,
        "families": dict(sorted(fams.items())),
        "contact_fraction": np.asarray(contact),
        "penetration_mm": np.asarray(pen),
    }


def stats_figure(stats: dict, path: str | Path) -> Path:
    """A figure (the format of ``path``'s suffix) of :func:`dataset_stats`: occlusion histogram,
    per-joint visibility, families, contact."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(15, 3.2))
    if len(stats["occlusion"]):
        ax[0].hist(stats["occlusion"], bins=20, range=(0, 1), color="#377eb8")
    ax[0].set(title="hand occlusion ratio", xlabel="hidden fraction of the silhouette", ylabel="samples")
    if stats["joint_visible"] is not None:
        ax[1].bar(range(21), stats["joint_visible"], color="#4daf4a")
        ax[1].set_ylim(0, 1)
    ax[1].set(title="joint visibility", xlabel="joint (hoikit order)", ylabel="visible fraction")
    fams = stats["families"]
    if fams:
        ax[2].barh(list(fams), list(fams.values()), color="#ff7f00")
    ax[2].set(title="object families", xlabel="samples")
    if len(stats["penetration_mm"]):
        ax[3].hist(stats["penetration_mm"], bins=20, color="#e41a1c")
    ax[3].set(title="max penetration", xlabel="mm", ylabel="samples")
    return save_figure(fig, path, dpi=100)
