"""Exact signed distance to a closed triangle mesh, with the distance tree built once and reused.

:class:`MeshSDF` builds libigl's AABB tree and the angle-weighted pseudo-normals of a mesh once,
then answers any number of queries: the distance and closest point from the tree, the sign from
the pseudo-normal of the closest feature (face, edge or vertex; Baerentzen & Aanaes, "Signed
distance computation using the angle weighted pseudonormal", IEEE TVCG 2005), exact for a closed,
consistently oriented mesh and equal to ``igl.signed_distance`` with its pseudo-normal or
winding-number sign. A mesh with zero-area faces (possible for files) has no pseudo-normal there
and takes the fast winding number sign instead (Barill et al. 2018).

It is numpy (float64) rather than torch: the data engine, the metrics and the meshers query it on
the CPU, many times per mesh (a grasp's collision checks, SDF training samples, contact labels).
"""

from __future__ import annotations

import igl
import numpy as np

__all__ = ["MeshSDF"]


class MeshSDF:
    """Signed distance queries of one closed mesh (negative inside), tree and normals cached.

    Args:
        vertices: (V, 3) vertices, metres (any unit: distances come back in it).
        faces: (F, 3) int triangles, outward oriented (counter-clockwise seen from outside).

    Raises:
        ValueError: wrong shapes, non-finite vertices or out-of-range face indices.
    """

    def __init__(self, vertices, faces):
        v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64))
        f = np.ascontiguousarray(np.asarray(faces, dtype=np.int64))
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise ValueError(f"vertices must have shape (V, 3) with V > 0, got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(f"faces must have shape (F, 3) with F > 0, got {f.shape}")
        if not np.isfinite(v).all():
            raise ValueError("vertices contain NaN or inf")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"faces index vertices in [{f.min()}, {f.max()}], expected [0, {len(v)})")
        self.vertices, self.faces = v, f
        self.tree = igl.AABB()
        self.tree.init(v, f)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross = np.cross(b - a, c - a)
        fn = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-300)
        # Edge pseudo-normal of local edge e (corner e -> e + 1) of each face: n_f + n_twin.
        d = np.stack([f, np.roll(f, -1, axis=1)], -1).reshape(-1, 2)
        n = len(v) + 1
        key, twin_key = d[:, 0] * n + d[:, 1], d[:, 1] * n + d[:, 0]
        order = np.argsort(key)
        pos = np.clip(np.searchsorted(key, twin_key, sorter=order), 0, len(key) - 1)
        twin = order[pos]
        has_twin = key[twin] == twin_key  # open meshes: a border edge takes its face's normal
        en = fn.repeat(3, 0) + np.where(has_twin[:, None], fn[twin // 3], fn.repeat(3, 0))
        self._fn, self._en = fn, en.reshape(-1, 3, 3)
        # Angle-weighted vertex pseudo-normals.
        tri = v[f]
        e1 = np.roll(tri, -1, axis=1) - tri
        e2 = np.roll(tri, 1, axis=1) - tri
        cosang = np.einsum("fki,fki->fk", e1, e2) / np.maximum(
            np.linalg.norm(e1, axis=2) * np.linalg.norm(e2, axis=2), 1e-300)
        ang = np.arccos(np.clip(cosang, -1, 1))
        vn = np.zeros_like(v)
        np.add.at(vn, f.reshape(-1), (ang[..., None] * fn[:, None, :]).reshape(-1, 3))
        self._vn = vn
        ext2 = float(np.ptp(v, axis=0).max()) ** 2
        self.degenerate = bool((0.5 * np.linalg.norm(cross, axis=1) <= 1e-14 * ext2).any())

    def __getstate__(self) -> dict:  # the igl tree does not pickle: rebuilt on unpickling
        return {"vertices": self.vertices, "faces": self.faces}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["vertices"], state["faces"])

    @staticmethod
    def _points(points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("points contain NaN or inf")
        return np.ascontiguousarray(p)

    def closest_points(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact signed distance, closest surface point and its face, for each query point.

        Args:
            points: (N, 3), the mesh's frame and unit.

        Returns:
            ``(sdf (N,) float64, negative inside; closest (N, 3) float64; face (N,) int64)``.
        """
        p = self._points(points)
        if len(p) == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64)
        v, f = self.vertices, self.faces
        d2, idx, cp = self.tree.squared_distance(v, f, p)
        idx = np.asarray(idx, dtype=np.int64)
        if self.degenerate:
            w = igl.fast_winding_number(v, f, p)
            return np.sqrt(d2) * np.where(w > 0.5, -1.0, 1.0), cp, idx
        tri = v[f[idx]]
        e0, e1, r = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], cp - tri[:, 0]
        d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
        d20, d21 = (r * e0).sum(1), (r * e1).sum(1)
        den = np.maximum(d00 * d11 - d01 * d01, 1e-300)
        bv = (d11 * d20 - d01 * d21) / den
        bw = (d00 * d21 - d01 * d20) / den
        zero = np.stack([1 - bv - bw, bv, bw], 1) < 1e-9
        nz = zero.sum(1)
        nrm = self._fn[idx].copy()
        on_edge = nz == 1
        if on_edge.any():
            k = np.argmax(zero[on_edge], axis=1)  # the vertex opposite the edge
            nrm[on_edge] = self._en[idx[on_edge], (k + 1) % 3]
        on_vert = nz >= 2
        if on_vert.any():
            j = np.argmax(~zero[on_vert], axis=1)
            nrm[on_vert] = self._vn[f[idx[on_vert], j]]
        side = np.einsum("ij,ij->i", p - cp, nrm)
        return np.sqrt(d2) * np.where(side < 0, -1.0, 1.0), cp, idx

    def __call__(self, points) -> np.ndarray:
        """(N,) float64 exact signed distance of points (N, 3), negative inside."""
        return self.closest_points(points)[0]

    def winding_sdf(self, points) -> np.ndarray:
        """(N,) the same distance with the fast winding number sign (the robust reference for
        imperfect meshes)."""
        p = self._points(points)
        if len(p) == 0:
            return np.zeros(0)
        d2, _, _ = self.tree.squared_distance(self.vertices, self.faces, p)
        w = igl.fast_winding_number(self.vertices, self.faces, p)
        return np.sqrt(d2) * np.where(w > 0.5, -1.0, 1.0)
