"""Evaluation of the Sensors 2026 RGB-D method as in its Tables 2-4: hand and object surface, pose and contact metrics.

Columns (the paper's Sec. 4.2, the AlignSDF / gSDF ObMan and DexYCB protocol of
:mod:`hoikit.metrics.mesh` and :mod:`hoikit.metrics.contact`):

======  ============================================================================================
CDh     hand Chamfer distance, cm^2 (30,000 surface samples per mesh, sum of both directions)
Fh@1    hand F-score at 1 mm (0.1 cm); Fh@5 at 5 mm
CDo     object Chamfer distance, cm^2; Fo@5 / Fo@10 object F-scores at 5 / 10 mm
Eh      mean hand-joint error, cm (21 joints)
Eo      object centre error, cm (centre = the given ``object_center``, else the mean of the 8 box corners)
Cr      contact ratio, %: samples whose predicted hand touches or penetrates the predicted object
Pd      penetration depth, cm: deepest predicted hand vertex inside the predicted object (mean over samples)
Iv      intersection volume, cm^3, of the predicted meshes on gSDF's 0.5 cm grid, 0 when not in contact (mean)
======  ============================================================================================

Frame: AlignSDF and gSDF reconstruct in a hand-root-centred frame and score against ground truth
centred the same way, so translation of the whole scene is not scored by CD/F/Eo, and Eh is the
root-relative joint error. ``frame="hand_root"`` (default) does this for camera-frame inputs:
each reconstruction (prediction and ground truth separately) is translated so that its own wrist
joint (keypoint 0) is at the origin. ``frame="camera"`` scores the camera-frame geometry as given.
Cr, Pd and Iv compare the prediction with itself and do not depend on the frame.

A prediction whose mesh is empty (marching cubes found no surface) is a failure of that part: its
surface metrics are NaN for the sample, left out of the means and counted in ``hand_failures`` /
``object_failures``; a failed sample is not in contact.

Everything here takes plain arrays (:class:`Reconstruction`); :func:`reconstructions_from_output`
turns a network's output into them (GCN meshes, or SDF meshes through marching cubes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Sequence

import numpy as np
import torch

from ...geometry.isosurface import IsoSurface, marching_cubes_coarse_to_fine, marching_cubes_dense
from ...metrics import contact as C
from ...metrics import mesh as M
from .canonical import canonical_object_box

__all__ = [
    "Reconstruction", "ReconMetrics", "TABLE_COLUMNS", "FRAMES", "sample_metrics", "evaluate_reconstructions",
    "metric_table", "ground_truth_from_sample", "sdf_bounds", "mesh_sdf", "reconstructions_from_output",
    "MAX_MESH_RESOLUTION", "check_mesh_resolution",
]

#: Largest marching-cubes grid of the SDF meshes, points per axis: 512^3 grid points take about
#: 3.5 GiB densely (28 bytes a point: float64 coordinates and a float32 value), 4x the side of the
#: default 128.
MAX_MESH_RESOLUTION = 512

FRAMES = ("hand_root", "camera")

#: (the paper's column, :class:`ReconMetrics` attribute) in the order of Tables 2-4.
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("CDh", "cd_hand_cm2"), ("Fh@1", "fscore_hand_1mm"), ("Fh@5", "fscore_hand_5mm"),
    ("CDo", "cd_object_cm2"), ("Fo@5", "fscore_object_5mm"), ("Fo@10", "fscore_object_10mm"),
    ("Eh", "hand_joint_error_cm"), ("Eo", "object_center_error_cm"),
    ("Cr", "contact_ratio_pct"), ("Pd", "penetration_depth_cm"), ("Iv", "intersection_volume_cm3"),
)


def _np(x, name: str, dtype, tail: tuple[int, ...], allow_empty: bool = False) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=dtype)
    if a.ndim != 1 + len(tail) or tuple(a.shape[1:]) != tail or (a.shape[0] == 0 and not allow_empty):
        want = f"(N, {', '.join(map(str, tail))})" if tail else "(N,)"
        raise ValueError(f"{name}: expected shape {want}{' with N >= 1' if not allow_empty else ''}, got {a.shape}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise ValueError(f"{name}: contains NaN or inf values")
    return a


@dataclass
class Reconstruction:
    """One sample's hand and object (prediction or ground truth), camera frame, metres.

    Attributes:
        hand_vertices: (V, 3); ``(0, 3)`` for a failed (empty) mesh.
        hand_faces: (F, 3) int.
        object_vertices: (Vo, 3); ``(0, 3)`` for a failed mesh.
        object_faces: (Fo, 3) int.
        joints: (21, 3) hand joints, hoikit (FreiHAND) order; joint 0 is the wrist.
        corners: (8, 3) object box corners (``hoikit.data.synth.objects.box_corners`` order) or None.
        object_center: (3,) object centre (translation) or None: the corners' mean is used.
    """

    hand_vertices: np.ndarray
    hand_faces: np.ndarray
    object_vertices: np.ndarray
    object_faces: np.ndarray
    joints: np.ndarray
    corners: np.ndarray | None = None
    object_center: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.hand_vertices = _np(self.hand_vertices, "hand_vertices", np.float64, (3,), allow_empty=True)
        self.object_vertices = _np(self.object_vertices, "object_vertices", np.float64, (3,), allow_empty=True)
        self.hand_faces = _np(self.hand_faces, "hand_faces", np.int64, (3,), allow_empty=True)
        self.object_faces = _np(self.object_faces, "object_faces", np.int64, (3,), allow_empty=True)
        self.joints = _np(self.joints, "joints", np.float64, (3,))
        if self.joints.shape != (21, 3):
            raise ValueError(f"joints: expected shape (21, 3), got {self.joints.shape}")
        if self.corners is not None:
            self.corners = _np(self.corners, "corners", np.float64, (3,))
            if self.corners.shape != (8, 3):
                raise ValueError(f"corners: expected shape (8, 3), got {self.corners.shape}")
        if self.object_center is not None:
            self.object_center = _np(np.reshape(self.object_center, (1, -1)), "object_center", np.float64, (3,))[0]

    @property
    def hand_empty(self) -> bool:
        return len(self.hand_vertices) == 0 or len(self.hand_faces) == 0

    @property
    def object_empty(self) -> bool:
        return len(self.object_vertices) == 0 or len(self.object_faces) == 0

    @property
    def center(self) -> np.ndarray | None:
        """(3,) the object centre: ``object_center``, else the mean of ``corners``, else None."""
        if self.object_center is not None:
            return self.object_center
        return None if self.corners is None else self.corners.mean(0)

    def translated(self, offset) -> Reconstruction:
        """A copy with every point moved by ``offset`` (3,)."""
        o = np.asarray(offset, dtype=np.float64).reshape(3)
        return Reconstruction(
            self.hand_vertices + o, self.hand_faces, self.object_vertices + o, self.object_faces, self.joints + o,
            None if self.corners is None else self.corners + o,
            None if self.object_center is None else self.object_center + o,
        )


def _in_frame(r: Reconstruction, frame: str) -> Reconstruction:
    if frame not in FRAMES:
        raise ValueError(f"frame: expected one of {FRAMES}, got {frame!r}")
    return r.translated(-r.joints[0]) if frame == "hand_root" else r


def sample_metrics(pred: Reconstruction, gt: Reconstruction, frame: str = "hand_root", n_samples: int = 30000,
                   seed: int = 0, contact: bool = True, voxel_cm: float = 0.5, allow_open: bool = True) -> dict[str, float]:
    """Every column of Tables 2-4 for one sample (NaN where a mesh is missing).

    Args:
        pred, gt: the reconstructions, camera frame, metres.
        frame: ``"hand_root"`` (the protocol) or ``"camera"``; see the module docstring.
        n_samples: surface samples per mesh for Chamfer and F-scores (the protocol's 30,000).
        seed: sampling seed.
        contact: compute Cr / Pd / Iv (the slow part: exact signed distances and voxels).
        voxel_cm: the Iv voxel size (the protocol's 0.5 cm).
        allow_open: sign distances to a non-watertight predicted mesh (marching cubes cut by its
            bounds) by the generalised winding number instead of raising; closed meshes use exact
            pseudonormal signs either way.

    Returns:
        dict keyed by :class:`ReconMetrics` attribute names, plus ``in_contact`` (0/1),
        ``box_corner_error_cm`` and ``hand_object_gap_cm``: the smallest signed distance of a hand
        vertex to the object surface, cm (> 0: how far the hand is from touching; < 0: minus Pd).
    """
    if gt.hand_empty or gt.object_empty:
        raise ValueError("ground truth: hand and object meshes must both be non-empty")
    p, g = _in_frame(pred, frame), _in_frame(gt, frame)
    nan = float("nan")
    out = dict.fromkeys([a for _, a in TABLE_COLUMNS] + ["box_corner_error_cm", "in_contact", "hand_object_gap_cm"], nan)
    if not p.hand_empty:
        s = M.surface_metrics((p.hand_vertices, p.hand_faces), (g.hand_vertices, g.hand_faces),
                              M.HAND_THRESHOLDS_CM, n=n_samples, seed=seed)
        out.update(cd_hand_cm2=s.chamfer_cm2, fscore_hand_1mm=s.fscore[0.1], fscore_hand_5mm=s.fscore[0.5])
    if not p.object_empty:
        s = M.surface_metrics((p.object_vertices, p.object_faces), (g.object_vertices, g.object_faces),
                              M.OBJECT_THRESHOLDS_CM, n=n_samples, seed=seed)
        out.update(cd_object_cm2=s.chamfer_cm2, fscore_object_5mm=s.fscore[0.5], fscore_object_10mm=s.fscore[1.0])
    out["hand_joint_error_cm"] = M.joint_error_cm(p.joints, g.joints)
    if p.center is not None and g.center is not None:
        out["object_center_error_cm"] = M.object_center_error_cm(p.center, g.center)
    if p.corners is not None and g.corners is not None:
        out["box_corner_error_cm"] = M.box_corner_error_cm(p.corners, g.corners)
    if contact:
        if p.hand_empty or p.object_empty:
            out["in_contact"] = 0.0
        else:
            obj = (p.object_vertices, p.object_faces)
            # one signed-distance query gives Cr's test (C.in_contact), Pd (C.penetration_depth_cm) and the gap
            sd = np.asarray(C.signed_distance(p.hand_vertices, *obj, allow_open=allow_open), np.float64)
            out["hand_object_gap_cm"] = float(sd.min() * C.M_TO_CM)
            out["in_contact"] = float(sd.min() <= 0.0)
            out["penetration_depth_cm"] = float(-sd.min() * C.M_TO_CM) if sd.min() < 0 else 0.0
            # gSDF's Table 4 evaluation: Iv only for a frame in contact (some hand vertex inside), else 0
            out["intersection_volume_cm3"] = C.intersection_volume_cm3(
                (p.hand_vertices, p.hand_faces), obj, voxel_cm=voxel_cm, allow_open=allow_open) if sd.min() <= 0 else 0.0
    return out


@dataclass
class ReconMetrics:
    """Tables 2-4 over a dataset: each column the mean over the samples where it is defined.

    Attributes:
        cd_hand_cm2, fscore_hand_1mm, fscore_hand_5mm: CDh (cm^2), Fh@1, Fh@5 (fractions).
        cd_object_cm2, fscore_object_5mm, fscore_object_10mm: CDo (cm^2), Fo@5, Fo@10.
        hand_joint_error_cm: Eh. object_center_error_cm: Eo. box_corner_error_cm: box corners, cm.
        contact_ratio_pct: Cr (%). penetration_depth_cm: Pd. intersection_volume_cm3: Iv.
        samples: number of samples. hand_failures / object_failures: samples with an empty mesh.
        per_sample: attribute name -> (samples,) values (NaN where undefined).
    """

    cd_hand_cm2: float
    fscore_hand_1mm: float
    fscore_hand_5mm: float
    cd_object_cm2: float
    fscore_object_5mm: float
    fscore_object_10mm: float
    hand_joint_error_cm: float
    object_center_error_cm: float
    box_corner_error_cm: float
    contact_ratio_pct: float
    penetration_depth_cm: float
    intersection_volume_cm3: float
    samples: int
    hand_failures: int
    object_failures: int
    per_sample: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def table(self) -> dict[str, float]:
        """The seed's column names -> values (Cr in %)."""
        return {name: getattr(self, attr) for name, attr in TABLE_COLUMNS}

    def to_dict(self) -> dict[str, float]:
        """Every scalar field (for JSON)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "per_sample"}


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


def evaluate_reconstructions(preds: Sequence[Reconstruction], gts: Sequence[Reconstruction], frame: str = "hand_root",
                             n_samples: int = 30000, seed: int = 0, contact: bool = True, voxel_cm: float = 0.5,
                             allow_open: bool = True) -> ReconMetrics:
    """Score paired predictions and ground truths (arguments as in :func:`sample_metrics`).

    Cr is the percentage of samples in contact (a failed sample counts as not in contact); the other
    columns are means over the samples where they are defined.

    Raises:
        ValueError: different numbers of predictions and ground truths, or none.
    """
    preds, gts = list(preds), list(gts)
    if len(preds) != len(gts) or not preds:
        raise ValueError(f"expected as many predictions as ground truths (>= 1), got {len(preds)} and {len(gts)}")
    rows = [sample_metrics(p, g, frame, n_samples, seed, contact, voxel_cm, allow_open) for p, g in zip(preds, gts)]
    per = {k: np.array([r[k] for r in rows], dtype=np.float64) for k in rows[0]}
    means = {k: _mean(v) for k, v in per.items()}
    cr = 100.0 * means.pop("in_contact") if contact else float("nan")
    return ReconMetrics(
        **{a: means[a] for _, a in TABLE_COLUMNS if a != "contact_ratio_pct"}, contact_ratio_pct=cr,
        box_corner_error_cm=means["box_corner_error_cm"], samples=len(rows),
        hand_failures=sum(p.hand_empty for p in preds), object_failures=sum(p.object_empty for p in preds),
        per_sample=per,
    )


def metric_table(rows: dict[str, ReconMetrics], columns: Sequence[str] | None = None, digits: int = 3) -> str:
    """A markdown table (one row per named result) in the seed's column names."""
    cols = list(columns) if columns is not None else [n for n, _ in TABLE_COLUMNS]
    known = dict(TABLE_COLUMNS)
    bad = [c for c in cols if c not in known]
    if bad:
        raise ValueError(f"unknown columns {bad}; choose from {list(known)}")
    fmt = lambda v, c: "-" if not math.isfinite(v) else (f"{v:.1f}%" if c == "Cr" else f"{v:.{digits}f}")  # noqa: E731
    lines = ["| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name, m in rows.items():
        lines.append(f"| {name} | " + " | ".join(fmt(getattr(m, known[c]), c) for c in cols) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- connecting data and models


def ground_truth_from_sample(sample, hand_faces=None) -> Reconstruction:
    """The ground truth of a :class:`hoikit.data.HOISample` in its camera frame.

    Uses ``hand_vertices``, ``object_vertices`` / ``object_faces`` (the true object mesh, not a
    shrink-wrap), ``joints_3d``, ``object_t`` (the object centre) and ``cam_R`` / ``cam_t``
    (identity when absent). The box corners are the view-canonical box the network is trained on
    (:func:`.canonical.canonical_object_labels`); without ``object_t``, the store's
    ``object_corners``.

    Args:
        sample: a single-view HOISample.
        hand_faces: (F, 3) faces of the hand mesh; default the built-in HandModel's for
            ``sample.hand_side`` (right when absent).
    """
    need = ("hand_vertices", "object_vertices", "object_faces", "joints_3d")
    missing = [k for k in need if getattr(sample, k, None) is None]
    if missing:
        raise ValueError(f"the sample lacks {missing}; evaluation needs {list(need)} (generate --preset rgbd)")
    R = np.asarray(sample.cam_R if sample.cam_R is not None else np.eye(3), dtype=np.float64)
    t = np.asarray(sample.cam_t if sample.cam_t is not None else np.zeros(3), dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"sample.cam_R: expected a single view (3, 3), got {R.shape}")
    cam = lambda x: np.asarray(x, dtype=np.float64) @ R.T + t  # noqa: E731
    if hand_faces is None:
        from ...hand import HandModel

        hand_faces = HandModel(side=sample.hand_side or "right").faces.numpy()
    joints = cam(sample.joints_3d)
    center = None if sample.object_t is None else cam(np.reshape(sample.object_t, (1, 3)))[0]
    corners = None if sample.object_corners is None else cam(sample.object_corners)
    if center is not None:
        corners = canonical_object_box(cam(sample.object_vertices), center, joints[0])
    return Reconstruction(cam(sample.hand_vertices), hand_faces, cam(sample.object_vertices), sample.object_faces,
                          joints, corners, center)


def sdf_bounds(*point_sets, pad: float = 0.02) -> np.ndarray:
    """A cube around the given points (e.g. the GCN meshes, joints and corners), padded.

    Args:
        point_sets: arrays or tensors of shape (..., 3), metres.
        pad: margin on each side, metres.

    Returns:
        (2, 3) ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` of a cube (isotropic grid spacing).
    """
    pts = [np.asarray(p.detach().cpu() if isinstance(p, torch.Tensor) else p, dtype=np.float64).reshape(-1, 3)
           for p in point_sets]
    pts = np.concatenate(pts, 0) if pts else np.zeros((0, 3))
    if len(pts) == 0 or not np.isfinite(pts).all():
        raise ValueError("sdf_bounds: expected finite points (..., 3), got none or NaN")
    lo, hi = pts.min(0), pts.max(0)
    c, half = 0.5 * (lo + hi), 0.5 * (hi - lo).max() + pad
    return np.stack([c - half, c + half])


def mesh_sdf(sdf_fn, bounds, resolution: int = 128, coarse_to_fine: bool = True, base: int = 16,
             band: float = 1.0) -> IsoSurface:
    """Marching cubes of an SDF at ``resolution^3`` (coarse-to-fine by default; see
    :mod:`hoikit.geometry.isosurface`)."""
    if coarse_to_fine:
        return marching_cubes_coarse_to_fine(sdf_fn, bounds, resolution, base=base, band=band)
    return marching_cubes_dense(sdf_fn, bounds, resolution)


def check_mesh_resolution(resolution, what: str = "resolution") -> int:
    """``resolution`` when it is an integer in ``[3, MAX_MESH_RESOLUTION]`` grid points per axis.

    Raises:
        ValueError: anything else; above the bound, with the dense grid's memory.
    """
    r = resolution
    if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or not 3 <= r <= MAX_MESH_RESOLUTION:
        size = ""
        if isinstance(r, (int, np.integer)) and not isinstance(r, bool) and r > MAX_MESH_RESOLUTION:
            size = (f" (a {r}^3 grid has {float(r) ** 3:.3g} points, about {28 * float(r) ** 3 / 2 ** 30:.3g} GiB "
                    "densely)")
        raise ValueError(f"{what} {r!r}: expected an integer in 3..{MAX_MESH_RESOLUTION} grid points per axis{size}; "
                         "fix: use 64-256 (default 128)")
    return int(r)


def reconstructions_from_output(net: Any, out: Any, mesher: str = "gcn", resolution: int = 128,
                                coarse_to_fine: bool = True, pad: float = 0.02) -> list[Reconstruction]:
    """The reconstructions of one batch of a network's output.

    ``net`` and ``out`` follow :class:`RGBDReconNet` / :class:`RGBDReconOutput`: ``out.hand_vertices``
    (B, 778, 3), ``out.object_vertices`` (B, 1000, 3), ``out.joints`` (B, 21, 3), ``out.corners``
    (B, 8, 3), ``out.object_center`` (B, 3); ``net.hand_faces``, ``net.object_faces`` and, for
    ``mesher="sdf"``, ``net.sdf_fn(out, index, which)``.

    Args:
        mesher: ``"gcn"`` (the dense GCN meshes) or ``"sdf"`` (marching cubes of the SDF decoders in
            a cube around that sample's GCN meshes, joints and corners, padded by ``pad``).
        resolution, coarse_to_fine: of the marching cubes.
    """
    if mesher not in ("gcn", "sdf"):
        raise ValueError(f"mesher: expected 'gcn' or 'sdf', got {mesher!r}")
    if mesher == "sdf":
        check_mesh_resolution(resolution)
    det = lambda x: x.detach().cpu().double().numpy()  # noqa: E731
    hv, ov, j, c = det(out.hand_vertices), det(out.object_vertices), det(out.joints), det(out.corners)
    oc = det(out.object_center) if getattr(out, "object_center", None) is not None else None
    hf, of = det(net.hand_faces).astype(np.int64), det(net.object_faces).astype(np.int64)
    recs = []
    for i in range(len(hv)):
        h_v, h_f, o_v, o_f = hv[i], hf, ov[i], of
        if mesher == "sdf":
            b = sdf_bounds(hv[i], ov[i], j[i], c[i], pad=pad)
            hs = mesh_sdf(net.sdf_fn(out, i, "hand"), b, resolution, coarse_to_fine)
            os_ = mesh_sdf(net.sdf_fn(out, i, "object"), b, resolution, coarse_to_fine)
            h_v, h_f, o_v, o_f = hs.vertices, hs.faces, os_.vertices, os_.faces
        recs.append(Reconstruction(h_v, h_f, o_v, o_f, j[i], c[i], None if oc is None else oc[i]))
    return recs
