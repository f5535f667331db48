"""Triangle meshes of implicit surfaces: dense and coarse-to-fine marching cubes.

The Sensors 2026 RGB-D paper (Sec. 3.3) extracts the hand and object meshes from their SDF decoders
with marching cubes (Lorensen & Cline, SIGGRAPH 1987; scikit-image's Lewiner et al. 2003 variant) on
a 128^3 grid. :func:`marching_cubes_dense` evaluates every grid point.
:func:`marching_cubes_coarse_to_fine` evaluates a coarse grid and refines, level by level, only the
cells that may hold the surface -- the multiresolution extraction of Occupancy Networks (MISE,
Mescheder et al., CVPR 2019) with an SDF's distance bound as the refinement test -- and gives the
same mesh for a fraction of the evaluations.

Grid convention (DeepSDF's ``create_mesh``, Park et al. CVPR 2019): ``resolution`` points per axis
from ``lo`` to ``hi`` inclusive, spacing ``(hi - lo) / (resolution - 1)``. Vertices are returned in
world coordinates (float64) and faces are oriented with outward normals for an SDF that is
negative inside (counter-clockwise seen from outside, the :mod:`hoikit.geometry.mesh` convention).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch import Tensor

__all__ = ["IsoSurface", "marching_cubes_dense", "marching_cubes_coarse_to_fine", "grid_points"]

SDFFunction = Callable[[Tensor], Tensor]


@dataclass
class IsoSurface:
    """A mesh extracted from an implicit function.

    Attributes:
        vertices: (V, 3) float64 numpy array, world coordinates (metres for hoikit's SDFs).
        faces: (F, 3) int64 numpy array, outward normals for an SDF negative inside.
        n_evaluations: how many points ``sdf_fn`` was evaluated at.
        resolution: grid points per axis.
        empty: True when the function does not cross ``level`` on the grid (no surface); then
            ``vertices`` and ``faces`` have 0 rows.
    """

    vertices: np.ndarray
    faces: np.ndarray
    n_evaluations: int
    resolution: int
    empty: bool = False


# ----------------------------------------------------------------------------- helpers


def _bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    b = np.asarray(bounds.detach().cpu() if isinstance(bounds, Tensor) else bounds, dtype=np.float64)
    if b.shape != (2, 3):
        raise ValueError(f"bounds: expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] of shape (2, 3), got {b.shape}")
    if not np.isfinite(b).all() or not (b[1] > b[0]).all():
        raise ValueError(f"bounds: need finite values with max > min on every axis, got {b.tolist()}")
    return b[0], b[1]


def _check_resolution(resolution, minimum: int) -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < minimum:
        raise ValueError(f"resolution: expected an integer >= {minimum} (grid points per axis), got {resolution!r}")
    return int(resolution)


def grid_points(bounds, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Axis coordinates of the grid: ``(lo + i * spacing)`` for ``i < resolution``.

    Returns:
        ``(axes (3, resolution) float64, spacing (3,) float64)``.
    """
    lo, hi = _bounds(bounds)
    resolution = _check_resolution(resolution, 2)
    spacing = (hi - lo) / (resolution - 1)
    axes = lo[:, None] + np.arange(resolution)[None, :] * spacing[:, None]
    axes[:, -1] = hi
    return axes, spacing


class _Evaluator:
    """Calls ``sdf_fn`` on (N, 3) float64 points in chunks, without gradients; counts evaluations."""

    def __init__(self, sdf_fn: SDFFunction, chunk: int, device, dtype: torch.dtype):
        if not callable(sdf_fn):
            raise ValueError(f"sdf_fn: expected a callable (N, 3) tensor -> (N,) tensor, got {type(sdf_fn).__name__}")
        if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise ValueError(f"chunk: expected a positive integer, got {chunk!r}")
        self.fn, self.chunk, self.device, self.dtype = sdf_fn, int(chunk), device, dtype
        self.count = 0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        out = np.empty(len(points), dtype=np.float64)
        with torch.no_grad():
            for s in range(0, len(points), self.chunk):
                p = torch.as_tensor(points[s:s + self.chunk], dtype=self.dtype, device=self.device)
                v = self.fn(p)
                v = v.detach().cpu().numpy() if isinstance(v, Tensor) else np.asarray(v)
                v = np.asarray(v, dtype=np.float64)
                if v.shape not in ((len(p),), (len(p), 1)):
                    raise ValueError(f"sdf_fn: expected {len(p)} values of shape ({len(p)},) for {len(p)} points, got {v.shape}")
                out[s:s + len(p)] = v.reshape(-1)
        if not np.isfinite(out).all():
            raise ValueError(
                f"sdf_fn returned {int((~np.isfinite(out)).sum())} NaN/inf values; check the network input "
                "(points in its expected frame and scale) or the checkpoint"
            )
        self.count += len(points)
        return out


def _extract(volume: np.ndarray, lo: np.ndarray, spacing: np.ndarray, level: float, n_eval: int,
             resolution: int, mask: np.ndarray | None = None) -> IsoSurface:
    try:
        from skimage import measure
    except ImportError as e:  # pragma: no cover - scikit-image is a declared dependency of this feature
        raise ImportError("marching cubes needs scikit-image: pip install scikit-image") from e
    if not volume.min() < level < volume.max():
        return IsoSurface(np.zeros((0, 3)), np.zeros((0, 3), np.int64), n_eval, resolution, empty=True)
    verts, faces, _, _ = measure.marching_cubes(
        volume, level=level, spacing=tuple(spacing), allow_degenerate=False, mask=mask,
    )
    if len(faces) == 0:
        return IsoSurface(np.zeros((0, 3)), np.zeros((0, 3), np.int64), n_eval, resolution, empty=True)
    # scikit-image's default ("descent") winding is counter-clockwise seen from the side of larger
    # values: outward for an SDF negative inside (checked by the tests with a sphere's volume)
    faces = np.ascontiguousarray(faces.astype(np.int64))
    return IsoSurface(verts.astype(np.float64) + lo, faces, n_eval, resolution)


# ----------------------------------------------------------------------------- dense


def marching_cubes_dense(
    sdf_fn: SDFFunction, bounds, resolution: int = 128, level: float = 0.0, chunk: int = 262_144,
    device="cpu", dtype: torch.dtype = torch.float32,
) -> IsoSurface:
    """Marching cubes on every point of a ``resolution^3`` grid (the reference extraction).

    Args:
        sdf_fn: (N, 3) tensor of points -> (N,) tensor of signed distances (negative inside).
        bounds: ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (2, 3), world units.
        resolution: grid points per axis (128 in the RGB-D paper).
        level: the iso-value.
        chunk: points per ``sdf_fn`` call.
        device, dtype: of the point tensors passed to ``sdf_fn``.

    Returns:
        :class:`IsoSurface` with ``n_evaluations = resolution ** 3``.
    """
    axes, spacing = grid_points(bounds, resolution)
    ev = _Evaluator(sdf_fn, chunk, device, dtype)
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    vol = ev(pts).reshape(resolution, resolution, resolution) - float(level)
    return _extract(vol, axes[:, 0], spacing, 0.0, ev.count, resolution)


# ----------------------------------------------------------------------------- coarse to fine


def _level_indices(resolution: int, stride: int) -> np.ndarray:
    """Grid indices of a level: multiples of ``stride`` plus the last index (so the grid closes)."""
    idx = np.arange(0, resolution, stride)
    return idx if idx[-1] == resolution - 1 else np.append(idx, resolution - 1)


def _cell_of(fine: np.ndarray, coarse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each fine index, the coarse cells containing it: (left, right); equal inside a cell."""
    right = np.clip(np.searchsorted(coarse, fine, side="right") - 1, 0, len(coarse) - 2)
    on_line = np.isin(fine, coarse)
    left = np.where(on_line & (fine > 0), np.clip(np.searchsorted(coarse, fine) - 1, 0, len(coarse) - 2), right)
    return left, right


def _upsample_axis(vol: np.ndarray, coarse: np.ndarray, fine: np.ndarray, axis: int) -> np.ndarray:
    """Linear interpolation along ``axis`` from the ``coarse`` index set to the ``fine`` one."""
    k = np.clip(np.searchsorted(coarse, fine, side="right") - 1, 0, len(coarse) - 2)
    w = (fine - coarse[k]) / (coarse[k + 1] - coarse[k])
    shape = [1, 1, 1]
    shape[axis] = -1
    w = w.reshape(shape)
    return np.take(vol, k, axis) * (1.0 - w) + np.take(vol, k + 1, axis) * w


_OFFSETS = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]


def _active_cells(vol: np.ndarray, exact: np.ndarray, idx: np.ndarray, spacing: np.ndarray, band: float) -> np.ndarray:
    """Cells (n-1)^3 of a level to refine: exact corners, and a sign change, or neither the largest
    corner |f| reaches band * diagonal nor the smallest band * diagonal / 2."""
    n = len(idx)
    cmin = cmax = None
    ok = None
    for i, j, k in _OFFSETS:
        c = vol[i:n - 1 + i, j:n - 1 + j, k:n - 1 + k]
        e = exact[i:n - 1 + i, j:n - 1 + j, k:n - 1 + k]
        cmin = c if cmin is None else np.minimum(cmin, c)
        cmax = c if cmax is None else np.maximum(cmax, c)
        ok = e if ok is None else ok & e
    amax = np.maximum(cmax, -cmin)  # without a sign change: the largest corner |f|
    amin = np.minimum(np.abs(cmax), np.abs(cmin))  # and the smallest
    span2 = (np.diff(idx) * 1.0) ** 2
    diag = np.sqrt(span2[:, None, None] * spacing[0] ** 2 + span2[None, :, None] * spacing[1] ** 2
                   + span2[None, None, :] * spacing[2] ** 2)
    near = (amax < band * diag) & (amin < 0.5 * band * diag)
    return ok & (((cmax > 0) & (cmin <= 0)) | near)


def marching_cubes_coarse_to_fine(
    sdf_fn: SDFFunction, bounds, resolution: int = 128, base: int = 16, level: float = 0.0, band: float = 1.0,
    chunk: int = 262_144, device="cpu", dtype: torch.dtype = torch.float32,
) -> IsoSurface:
    """Marching cubes with the SDF evaluated only near the surface, refined level by level.

    Levels use the grid indices that are multiples of a stride ``s`` (plus the last index), from
    ``s0 = 2^round(log2((resolution - 1) / base))`` down to 1, so each level's cells nest in the
    previous level's. The coarsest grid is evaluated entirely. A cell of a level is refined when
    its eight corner values are exact and either differ in sign (about ``level``) or the surface
    may still pass through it (the test below); the points of the next
    level inside refined cells are evaluated, and every other point gets the linear interpolation of
    the coarser level, which has the sign of the cell it lies in. Marching cubes then runs on the
    full-resolution grid, restricted to the refined region.

    Guarantee: let ``f`` be ``band``-Lipschitz (an exact SDF is 1-Lipschitz) and ``D`` a cell's
    diagonal. Every point of the cell lies within ``D`` of each corner and within ``D / 2`` of the
    nearest one, so the surface cannot cross a cell whose corners share a sign and whose largest
    ``|f(c)|`` is at least ``band * D`` or whose smallest is at least ``band * D / 2``; such a cell
    is left unrefined. Every full-resolution cell the surface crosses then has its eight corners
    evaluated exactly and the mesh equals :func:`marching_cubes_dense`'s. The second test is the
    one that prunes a truncated SDF: a decoder trained on SDF values clamped at ``delta`` (seed
    001's Eq. 12, DeepSDF's loss) reads about ``delta`` everywhere off the surface, so the first
    test never prunes a cell wider than ``delta / band``, the second one twice as wide. For a
    learned SDF that is not a distance function, raise ``band`` for margin.

    Args:
        sdf_fn: (N, 3) tensor of points -> (N,) tensor of signed distances (negative inside).
        bounds: (2, 3) ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``.
        resolution: grid points per axis of the final level (128 in the RGB-D paper), >= 3.
        base: about how many cells per axis the coarsest level has (16 or 32).
        level: the iso-value.
        band: refinement band in cell diagonals (the Lipschitz bound assumed).
        chunk: points per ``sdf_fn`` call.
        device, dtype: of the point tensors passed to ``sdf_fn``.

    Returns:
        :class:`IsoSurface`; ``n_evaluations`` counts the points evaluated over all levels.
    """
    axes, spacing = grid_points(bounds, _check_resolution(resolution, 3))
    if isinstance(base, bool) or not isinstance(base, (int, np.integer)) or base < 1:
        raise ValueError(f"base: expected a positive integer number of coarse cells per axis, got {base!r}")
    if not (isinstance(band, (int, float, np.floating)) and np.isfinite(band) and band > 0):
        raise ValueError(f"band: expected a positive number of cell diagonals, got {band!r}")
    level = float(level)
    ev = _Evaluator(sdf_fn, chunk, device, dtype)
    R = int(resolution)
    stride = 2 ** max(0, int(round(np.log2(max((R - 1) / base, 1.0)))))

    idx = _level_indices(R, stride)
    mesh = np.stack(np.meshgrid(*(axes[a][idx] for a in range(3)), indexing="ij"), -1)
    vol = ev(mesh.reshape(-1, 3)).reshape(len(idx), len(idx), len(idx)) - level
    exact = np.ones(vol.shape, dtype=bool)
    active = _active_cells(vol, exact, idx, spacing, band)
    while stride > 1:
        stride //= 2
        fine = _level_indices(R, stride)
        # interpolate everything (old points keep their values: weight 0 on the next one), then
        # overwrite the new points inside active cells with exact values
        up = vol
        for a in range(3):
            up = _upsample_axis(up, idx, fine, a)
        left, right = _cell_of(fine, idx)
        need = np.zeros((len(fine),) * 3, dtype=bool)
        for li in (left, right):
            for lj in (left, right):
                for lk in (left, right):
                    need |= active[np.ix_(li, lj, lk)]
        old = np.isin(fine, idx)
        was_exact = np.zeros_like(need)
        was_exact[np.ix_(old, old, old)] = exact
        todo = np.nonzero(need & ~was_exact)
        pts = np.stack([axes[a][fine[todo[a]]] for a in range(3)], 1)
        up[todo] = ev(pts) - level
        vol, idx, exact = up, fine, need | was_exact
        active = _active_cells(vol, exact, idx, spacing, band)
    # marching cubes only where the last level refined (every corner of an active cell unmasked)
    mask = np.zeros(vol.shape, dtype=bool)
    for i, j, k in _OFFSETS:
        mask[i:R - 1 + i, j:R - 1 + j, k:R - 1 + k] |= active
    return _extract(vol, axes[:, 0], spacing, 0.0, ev.count, R, mask=mask)
