"""Hand and object reconstruction metrics: Chamfer distance, F-score, joint, centre and box errors.

Protocol: the ObMan / DexYCB mesh evaluation of AlignSDF (Chen et al., ECCV 2022) and gSDF (Chen et
al., CVPR 2023), which the Sensors 2026 RGB-D paper reports in its Tables 2-3:

- Chamfer distance ``CD`` in cm^2: ``n = 30000`` area-weighted samples on each surface, drawn
  independently per surface, the mean of squared nearest-neighbour distances from A to B plus the
  same from B to A (a sum, not a mean).
- F-score on the same samples, at hand thresholds 0.1 and 0.5 cm (``Fh@1``, ``Fh@5``, named in mm)
  and object thresholds 0.5 and 1.0 cm (``Fo@5``, ``Fo@10``). A distance counts when strictly below
  the threshold.
- ``Eh``: mean Euclidean hand-joint error in cm; ``Eo``: object centre error in cm; and the mean
  corner error of the 8-corner object box in cm.

The FreiHAND vertex F-score (Zimmermann et al., ICCV 2019) is the same F-score on the 778 MANO
vertices themselves (no resampling) at 5 and 15 mm, optionally after a similarity (Procrustes)
alignment of the prediction onto the ground truth.

Inputs are in metres. A mesh argument is a ``trimesh.Trimesh``, a ``(vertices (V, 3), faces (F, 3))``
pair of numpy arrays or torch tensors, or an ``(N, 3)`` point set (numpy array, torch tensor or
``trimesh.PointCloud``) used as is, without sampling. Metrics return Python floats.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree
from torch import Tensor

from hoikit.geometry import kabsch_umeyama, sample_surface

__all__ = [
    "HAND_THRESHOLDS_CM", "OBJECT_THRESHOLDS_CM", "FREIHAND_THRESHOLDS_MM",
    "FScore", "SurfaceMetrics",
    "chamfer_cm2", "fscore", "surface_metrics", "freihand_vertex_fscore", "stream_seed",
    "joint_error_cm", "object_center_error_cm", "box_corner_error_cm",
]

MeshLike = Union[trimesh.Trimesh, trimesh.PointCloud, tuple, list, np.ndarray, Tensor]

HAND_THRESHOLDS_CM: tuple[float, ...] = (0.1, 0.5)
"""Hand F-score thresholds of AlignSDF/gSDF: ``Fh@1`` and ``Fh@5`` (named in mm), in cm."""
OBJECT_THRESHOLDS_CM: tuple[float, ...] = (0.5, 1.0)
"""Object F-score thresholds of AlignSDF/gSDF: ``Fo@5`` and ``Fo@10`` (named in mm), in cm."""
FREIHAND_THRESHOLDS_MM: tuple[float, ...] = (5.0, 15.0)
"""FreiHAND's vertex F-score thresholds ``F@5mm`` and ``F@15mm``, in mm."""

M_TO_CM = 100.0
M_TO_MM = 1000.0


# --------------------------------------------------------------------------- input handling


def _to_numpy(x, name: str, dtype) -> np.ndarray:
    if isinstance(x, Tensor):
        x = x.detach().cpu().numpy()
    try:
        return np.ascontiguousarray(np.asarray(x), dtype=dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected a numeric array, got {type(x).__name__} ({e})") from None


def check_points(x, name: str) -> np.ndarray:
    """``x`` as a finite float64 ``(N, 3)`` array with ``N >= 1``."""
    p = _to_numpy(x, name, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {tuple(p.shape)}")
    if p.shape[0] == 0:
        raise ValueError(f"{name}: empty point set (0 points)")
    if not np.isfinite(p).all():
        raise ValueError(f"{name}: contains NaN or inf values")
    return p


def _is_mesh_pair(mesh) -> bool:
    return isinstance(mesh, (tuple, list)) and len(mesh) == 2


def as_numpy_mesh(mesh, name: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(vertices (V, 3) float64, faces (F, 3) int64)`` numpy arrays of a mesh.

    Args:
        mesh: a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair of numpy arrays or torch tensors.
        name: the argument name used in error messages.

    Raises:
        ValueError: not a mesh, wrong shapes, NaN/inf vertices, no vertices or faces, or face
            indices out of range.
    """
    if isinstance(mesh, trimesh.Trimesh):
        v, f = mesh.vertices, mesh.faces
    elif _is_mesh_pair(mesh):
        v, f = mesh
    else:
        raise ValueError(f"{name}: expected a trimesh.Trimesh or a (vertices, faces) pair, got {type(mesh).__name__}")
    v = _to_numpy(v, f"{name} vertices", np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{name} vertices: expected shape (V, 3), got {tuple(v.shape)}")
    if v.shape[0] == 0:
        raise ValueError(f"{name}: empty mesh (0 vertices)")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} vertices: contains NaN or inf values")
    f_raw = _to_numpy(f, f"{name} faces", None)
    if f_raw.size == 0:
        raise ValueError(f"{name}: empty mesh (0 faces); pass an (N, 3) point set to skip sampling")
    if f_raw.ndim != 2 or f_raw.shape[1] != 3 or not np.issubdtype(f_raw.dtype, np.integer):
        raise ValueError(
            f"{name} faces: expected an integer array of shape (F, 3), got {f_raw.dtype} {tuple(f_raw.shape)}"
        )
    f = f_raw.astype(np.int64)
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"{name} faces: indices must lie in [0, {v.shape[0] - 1}], got [{f.min()}, {f.max()}]")
    return v, f


SAMPLE_STREAMS: tuple[str, ...] = ("mesh_a", "mesh_b")
"""The argument positions whose surfaces get their own sampling stream, in order."""


def stream_seed(seed: int, position: int) -> int:
    """Seed of the sampling stream of argument ``position`` (0: ``mesh_a``, 1: ``mesh_b``).

    Derived from ``(seed, position)`` by numpy's ``SeedSequence``, so the two surfaces of one call
    are sampled independently (as the AlignSDF/gSDF evaluators do, with one ``trimesh`` draw per
    surface) while the result stays a deterministic function of ``seed``.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed: expected an integer, got {seed!r}")
    entropy = int(seed) % (1 << 64)  # SeedSequence takes non-negative integers
    return int(np.random.SeedSequence([entropy, int(position)]).generate_state(1, dtype=np.uint64)[0] >> 1)


def _surface_points_m(mesh: MeshLike, n: int, seed: int, position: int) -> np.ndarray:
    """Points on ``mesh`` in metres: ``n`` area-weighted samples from the stream of ``position``
    (:func:`stream_seed`), or a point set as is."""
    name = SAMPLE_STREAMS[position]
    if isinstance(mesh, trimesh.PointCloud):
        return check_points(mesh.vertices, name)
    if isinstance(mesh, (np.ndarray, Tensor)):
        return check_points(mesh, name)
    v, f = as_numpy_mesh(mesh, name)
    vt, ft = torch.from_numpy(v), torch.from_numpy(f)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=-1).sum()
    if not area > 0:
        raise ValueError(f"{name}: the mesh has zero surface area; cannot sample it")
    generator = torch.Generator().manual_seed(stream_seed(seed, position))
    points, _ = sample_surface(vt, ft, n, generator)
    return points.numpy()


def _sample_pair(mesh_a: MeshLike, mesh_b: MeshLike, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Both surfaces as point sets in cm, each sampled from its own stream (:func:`stream_seed`)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected a positive integer number of samples, got {n!r}")
    a = _surface_points_m(mesh_a, int(n), seed, 0) * M_TO_CM
    b = _surface_points_m(mesh_b, int(n), seed, 1) * M_TO_CM
    return a, b


def _nn_distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour distances ``a -> b`` (N_a,) and ``b -> a`` (N_b,), exact, via KD-trees."""
    d_ab, _ = cKDTree(b).query(a, k=1, workers=-1)
    d_ba, _ = cKDTree(a).query(b, k=1, workers=-1)
    return d_ab, d_ba


def _thresholds(thresholds, name: str) -> tuple[float, ...]:
    t = np.atleast_1d(np.asarray(thresholds, dtype=np.float64))
    if t.ndim != 1 or t.size == 0 or not np.isfinite(t).all() or (t <= 0).any():
        raise ValueError(f"{name}: expected one or more positive finite thresholds, got {thresholds!r}")
    return tuple(float(x) for x in t)


# --------------------------------------------------------------------------- Chamfer and F-score


@dataclass(frozen=True)
class FScore:
    """F-score, precision and recall at several thresholds, each a dict ``threshold -> value``.

    Values are fractions in [0, 1]. ``result[t]`` is the F-score at threshold ``t`` (in the unit the
    thresholds were given in), so the object also reads as a dict ``threshold -> F``.
    """

    f: dict[float, float]
    precision: dict[float, float]
    recall: dict[float, float]

    def __getitem__(self, threshold: float) -> float:
        return self.f[float(threshold)]

    def keys(self):
        return self.f.keys()


@dataclass(frozen=True)
class SurfaceMetrics:
    """Chamfer distance (cm^2) and F-score (thresholds in cm) computed on one set of samples."""

    chamfer_cm2: float
    fscore: FScore


def _fscore_from_distances(d_pred_to_gt: np.ndarray, d_gt_to_pred: np.ndarray, thresholds: Sequence[float]) -> FScore:
    f, prec, rec = {}, {}, {}
    for t in thresholds:
        p = float(np.mean(d_pred_to_gt < t))
        r = float(np.mean(d_gt_to_pred < t))
        prec[t], rec[t] = p, r
        f[t] = 2.0 * p * r / (p + r) if p + r > 0 else 0.0
    return FScore(f=f, precision=prec, recall=rec)


def surface_metrics(
    mesh_a: MeshLike, mesh_b: MeshLike, thresholds_cm: float | Sequence[float] = HAND_THRESHOLDS_CM,
    n: int = 30000, seed: int = 0,
) -> SurfaceMetrics:
    """Chamfer distance and F-score on the same samples and nearest neighbours (one pass).

    Equal to ``chamfer_cm2(mesh_a, mesh_b, n, seed)`` and ``fscore(mesh_a, mesh_b, thresholds_cm, n,
    seed)`` but samples and queries once. Arguments as in :func:`fscore`.
    """
    thr = _thresholds(thresholds_cm, "thresholds_cm")
    a, b = _sample_pair(mesh_a, mesh_b, n, seed)
    d_ab, d_ba = _nn_distances(a, b)
    cd = float(np.mean(d_ab**2) + np.mean(d_ba**2))
    return SurfaceMetrics(chamfer_cm2=cd, fscore=_fscore_from_distances(d_ab, d_ba, thr))


def chamfer_cm2(mesh_a: MeshLike, mesh_b: MeshLike, n: int = 30000, seed: int = 0) -> float:
    """Symmetric Chamfer distance in cm^2, the AlignSDF/gSDF ObMan and DexYCB protocol.

    ``CD = mean_{a in A} min_{b in B} |a - b|^2 + mean_{b in B} min_{a in A} |a - b|^2`` with the
    points in cm: the sum of the two directions, squared distances, no square root.

    Args:
        mesh_a: prediction, metres: a ``trimesh.Trimesh``, a ``(vertices (V, 3), faces (F, 3))`` pair,
            or an ``(N, 3)`` point set used as is.
        mesh_b: ground truth, same forms.
        n: samples per mesh surface (area-weighted, uniform within each face); point sets are not
            resampled.
        seed: the two surfaces are sampled from independent streams derived from ``seed`` and the
            argument position (:func:`stream_seed`), as the official evaluators draw each surface
            on its own. The result is deterministic in ``seed``; it does not depend on the order of
            either mesh's faces beyond sampling noise, and two identical meshes give the sampling
            floor (about ``1 / (pi rho)`` per direction at ``rho = n / area`` samples per cm^2),
            not 0. Point sets are used as they are, so identical point sets give exactly 0.

    Returns:
        Chamfer distance in cm^2.
    """
    a, b = _sample_pair(mesh_a, mesh_b, n, seed)
    d_ab, d_ba = _nn_distances(a, b)
    return float(np.mean(d_ab**2) + np.mean(d_ba**2))


def fscore(
    mesh_a: MeshLike, mesh_b: MeshLike, thresholds_cm: float | Sequence[float] = HAND_THRESHOLDS_CM,
    n: int = 30000, seed: int = 0,
) -> FScore:
    """F-score of a predicted surface against the ground truth (AlignSDF/gSDF protocol).

    On the samples of :func:`chamfer_cm2` (same ``n`` and ``seed``): precision is the fraction of
    predicted points whose nearest ground-truth point is strictly closer than the threshold, recall
    the fraction of ground-truth points strictly closer than the threshold to the prediction, and
    ``F = 2 P R / (P + R)`` (0 when ``P + R = 0``).

    Presets: hands at ``HAND_THRESHOLDS_CM = (0.1, 0.5)`` (``Fh@1``, ``Fh@5``, named in mm), objects
    at ``OBJECT_THRESHOLDS_CM = (0.5, 1.0)`` (``Fo@5``, ``Fo@10``).

    Args:
        mesh_a: prediction, metres (a mesh or an ``(N, 3)`` point set, see :func:`chamfer_cm2`).
        mesh_b: ground truth, same forms.
        thresholds_cm: one threshold or a sequence, in cm.
        n: samples per mesh surface.
        seed: sampling seed (independent streams per surface, as in :func:`chamfer_cm2`).

    Returns:
        :class:`FScore`; ``result[0.5]`` is F at 0.5 cm, ``result.precision`` and ``result.recall``
        hold P and R, all fractions in [0, 1].
    """
    thr = _thresholds(thresholds_cm, "thresholds_cm")
    a, b = _sample_pair(mesh_a, mesh_b, n, seed)
    d_ab, d_ba = _nn_distances(a, b)
    return _fscore_from_distances(d_ab, d_ba, thr)


# --------------------------------------------------------------------------- FreiHAND vertex F-score


def _batched_points(x, name: str) -> np.ndarray:
    p = _to_numpy(x, name, np.float64)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] == 0 or p.shape[1] == 0:
        raise ValueError(f"{name}: expected shape (V, 3) or (B, V, 3) with B, V >= 1, got {tuple(np.shape(x))}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name}: contains NaN or inf values")
    return p


def _similarity_align(src: np.ndarray, dst: np.ndarray, allow_reflection: bool) -> np.ndarray:
    """``src`` (V, 3) after the least-squares similarity transform onto ``dst`` (Umeyama 1991)."""
    a = kabsch_umeyama(torch.from_numpy(src)[None], torch.from_numpy(dst)[None], with_scale=True,
                       allow_reflection=allow_reflection)
    return a.apply(torch.from_numpy(src)[None])[0].numpy()


def freihand_vertex_fscore(
    pred_verts, gt_verts, thresholds_mm: float | Sequence[float] = FREIHAND_THRESHOLDS_MM,
    align: bool = False, allow_reflection: bool = True,
) -> FScore:
    """FreiHAND's mesh F-score on the hand vertices themselves (Zimmermann et al., ICCV 2019).

    The vertices are the point sets (no surface resampling); distances in mm, strict ``<``,
    ``F = 2 P R / (P + R)``. F, P and R are computed per sample and averaged over the batch, as the
    FreiHAND evaluation averages over the test set. FreiHAND's own script swaps the names of
    precision and recall; F is symmetric in them, so F is unaffected, and here precision is the
    prediction -> ground-truth fraction.

    Args:
        pred_verts: (V, 3) or (B, V, 3), metres (V = 778 for MANO). Ground-truth correspondences are
            used only by ``align``.
        gt_verts: same shape, metres.
        thresholds_mm: thresholds in mm (FreiHAND: 5 and 15).
        align: if True, each prediction is first aligned onto its ground truth by the least-squares
            similarity transform (scale, rotation, translation; FreiHAND aligns vertices this way,
            separately from joints). If False the input is taken as already aligned.
        allow_reflection: with ``align``, allow an improper orthogonal matrix (FreiHAND's script uses
            ``scipy.linalg.orthogonal_procrustes``, which allows it); False forces a rotation.

    Returns:
        :class:`FScore` keyed by threshold in mm, batch means, fractions in [0, 1].
    """
    pred = _batched_points(pred_verts, "pred_verts")
    gt = _batched_points(gt_verts, "gt_verts")
    if pred.shape != gt.shape:
        raise ValueError(f"pred_verts and gt_verts: shapes differ, {pred.shape} vs {gt.shape}")
    thr = _thresholds(thresholds_mm, "thresholds_mm")
    per_sample = []
    for p, g in zip(pred, gt):
        if align:
            p = _similarity_align(p, g, allow_reflection)
        d_pg, d_gp = _nn_distances(p * M_TO_MM, g * M_TO_MM)
        per_sample.append(_fscore_from_distances(d_pg, d_gp, thr))
    mean = lambda key: {t: float(np.mean([getattr(s, key)[t] for s in per_sample])) for t in thr}  # noqa: E731
    return FScore(f=mean("f"), precision=mean("precision"), recall=mean("recall"))


# --------------------------------------------------------------------------- joint, centre, corners


def _paired(pred, gt, name: str, shape_hint: str, last: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    p = _to_numpy(pred, f"pred {name}", np.float64)
    g = _to_numpy(gt, f"gt {name}", np.float64)
    k = len(last)
    for arr, who in ((p, "pred"), (g, "gt")):
        if arr.ndim < k or tuple(arr.shape[arr.ndim - k:]) != last or arr.size == 0:
            raise ValueError(f"{who} {name}: expected shape {shape_hint}, got {tuple(arr.shape)}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{who} {name}: contains NaN or inf values")
    if p.shape != g.shape:
        raise ValueError(f"pred and gt {name}: shapes differ, {tuple(p.shape)} vs {tuple(g.shape)}")
    return p, g


def joint_error_cm(pred, gt) -> float:
    """Mean Euclidean joint error ``Eh`` in cm (AlignSDF/gSDF hand-pose error, no alignment).

    Args:
        pred: (..., J, 3) predicted joints, metres (e.g. (B, 21, 3)).
        gt: same shape, metres.

    Returns:
        mean over all joints and samples of ``|pred - gt|``, in cm.
    """
    p, g = _paired(pred, gt, "joints", "(..., J, 3)", (3,))
    return float(np.linalg.norm(p - g, axis=-1).mean() * M_TO_CM)


def object_center_error_cm(pred_center, gt_center) -> float:
    """Object centre error ``Eo`` in cm: the mean Euclidean distance of the centres (AlignSDF/gSDF).

    Args:
        pred_center: (3,) or (B, 3), metres.
        gt_center: same shape, metres.
    """
    p, g = _paired(pred_center, gt_center, "centers", "(3,) or (B, 3)", (3,))
    if p.ndim > 2:
        raise ValueError(f"pred centers: expected shape (3,) or (B, 3), got {tuple(p.shape)}")
    return float(np.linalg.norm(p - g, axis=-1).mean() * M_TO_CM)


def box_corner_error_cm(pred_corners, gt_corners) -> float:
    """Mean corner error of the 8-corner object bounding box, in cm.

    The corners must be in corresponding order; the error is the mean over samples and the 8
    corners of the Euclidean distance.

    Args:
        pred_corners: (8, 3) or (B, 8, 3), metres.
        gt_corners: same shape, metres.
    """
    p, g = _paired(pred_corners, gt_corners, "corners", "(8, 3) or (B, 8, 3)", (8, 3))
    if p.ndim > 3:
        raise ValueError(f"pred corners: expected shape (8, 3) or (B, 8, 3), got {tuple(p.shape)}")
    return float(np.linalg.norm(p - g, axis=-1).mean() * M_TO_CM)
