"""Fast signed-distance look-ups of an object for grasp synthesis (helper of :mod:`.grasp`).

:class:`SDFGrid` samples the object's exact signed distance (libigl, angle-weighted pseudonormal
sign; Baerentzen & Aanaes 2005) once on a regular grid with cubic cells and answers later queries
by a trilinear blend of per-grid-point first-order models ``s(g) + grad(g) . (p - g)`` (exact on
planar pieces whatever the cell size). Only a shell of grid points around the surface is computed
exactly, in one libigl call; the others get ``+band`` or ``-band``, the side found by
flood-filling from the grid boundary (the exact shell is more than a cell thick, so the fill
cannot leak through it).

:class:`ObjectField` bundles the grid with what the grasp sampler needs per object (area-weighted
surface samples with face normals, the vertices for width look-ups), built once and cached.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import igl
import numpy as np
from scipy import ndimage

__all__ = ["SDFGrid", "ObjectField", "object_field", "exact_sdf"]

_PSEUDONORMAL = igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL


def exact_sdf(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Exact signed distance (N,) float64, metres, negative inside, of ``points`` (N, 3) to a closed mesh."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    return np.asarray(igl.signed_distance(p, vertices, faces, _PSEUDONORMAL)[0], dtype=np.float64)


@dataclass
class SDFGrid:
    """Trilinear signed-distance grid.

    Attributes:
        origin: (3,) position of grid point (0, 0, 0), metres.
        cell: edge of the cubic cells, metres.
        values: (nx, ny, nz) float64 rough signed distances at the grid points: ``+-band`` beyond
            the exact shell (0 inside it; the exact values are in ``table``).
        band: distance beyond which grid points are not computed exactly, metres.
        table: (nx * ny * nz, 4) float32, per grid point ``(grad, s - grad . g)``: the first-order model
            ``s(p) ~ grad . p + offset`` of the SDF around the grid point ``g`` (gradient
            ``sign (g - c) / |g - c|`` from the exact closest point ``c``; gradient 0 and offset ``+-band`` beyond the shell).
    """

    origin: np.ndarray
    cell: float
    values: np.ndarray
    band: float
    table: np.ndarray

    @classmethod
    def build(cls, vertices: np.ndarray, faces: np.ndarray, cell: float, pad: float, ring: int = 2, closest=None) -> SDFGrid:
        """Sample the exact SDF of a closed mesh on a grid covering its bounds padded by ``pad``.

        Only a shell of grid points is computed exactly (one query): the corners of the cells
        within one cell of a cell that holds a dense surface sample (spacing at most half a cell),
        which includes every grid point closer than half a cell to the surface. The other points'
        side (in or out) is found by flood fill from the grid boundary; those within ``ring``
        cells of the shell take the first-order model of their nearest shell point, the rest the
        constant ``+-band``, ``band = (ring + 0.5) cell``.

        Args:
            vertices: (V, 3) float64 mesh vertices, metres.
            faces: (F, 3) int64 triangles, outward oriented.
            cell: grid spacing, metres.
            pad: margin added to the bounding box on every side, metres (at least 2 cells).
            ring: cells beyond the shell that copy the model of their nearest shell point.
            closest: optional ``points (N, 3) -> (sdf (N,), closest point (N, 3), face (N,))`` exact
                query of the same mesh (e.g. :meth:`SynthObject.closest_points`, whose AABB tree is
                cached); default one libigl ``signed_distance`` call.
        """
        if not (cell > 0 and ring >= 0 and pad >= 2 * cell):
            raise ValueError(f"need cell > 0, ring >= 0, pad >= 2 cell; got cell={cell}, ring={ring}, pad={pad}")
        lo = vertices.min(0) - pad
        hi = vertices.max(0) + pad
        n = tuple(int(k) for k in np.ceil((hi - lo) / cell).astype(np.int64) + 1)
        samples = _dense_surface(vertices, faces, 0.5 * cell)
        occ = np.zeros(n, bool)
        k = np.clip(np.floor((samples - lo) / cell).astype(np.int64), 0, np.asarray(n) - 1)
        occ[k[:, 0], k[:, 1], k[:, 2]] = True
        # corners of the cells within one cell of a surface cell: index offsets -1 .. +2 per axis
        near = ndimage.binary_dilation(occ, structure=np.ones((3, 3, 3), bool), iterations=1)
        near[1:] |= near[:-1].copy()
        near[:, 1:] |= near[:, :-1].copy()
        near[:, :, 1:] |= near[:, :, :-1].copy()
        idx = np.flatnonzero(near.reshape(-1))
        ii = np.stack(np.unravel_index(idx, n), 1)
        pts = lo + ii * cell
        band = (ring + 0.5) * cell
        if closest is None:
            bound = 4.0 * cell  # > the farthest a shell point can be from the surface
            sd, _, cp, normal = igl.signed_distance(pts, vertices, faces, _PSEUDONORMAL, -bound, bound)
        else:
            sd, cp, face = closest(pts)
            tri = vertices[faces[np.asarray(face, dtype=np.int64)]]
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        sd = np.asarray(sd, dtype=np.float64)
        if not np.isfinite(sd).all():
            raise ValueError("SDF grid: a shell point came back unbounded; is the mesh degenerate?")
        d = pts - cp
        dn = np.linalg.norm(d, axis=1, keepdims=True)
        g = np.where(dn < 1e-9, normal, np.sign(sd)[:, None] * d / np.maximum(dn, 1e-30))
        g = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-30)
        # Side of the other grid points by flood fill from the boundary (the shell separates them).
        labels, _ = ndimage.label(~near)
        border = np.unique(np.concatenate([
            labels[0].ravel(), labels[-1].ravel(), labels[:, 0].ravel(), labels[:, -1].ravel(),
            labels[:, :, 0].ravel(), labels[:, :, -1].ravel()]))
        sign = np.where(np.isin(labels, border[border > 0]), 1.0, -1.0)
        # They take the first-order model of their nearest shell point within ``ring`` cells (the
        # plane of its closest surface point), farther ones a constant bound on their distance.
        dist, nearest = ndimage.distance_transform_edt(~near, return_indices=True)
        nearest_flat = np.ravel_multi_index(tuple(nearest), n).reshape(-1)
        table = np.zeros((int(np.prod(n)), 4))
        table[idx, :3] = g
        table[idx, 3] = sd - np.einsum("nd,nd->n", g, pts)
        dist = dist.reshape(-1)
        copy = (dist > 0) & (dist <= ring)
        table[copy] = table[nearest_flat[copy]]
        far = dist > ring
        table[far, 3] = sign.reshape(-1)[far] * band
        values = np.zeros(int(np.prod(n)))
        values[idx] = sd
        values[~near.reshape(-1)] = sign.reshape(-1)[~near.reshape(-1)] * band
        values = values.reshape(n)
        return cls(origin=lo, cell=float(cell), values=values, band=float(band), table=table.astype(np.float32))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Interpolated signed distance (...,) of ``points`` (..., 3), metres.

        Outside the grid the value at the nearest grid boundary point plus the distance to it (the
        grid is padded beyond the band, so such points are far from the object either way).
        """
        shape = points.shape[:-1]
        p = points.reshape(-1, 3)
        n = np.asarray(self.values.shape)
        uc = np.clip((p - self.origin) / self.cell, 0.0, n - 1.000001)
        i0 = uc.astype(np.int64)
        f = uc - i0
        sy, sz = n[1] * n[2], n[2]
        base = i0[:, 0] * sy + i0[:, 1] * sz + i0[:, 2]
        corners = np.array([0, 1, sz, sz + 1, sy, sy + 1, sy + sz, sy + sz + 1])
        C = self.table[base[:, None] + corners].reshape(-1, 2, 2, 2, 4)  # (N, x, y, z, model)
        C = C[:, 0] + (C[:, 1] - C[:, 0]) * f[:, 0, None, None, None]
        C = C[:, 0] + (C[:, 1] - C[:, 0]) * f[:, 1, None, None]
        M = C[:, 0] + (C[:, 1] - C[:, 0]) * f[:, 2, None]
        pc = self.origin + uc * self.cell
        out = (M[:, :3] * pc).sum(1) + M[:, 3]
        off = p - pc
        return (out + np.sqrt((off * off).sum(1))).reshape(shape)


def _dense_surface(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle (a barycentric lattice) no farther than ``spacing`` from any surface point."""
    tri = vertices[faces]
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1)
    sub = np.maximum(1, np.ceil(edge / spacing).astype(np.int64))
    out = [vertices]
    for m in np.unique(sub[sub > 1]):
        a, b = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = a + b <= m
        w = np.stack([a[keep], b[keep], m - a[keep] - b[keep]], 1) / m  # (L, 3)
        out.append(np.einsum("lk,fkd->fld", w, tri[sub == m]).reshape(-1, 3))
    return np.concatenate(out)


class ObjectField:
    """Per-object look-ups for grasp synthesis: SDF grid, surface sampler, vertices.

    Args:
        obj: an object with ``vertices (V, 3)``, ``faces (F, 3)`` (watertight, metres) and ``sdf``.
        cells: number of grid cells along the object's largest bounding-box side.
        min_cell, max_cell: bounds of the grid spacing, metres.
        pad: margin of the grid around the object, metres.
        ring: grid points up to this many cells beyond the exact shell copy a shell point's model.
    """

    def __init__(self, obj, cells: int = 16, min_cell: float = 0.004, max_cell: float = 0.006, pad: float = 0.012, ring: int = 2):
        v = np.ascontiguousarray(np.asarray(obj.vertices, dtype=np.float64))
        f = np.ascontiguousarray(np.asarray(obj.faces, dtype=np.int64))
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise ValueError(f"object vertices must be (V, 3) with V >= 4, got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
            raise ValueError(f"object faces must be (F, 3) with F >= 4, got {f.shape}")
        self.vertices, self.faces = v, f
        size = float((v.max(0) - v.min(0)).max())
        cell = float(np.clip(size / cells, min_cell, max_cell))
        closest = getattr(obj, "closest_points", None)
        self.grid = SDFGrid.build(v, f, cell, max(pad, 3 * cell), ring=ring, closest=closest if callable(closest) else None)
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(cross, axis=1)
        self.face_normals = cross / np.maximum(area, 1e-30)[:, None]
        self.cum_area = np.cumsum(area) / area.sum()
        self.samples = self.sample_surface(np.random.default_rng(0), 384)[0]
        self.centroid = self.samples.mean(0)
        self.size = size

    def sample_surface(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-uniform surface points (n, 3) and their face normals (n, 3)."""
        fi = np.minimum(np.searchsorted(self.cum_area, rng.random(n)), len(self.faces) - 1)
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], 1)
        tri = self.vertices[self.faces[fi]]
        return np.einsum("nk,nkd->nd", w, tri), self.face_normals[fi]


_CACHE: dict[int, tuple[weakref.ref, tuple, ObjectField]] = {}
#: Most objects whose fields are kept (a data engine's object pool is 64 by default; a field of a
#: 10 cm object takes about 1 MB). Entries also go when their object is garbage-collected.
_CACHE_SIZE = 256


def object_field(obj, **kwargs) -> ObjectField:
    """The :class:`ObjectField` of ``obj``, built once per object (a cache keyed by identity).

    The entry is reused while the object is alive and its ``vertices`` / ``faces`` arrays are the
    same objects as when it was built; it is dropped when the object is garbage-collected.
    """
    key = id(obj)
    sig = (id(obj.vertices), id(obj.faces), tuple(sorted(kwargs.items())))
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is obj and hit[1] == sig:
        return hit[2]
    field = ObjectField(obj, **kwargs)
    try:
        ref = weakref.ref(obj)
    except TypeError:  # objects without weak-reference support are not cached
        return field
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (ref, sig, field)
    weakref.finalize(obj, _drop, key, ref)
    return field


def _drop(key: int, ref: weakref.ref) -> None:
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is ref:
        del _CACHE[key]
