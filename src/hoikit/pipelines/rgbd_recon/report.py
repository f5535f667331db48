"""The rgbd_recon report: per example the RGB and depth input, the reconstruction drawn over the
image, interactive 3D views of the predicted and true hand + object meshes with the hand coloured
by its signed distance to the object (the contact and penetration map), the per-sample metrics,
then the Tables 2-4 metrics of every mesher and a contact / penetration figure, in one offline
HTML file.

:func:`draw_overlay` (Pillow only) is also what ``hoikit predict rgbd-recon`` writes as its overlay
PNG. Layering note: ``hoikit.report`` sits above the pipelines; it is imported inside the
functions that need it, so importing the pipeline never pulls in the report stack.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ...hand.joints import KEYPOINT_PARENTS
from .evaluate import Reconstruction, ReconMetrics

__all__ = ["BOX_EDGES", "CONTACT_MM", "draw_overlay", "depth_image", "contact_colors", "ReportExample",
           "rgbd_recon_sections", "rgbd_recon_report"]

#: The 12 edges of the 8-corner box (``box_corners`` order: corner 4i + 2j + k is (x_i, y_j, z_k)).
BOX_EDGES = tuple((a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1)
#: Hand vertices within this distance of the object surface are drawn as in contact, mm.
CONTACT_MM = 2.0


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    z = np.where(np.abs(p[:, 2:3]) < 1e-9, 1e-9, p[:, 2:3])
    return (p / z) @ np.asarray(K, np.float64).T[:, :2] if len(p) else np.zeros((0, 2))


def draw_overlay(rgb: np.ndarray, K: np.ndarray, rec: Reconstruction, zoom: int = 1) -> np.ndarray:
    """The image with the hand mesh vertices (orange), object vertices (blue), the box (cyan) and
    the skeleton (white bones, red joints) of a :class:`Reconstruction` projected through K.

    Args:
        rgb: (H, W, 3) uint8 image. K: (3, 3) its intrinsics. zoom: integer upscaling of the drawing.

    Returns:
        (H * zoom, W * zoom, 3) uint8.
    """
    from PIL import Image, ImageDraw

    im = Image.fromarray(rgb).resize((rgb.shape[1] * zoom, rgb.shape[0] * zoom), Image.NEAREST)
    dr = ImageDraw.Draw(im)
    px = lambda pts: [tuple(map(float, (q + 0.5) * zoom - 0.5)) for q in _project(pts, K)]  # noqa: E731
    for pts, col in ((rec.object_vertices, (60, 140, 255)), (rec.hand_vertices, (255, 150, 40))):
        for u, v in px(pts[:: max(1, len(pts) // 800)]):
            dr.point((u, v), fill=col)
    if rec.corners is not None:
        c = px(rec.corners)
        for a, b in BOX_EDGES:
            dr.line([c[a], c[b]], fill=(0, 230, 230), width=max(1, zoom))
    j = px(rec.joints)
    for i, p in enumerate(KEYPOINT_PARENTS):
        if p >= 0:
            dr.line([j[p], j[i]], fill=(255, 255, 255), width=max(1, zoom))
    r = max(1.5, zoom)
    for u, v in j:
        dr.ellipse([u - r, v - r, u + r, v + r], fill=(230, 30, 30))
    return np.asarray(im)


def depth_image(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth in metres (0 = no measurement) -> (H, W, 3) uint8, near bright, missing black."""
    d = np.asarray(depth, np.float64)
    ok = np.isfinite(d) & (d > 0)
    out = np.zeros(d.shape + (3,), np.uint8)
    if ok.any():
        lo, hi = np.percentile(d[ok], [2, 98])
        t = np.clip((hi - d) / max(hi - lo, 1e-6), 0, 1)
        g = (40 + 215 * t).astype(np.uint8)
        out[ok] = np.stack([g, g, np.clip(g.astype(int) + 20, 0, 255).astype(np.uint8)], -1)[ok]
    return out


def contact_colors(sdf_to_object: np.ndarray, contact_mm: float = CONTACT_MM) -> np.ndarray:
    """Per-vertex colours of a hand by its signed distance to the object, (V,) metres -> (V, 3) in [0, 1].

    Inside the object (penetration): red, darker the deeper (full at 1 cm); within ``contact_mm``
    of the surface: green; farther: skin.
    """
    d = np.asarray(sdf_to_object, np.float64)
    col = np.tile([0.91, 0.72, 0.63], (len(d), 1))
    col[np.abs(d) <= contact_mm * 1e-3] = (0.2, 0.75, 0.3)
    deep = np.clip(-d / 0.01, 0, 1)
    inside = d < -contact_mm * 1e-3
    col[inside] = np.stack([0.95 - 0.45 * deep, 0.15 * (1 - deep), 0.15 * (1 - deep)], -1)[inside]
    return col


@dataclass
class ReportExample:
    """One evaluated sample for the report.

    Attributes:
        rgb: (H, W, 3) uint8 input. depth: (H, W) metres. K: (3, 3).
        preds: mesher name ("gcn", "sdf") -> its :class:`Reconstruction` (camera frame).
        gt: the ground truth. metrics: mesher -> {column: value} of this sample.
        title: the section title.
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    preds: Mapping[str, Reconstruction]
    gt: Reconstruction
    metrics: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    title: str = ""


#: Faces a mesh is drawn with in the report's 3D views (marching-cubes meshes are decimated to it:
#: at 128^3 they hold tens of thousands of faces, and the page carries every one as JSON).
DISPLAY_FACES = 3000


def _mesh_view(rec: Reconstruction, caption: str):
    from ...geometry.mesh import decimate
    from ...metrics.contact import signed_distance
    from ...report.html import Mesh3D

    obj = None
    if len(rec.object_vertices) and len(rec.object_faces):
        obj = Mesh3D(*decimate(rec.object_vertices, rec.object_faces, DISPLAY_FACES), color="#8fb3e6", opacity=0.75)
    if not (len(rec.hand_vertices) and len(rec.hand_faces)):
        return obj if obj is not None else None
    hv, hf = decimate(rec.hand_vertices, rec.hand_faces, DISPLAY_FACES)
    colors = None
    if obj is not None:  # the drawn hand's distances to the full-resolution object
        sd = signed_distance(hv, rec.object_vertices, rec.object_faces, allow_open=True)
        colors = contact_colors(sd)
    return Mesh3D(hv, hf, caption, points=rec.joints, vertex_colors=colors,
                  edges=[(p, j) for j, p in enumerate(KEYPOINT_PARENTS) if p >= 0], height=360,
                  extra=[obj] if obj is not None else [])


def _contact_figure(results: Mapping[str, ReconMetrics], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ...report.mesh_figure import save_figure

    names = list(results)
    ticks = [n.replace(" ", "\n", 1) for n in names]  # "refined meshes" -> two lines: four bars' labels fit
    cols = (("contact_ratio_pct", "Cr: samples in contact, %"), ("penetration_depth_cm", "Pd: penetration depth, cm"),
            ("intersection_volume_cm3", "Iv: intersection volume, cm³"))
    fig, axes = plt.subplots(1, 3, figsize=(10, 2.8))
    for ax, (attr, label) in zip(axes, cols):
        vals = [getattr(results[n], attr) for n in names]
        ax.bar(range(len(names)), vals, color=["#d98c5f", "#5f8fd9", "#6cbf6c", "#aaaaaa"][: len(names)])
        ax.set_xticks(range(len(names)), ticks, fontsize=8)
        ax.set_title(label, fontsize=10)
        for i, v in enumerate(vals):
            ax.text(i, v, f"{v:.3g}", ha="center", va="bottom", fontsize=9)
        ax.margins(y=0.2)
    fig.tight_layout()
    return save_figure(fig, path)


def rgbd_recon_sections(examples: Sequence[ReportExample], results: Mapping[str, ReconMetrics],
                        figure_dir: str | Path, note: str = "") -> list:
    """The report's :class:`hoikit.report.html.Section` list (see :func:`rgbd_recon_report`).

    Args:
        examples: the samples to show.
        results: name ("gcn meshes", "sdf meshes", "ground truth", ...) -> metrics over the dataset.
        figure_dir: where the contact figure PNG is written.
        note: a paragraph above the metrics.
    """
    from ...report.html import Image, Row, Section, Table, Text
    from .evaluate import TABLE_COLUMNS

    secs = []
    for i, ex in enumerate(examples):
        zoom = max(1, int(np.ceil(256 / max(ex.rgb.shape[:2]))))
        imgs = [Image(ex.rgb, "input RGB", width=256), Image(depth_image(ex.depth), "input depth", width=256)]
        imgs += [Image(draw_overlay(ex.rgb, ex.K, r, zoom), f"{m}: joints, box, vertices", width=256) for m, r in ex.preds.items()]
        views = [_mesh_view(r, f"{m} meshes") for m, r in ex.preds.items()] + [_mesh_view(ex.gt, "ground truth")]
        items = [Row(imgs), Row([v for v in views if v is not None])]
        if ex.metrics:
            names = [n for n, _ in TABLE_COLUMNS]
            items.append(Table([[m] + [vals.get(n) for n in names] for m, vals in ex.metrics.items()],
                               header=["meshes"] + names, fmt="{:.3g}"))
        secs.append(Section(ex.title or f"Example {i}", items,
                            text="Hand colour: green within 2 mm of the object, red inside it (darker deeper), "
                                 "skin farther away."))
    rows = [[name] + [getattr(r, a) for _, a in TABLE_COLUMNS] + [r.samples] for name, r in results.items()]
    items = [Text(note)] if note else []
    items.append(Table(rows, header=["meshes"] + [n for n, _ in TABLE_COLUMNS] + ["samples"],
                       caption="Columns of Tables 2-4 of the Sensors 2026 RGB-D paper "
                               "(CD cm², F-scores, Eh / Eo cm, Cr %, Pd cm, Iv cm³)",
                       fmt="{:.3g}"))
    if results:
        fig = _contact_figure(results, Path(figure_dir) / "contact.png")
        items.append(Image(fig, "contact and penetration of the predicted meshes (lower Pd / Iv is better)"))
    secs.append(Section("Metrics", items))
    return secs


def rgbd_recon_report(path: str | Path, examples: Sequence[ReportExample], results: Mapping[str, ReconMetrics],
                      title: str = "hoikit rgbd_recon (Sensors 2026 RGB-D method)", subtitle: str = "",
                      note: str = "") -> Path:
    """Write the report (one self-contained HTML file; see the module docstring) and return its path."""
    from ...report.html import write_report

    path = Path(path)
    return write_report(path, rgbd_recon_sections(examples, results, path.parent, note), title=title, subtitle=subtitle)
