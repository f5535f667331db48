"""The da_pose report: per example the input x, x', x'', z, skeleton overlays and a 3D view of the
mesh m'', then the metrics table of Fig. 4's variants and the occlusion bins, in one offline HTML file.

The skeleton overlays are :func:`hoikit.render.draw_skeleton`. :func:`da_pose_report` writes the
file through :func:`hoikit.report.html.write_report`.
Layering note: ``hoikit.report`` sits above the pipelines; it is imported inside
:func:`da_pose_report` only, so importing the pipeline never pulls in the report stack.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from ...render.skeleton import BONES, draw_skeleton, to_uint8

__all__ = ["da_pose_sections", "da_pose_report"]


def _get(pred: Any, name: str):
    return pred[name] if isinstance(pred, Mapping) else getattr(pred, name)


def da_pose_sections(rgb: torch.Tensor, pred: Any, metrics: Any = None, faces: Any = None, gt_joints_2d: Any = None,
                     names: Sequence[str] | None = None, max_examples: int = 8, pck_png: str | Path | None = None) -> list:
    """The report's :class:`hoikit.report.html.Section` list (see :func:`da_pose_report`)."""
    from ...report.html import Image, Mesh3D, Row, Section, Table, Text  # see the module docstring
    from .evaluate import metric_table, occlusion_table

    if faces is None:
        from ...hand.model import HandModel

        faces = HandModel(flat_hand_mean=True).faces
    faces = np.asarray(faces.cpu() if isinstance(faces, torch.Tensor) else faces)
    B = int(rgb.shape[0])
    n = min(B, max_examples)
    S = int(rgb.shape[-1])
    zoom = max(1, 192 // S)
    sections = []
    for i in range(n):
        x, x1, x2, z = (to_uint8(t[i]) for t in (rgb, _get(pred, "x_prime"), _get(pred, "x_dprime"), _get(pred, "z")))
        j2 = _get(pred, "joints_2d")[i]
        gt = None if gt_joints_2d is None else gt_joints_2d[i]
        hm = _get(pred, "heatmap_joints")[i]
        w = S * zoom
        images = [Image(x, "input x", w), Image(x1, "x' (render of m from x)", w), Image(x2, "x'' (GAN hand-only image)", w),
                  Image(z, "z (final render of m'')", w),
                  Image(draw_skeleton(x, j2, zoom, reference=gt), "joints y on x" + (" (white: ground truth)" if gt is not None else "")),
                  Image(draw_skeleton(x2, hm, zoom), "heatmap peaks j of h'' on x''")]
        V = _get(pred, "vertices")[i].detach().cpu().double().numpy()
        J = _get(pred, "joints")[i].detach().cpu().double().numpy()
        energy = _get(pred, "energy")[:, i]
        txt = (f"Eq. 6 reprojection energy {float(energy[0]):.4g} -> {float(energy[-1]):.4g} over {energy.shape[0] - 1} steps; "
               f"root depth {J[0, 2]:.3f} m.")
        title = names[i] if names is not None and i < len(names) else f"example {i}"
        sections.append(Section(title, [Row(images), Text(txt),
                                        Mesh3D(V, faces, "mesh m'' and joints y, camera frame (drag to turn)", points=J,
                                               edges=BONES, height=380, opacity=0.8)]))
    if metrics is not None:
        header, rows = metric_table(metrics)
        items = [Table(rows, header, "Fig. 4 metrics (refined: full model; no_refine: without Eq. 6; init_mesh: the mesh "
                                     "estimated from x; init_refined: that mesh refined on the heatmaps of x)")]
        d = metrics.to_dict() if hasattr(metrics, "to_dict") else metrics
        if d.get("by_occlusion"):
            for key in ("mpjpe_mm", "auc3d_20_50"):
                oh, orows = occlusion_table(d, key)
                items.append(Table(orows, oh, f"{key} by occlusion level (hidden fraction of the hand's silhouette)"))
        if pck_png is not None and Path(pck_png).is_file():
            items.append(Image(pck_png, "PCK curves"))
        items.append(Text(f"{d.get('samples')} samples evaluated."))
        sections.insert(0, Section("Metrics", items))
    return sections


def da_pose_report(rgb: torch.Tensor, pred: Any, out: str | Path, metrics: Any = None, faces: Any = None,
                   gt_joints_2d: Any = None, names: Sequence[str] | None = None, max_examples: int = 8,
                   pck_png: str | Path | None = None, title: str = "hoikit da-pose report", subtitle: str = "") -> Path:
    """Write the da_pose HTML report.

    Args:
        rgb: (B, 3, S, S) input crops in [0, 1].
        pred: a :class:`~hoikit.pipelines.da_pose.refine.DAPosePrediction` of ``rgb`` (or a dict of
            its fields, e.g. :attr:`~hoikit.pipelines.da_pose.evaluate.EvalRun.examples`).
        out: the HTML path.
        metrics: optional :class:`~hoikit.pipelines.da_pose.evaluate.DAPoseEvaluation` (or its ``to_dict()``).
        faces: (F, 3) mesh faces (default: the built-in hand model's).
        gt_joints_2d: optional (B, 21, 2) ground truth drawn under the prediction.
        names: optional example titles.
        max_examples: examples shown.
        pck_png: optional PCK figure embedded with the metrics.
        title, subtitle: page heading.

    Returns:
        The written path.
    """
    from ...report.html import write_report  # see the module docstring

    secs = da_pose_sections(rgb, pred, metrics, faces, gt_joints_2d, names, max_examples, pck_png)
    return write_report(out, secs, title=title, subtitle=subtitle)
