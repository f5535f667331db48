"""Hand-object interaction metrics: contact ratio, penetration depth and intersection volume.

Protocol (Table 4 of the Sensors 2026 RGB-D paper and the interaction analysis of Qu et al., ICCV
2023; the measures follow ObMan, Hasson et al., CVPR 2019, and its successors):

- Contact ratio ``Cr`` in %: a sample is in contact when the minimum signed distance of its hand
  vertices to the object surface is ``<= 0``; the percentage of samples in contact.
- Penetration depth ``Pd`` in cm: the largest depth of a hand vertex inside the object,
  ``max(-sd)`` over the vertices with ``sd < 0``; 0 when no vertex is inside.
- Intersection volume ``Iv`` in cm^3: the points of a ``0.5`` cm grid over the overlap of the two
  bounding boxes, starting one cell below it (gSDF's lattice), that lie inside both meshes (signed
  distance ``< 0`` to each), times the cell volume.

Signed distances are exact point-to-triangle distances from libigl (``igl.signed_distance``, AABB
tree), negative inside. For a closed mesh the sign comes from the angle-weighted pseudonormal of the
closest feature (Baerentzen & Aanaes 2005), which is exact for a watertight, consistently oriented
mesh and undefined otherwise: an open mesh has no inside. Such a mesh raises ``ValueError`` unless
the caller passes ``allow_open=True``; then the sign comes from the exact generalised winding
number ``w`` (Jacobson et al., SIGGRAPH 2013): inside where ``|w| > 0.5``. That is robust for a
nearly closed surface (e.g. MANO's open wrist) and meaningless for a true open sheet. A closed mesh
whose faces all point inwards (negative volume) is flipped, so inside stays inside.

Inputs are in metres; metrics return Python floats in the unit their name states.
"""

from __future__ import annotations

import igl
import numpy as np
import torch
import trimesh
from torch import Tensor

from .mesh import as_numpy_mesh, check_points

__all__ = [
    "signed_distance", "in_contact", "contact_ratio", "penetration_depth_cm", "intersection_volume_cm3", "IV_GRIDS",
]

M_TO_CM = 100.0


def _is_closed_and_oriented(faces: np.ndarray, n_vertices: int) -> bool:
    """Every directed edge used once and its reverse used once (same test as ``geometry.is_watertight``).

    Sorted int64 edge keys instead of ``np.unique`` over rows: about 10x faster on 20k faces.
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0)
    if (e[:, 0] == e[:, 1]).any():
        return False
    key = np.sort(e[:, 0] * n_vertices + e[:, 1])
    if (np.diff(key) == 0).any():
        return False
    rev = np.sort(e[:, 1] * n_vertices + e[:, 0])
    return bool(np.array_equal(key, rev))


class _SignedMesh:
    """A validated mesh ready for signed-distance queries (oriented outwards, sign method chosen)."""

    def __init__(self, mesh, name: str, allow_open: bool):
        v, f = as_numpy_mesh(mesh, name)
        self.closed = _is_closed_and_oriented(f, len(v))
        if not self.closed and not allow_open:
            raise ValueError(
                f"{name}: the mesh is not watertight (closed and consistently oriented), so inside and "
                "outside are undefined and signed distances would have arbitrary signs. Fix: repair it "
                "(merge duplicate vertices, fill holes, fix winding, e.g. trimesh's merge_vertices, "
                "repair.fill_holes, repair.fix_winding; close MANO's wrist), or pass allow_open=True "
                "to take the sign from the generalised winding number (inside where |w| > 0.5)."
            )
        if self.closed:
            volume = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0
            if volume == 0:
                raise ValueError(f"{name}: the closed mesh encloses zero volume; inside is undefined")
            if volume < 0:  # inside-out but consistent: flip so pseudonormals point outwards
                f = np.ascontiguousarray(f[:, ::-1])
        self.vertices, self.faces = v, f
        self.lo, self.hi = v.min(0), v.max(0)

    def query(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (N,) in metres of ``points`` (N, 3) float64, negative inside."""
        if self.closed:
            sd = igl.signed_distance(points, self.vertices, self.faces, igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]
            return np.asarray(sd, dtype=np.float64)
        # libigl's winding-number mode scales the distance by (1 - 2w) rather than signing it, so
        # combine the exact unsigned distance with the exact winding number ourselves.
        d = np.abs(igl.signed_distance(points, self.vertices, self.faces, igl.SIGNED_DISTANCE_TYPE_UNSIGNED)[0])
        w = igl.winding_number(self.vertices, self.faces, points)
        return np.where(np.abs(w) > 0.5, -d, d)


def _object(obj, name: str, allow_open: bool) -> _SignedMesh:
    return obj if isinstance(obj, _SignedMesh) else _SignedMesh(obj, name, allow_open)


def signed_distance(points, obj_vertices, obj_faces, allow_open: bool = False):
    """Exact signed distance of points to a triangle mesh, negative inside (libigl).

    Args:
        points: (N, 3) query points, metres (numpy array or torch tensor).
        obj_vertices: (V, 3) mesh vertices, metres.
        obj_faces: (F, 3) integer triangle indices.
        allow_open: accept a mesh that is not watertight and sign by the generalised winding number
            (inside where ``|w| > 0.5``); see the module docstring.

    Returns:
        (N,) signed distances in metres, a torch tensor on ``points``' device and dtype if ``points``
        is a tensor, else a float64 numpy array.

    Raises:
        ValueError: bad shapes, NaN/inf, empty mesh, or a non-watertight mesh without ``allow_open``.
    """
    p = check_points(points, "points")
    sd = _SignedMesh((obj_vertices, obj_faces), "object mesh", allow_open).query(p)
    if isinstance(points, Tensor):
        return torch.as_tensor(sd, dtype=points.dtype if points.is_floating_point() else None).to(points.device)
    return sd


def in_contact(hand_vertices, obj, allow_open: bool = False) -> bool:
    """Is the hand touching or penetrating the object: ``min_v sd(v) <= 0`` over the hand vertices.

    Args:
        hand_vertices: (V, 3) hand vertices, metres (778 for MANO).
        obj: the object mesh, a ``trimesh.Trimesh`` or a ``(vertices (V, 3), faces (F, 3))`` pair, metres.
        allow_open: see :func:`signed_distance`.
    """
    p = check_points(hand_vertices, "hand_vertices")
    return bool(_object(obj, "object mesh", allow_open).query(p).min() <= 0.0)


def _is_single_mesh(x) -> bool:
    if isinstance(x, trimesh.Trimesh):
        return True
    return (isinstance(x, (tuple, list)) and len(x) == 2
            and all(isinstance(a, (np.ndarray, Tensor)) and a.ndim == 2 for a in x))


def contact_ratio(hand_vertices_list, object_meshes, allow_open: bool = False) -> float:
    """Contact ratio ``Cr`` in %: the share of samples whose hand touches or penetrates the object.

    A sample is in contact when the minimum signed distance of its hand vertices to its object is
    ``<= 0`` (:func:`in_contact`).

    Args:
        hand_vertices_list: B hand vertex sets, a sequence of (V, 3) arrays or a (B, V, 3) array or
            tensor, metres.
        object_meshes: a sequence of B object meshes (``trimesh.Trimesh`` or ``(vertices, faces)``
            pairs, metres), or a single mesh shared by all samples.
        allow_open: see :func:`signed_distance`.

    Returns:
        percentage in [0, 100].
    """
    if isinstance(hand_vertices_list, (np.ndarray, Tensor)):
        if hand_vertices_list.ndim != 3:
            raise ValueError(f"hand_vertices_list: expected shape (B, V, 3), got {tuple(hand_vertices_list.shape)}")
    hands = list(hand_vertices_list)
    if len(hands) == 0:
        raise ValueError("hand_vertices_list: expected at least one sample, got 0")
    if _is_single_mesh(object_meshes):
        shared = _SignedMesh(object_meshes, "object mesh", allow_open)
        objects = [shared] * len(hands)
    else:
        objects = list(object_meshes)
        if len(objects) != len(hands):
            raise ValueError(f"object_meshes: expected {len(hands)} meshes (one per sample), got {len(objects)}")
    hits = [in_contact(h, o, allow_open) for h, o in zip(hands, objects)]
    return 100.0 * float(np.mean(hits))


def penetration_depth_cm(hand_vertices, obj, allow_open: bool = False) -> float:
    """Penetration depth ``Pd`` in cm: the largest depth of a hand vertex inside the object.

    ``max(-sd(v))`` over the hand vertices ``v`` with ``sd(v) < 0``; 0 when none is inside. Benchmark
    tables report the mean over samples.

    Args:
        hand_vertices: (V, 3) hand vertices, metres.
        obj: the object mesh (``trimesh.Trimesh`` or ``(vertices, faces)`` pair), metres.
        allow_open: see :func:`signed_distance`.
    """
    p = check_points(hand_vertices, "hand_vertices")
    sd = _object(obj, "object mesh", allow_open).query(p)
    inside = sd < 0
    return float(-sd[inside].min() * M_TO_CM) if inside.any() else 0.0


IV_GRIDS: tuple[str, ...] = ("protocol", "centred")
"""Grid placements of :func:`intersection_volume_cm3`."""


def _iv_lattice(lo: np.ndarray, hi: np.ndarray, h: float, grid: str) -> list[np.ndarray]:
    """Per-axis coordinates (metres) of the points counted by :func:`intersection_volume_cm3`."""
    if grid == "protocol":
        # gSDF's uniform_box_sampling: points every h from one cell below the overlap's lower
        # corner, int(extent / h) + 1 of them over the padded extent (hi + h) - (lo - h).
        # The coordinates are float32 running sums, as gSDF builds them, so the same points are tested.
        start = lo - h
        counts = np.floor(((hi + h) - start) / h).astype(np.int64) + 1
        steps = [np.full(int(counts[i]), np.float32(h), dtype=np.float32) for i in range(3)]
        for i in range(3):
            steps[i][0] = np.float32(start[i])
        return [np.cumsum(steps[i], dtype=np.float32).astype(np.float64) for i in range(3)]
    start = lo - h  # padded lower corner; cell centres at start + (k + 1/2) h
    counts = np.ceil((hi + h - start) / h).astype(np.int64)
    return [start[i] + (np.arange(counts[i]) + 0.5) * h for i in range(3)]


def intersection_volume_cm3(
    hand_mesh, obj_mesh, voxel_cm: float = 0.5, allow_open: bool = False, max_voxels: int = 20_000_000,
    grid: str = "protocol",
) -> float:
    """Intersection volume ``Iv`` in cm^3 of the hand and object meshes, by counting grid points.

    A grid of spacing ``h = voxel_cm`` covers the overlap ``[lo, hi]`` of the two axis-aligned
    bounding boxes; a point counts when its signed distance to both meshes is ``< 0``, and the
    volume is the count times ``h ** 3``. When the boxes do not overlap the volume is 0.

    Grid placements:
        ``"protocol"`` (default): the lattice of gSDF's contact evaluation (Chen et al., CVPR 2023,
            ``tools/eval_contact.py``), which the RGB-D paper's Table 4 follows: points at ``lo - h + k h``
            for ``k = 0 .. floor((hi - lo + 2 h) / h)`` on each axis, so the first lies one cell
            below the overlap's lower corner, with the coordinates built as gSDF builds them (float32
            running sums, so the same points are tested; exact float64 positions would move
            some by a few nanometres and, on these meshes, flip one or two of them). gSDF also
            reports 0 for a frame whose hand vertices are all outside the object, a gate that
            the benchmark evaluators apply (``hoikit.metrics.evaluate``, ``rgbd_recon``), not
            this function.
        ``"centred"``: the centres of the cells of edge ``h`` that tile the overlap padded by one
            cell, the first half a cell below the overlap's lower corner (half a cell away from
            the protocol's lattice). For a box-shaped intersection of edges ``L_i`` aligned with
            the grid, each axis then holds ``round(L_i / h)`` counted centres, so the result lies
            within ``[prod(L_i - h/2), prod(L_i + h/2)]`` and is exact when each ``L_i`` is a
            multiple of ``h``; the protocol's lattice puts points on such faces instead.

    For a smooth intersection of area ``A`` either grid's error is below ``sqrt(3) A h``, the
    volume of the band of cells that straddle its boundary.

    Args:
        hand_mesh: the hand mesh (``trimesh.Trimesh`` or ``(vertices, faces)`` pair), metres. Must be
            closed; MANO's mesh is open at the wrist, so close it or pass ``allow_open=True``.
        obj_mesh: the object mesh, same forms, metres.
        voxel_cm: grid spacing in cm (the protocol's 0.5).
        allow_open: applies to both meshes; see :func:`signed_distance`.
        max_voxels: refuse grids larger than this (usually inputs in mm or cm instead of metres).
        grid: ``"protocol"`` or ``"centred"``, see above.

    Returns:
        intersection volume in cm^3.
    """
    if not (isinstance(voxel_cm, (int, float, np.floating)) and np.isfinite(voxel_cm) and voxel_cm > 0):
        raise ValueError(f"voxel_cm: expected a positive finite voxel size in cm, got {voxel_cm!r}")
    if grid not in IV_GRIDS:
        raise ValueError(f"grid: expected one of {IV_GRIDS}, got {grid!r}")
    hand = _object(hand_mesh, "hand mesh", allow_open)
    obj = _object(obj_mesh, "object mesh", allow_open)
    lo, hi = np.maximum(hand.lo, obj.lo), np.minimum(hand.hi, obj.hi)
    if (hi <= lo).any():  # disjoint or touching boxes (gSDF: 0 unless the overlap is strict on every axis)
        return 0.0
    h = float(voxel_cm) / M_TO_CM
    axes = _iv_lattice(lo, hi, h, grid)
    total = int(np.prod([len(a) for a in axes]))
    if total > max_voxels:
        raise ValueError(
            f"intersection_volume_cm3: the grid would hold {total} voxels (> max_voxels={max_voxels}); "
            "are the meshes in metres? Raise voxel_cm or max_voxels if this is intended."
        )
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    in_hand = hand.query(points) < 0
    if not in_hand.any():
        return 0.0
    in_both = obj.query(points[in_hand]) < 0
    return float(in_both.sum()) * float(voxel_cm) ** 3
