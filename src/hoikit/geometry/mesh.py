"""Triangle-mesh operations: normals, areas, edges, the uniform Laplacian, area-weighted sampling,
topology checks, decimation.

Vertices are ``(B, V, 3)`` (or ``(V, 3)``) float tensors, faces ``(F, 3)`` int64 with
counter-clockwise winding seen from outside (outward normals).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "face_normals",
    "face_areas",
    "vertex_normals",
    "mesh_edges",
    "uniform_laplacian",
    "sample_surface",
    "edge_face_counts",
    "is_watertight",
    "self_intersections",
    "decimate",
]


def _check(vertices: Tensor, faces: Tensor) -> None:
    if vertices.shape[-1] != 3 or vertices.dim() not in (2, 3):
        raise ValueError(f"vertices must have shape (V, 3) or (B, V, 3), got {tuple(vertices.shape)}")
    if faces.dim() != 2 or faces.shape[-1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {tuple(faces.shape)}")


def _face_cross(vertices: Tensor, faces: Tensor) -> Tensor:
    _check(vertices, faces)
    v0, v1, v2 = (vertices[..., faces[:, i], :] for i in range(3))
    return torch.cross(v1 - v0, v2 - v0, dim=-1)


def face_normals(vertices: Tensor, faces: Tensor) -> Tensor:
    """Unit face normals ``normalise((v1 - v0) x (v2 - v0))``.

    Returns:
        (..., F, 3).
    """
    n = _face_cross(vertices, faces)
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-20)


def face_areas(vertices: Tensor, faces: Tensor) -> Tensor:
    """Triangle areas, square metres. Returns (..., F)."""
    return 0.5 * _face_cross(vertices, faces).norm(dim=-1)


def vertex_normals(vertices: Tensor, faces: Tensor) -> Tensor:
    """Area-weighted vertex normals (sum of unnormalised face normals of incident faces).

    Returns:
        (..., V, 3) unit normals.
    """
    n = _face_cross(vertices, faces)
    out = torch.zeros_like(vertices)
    for i in range(3):
        out.index_add_(out.dim() - 2, faces[:, i], n)
    return out / out.norm(dim=-1, keepdim=True).clamp_min(1e-20)


def mesh_edges(faces: Tensor) -> Tensor:
    """Unique undirected edges, each as ``(i, j)`` with ``i < j``, sorted.

    Returns:
        (E, 2) int64.
    """
    if faces.dim() != 2 or faces.shape[-1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {tuple(faces.shape)}")
    e = torch.cat([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0)
    e = torch.sort(e, dim=1).values.long()
    n = int(e.max()) + 1 if len(e) else 1
    key = torch.unique(e[:, 0] * n + e[:, 1])  # sorted scalar keys: 1-D unique, far faster than unique(dim=0)
    return torch.stack([key // n, key % n], 1)


def uniform_laplacian(vertices: Tensor, faces: Tensor, edges: Tensor | None = None) -> Tensor:
    """Uniform (umbrella) Laplacian coordinates ``delta_i = v_i - mean_{j in N(i)} v_j``, ``N(i)`` the
    vertices sharing an edge with ``i`` (Taubin, SIGGRAPH 1995; as a shape-preserving term, Sorkine
    et al., SGP 2004). Linear in the vertices and zero for a translation of the mesh: ``|delta(v) -
    delta(v0)|^2`` keeps the local shape of ``v0`` while ``v`` moves. A vertex in no face gets 0.

    Args:
        vertices: (V, 3) or (B, V, 3). faces: (F, 3) int64.
        edges: ``mesh_edges(faces)``, when the caller already has it (a loop over one mesh).

    Returns:
        the shape of ``vertices``.
    """
    _check(vertices, faces)
    V = vertices.shape[-2]
    e = mesh_edges(faces) if edges is None else edges
    i, j = torch.cat([e[:, 0], e[:, 1]]), torch.cat([e[:, 1], e[:, 0]])
    deg = torch.bincount(i, minlength=V).to(vertices.dtype)
    acc = torch.zeros_like(vertices).index_add_(vertices.dim() - 2, i, vertices.index_select(vertices.dim() - 2, j))
    mean = acc / deg.clamp_min(1)[:, None]
    return torch.where((deg > 0)[:, None], vertices - mean, torch.zeros_like(vertices))


def sample_surface(vertices: Tensor, faces: Tensor, n: int, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """Area-weighted uniform samples on the surface.

    Args:
        vertices: (V, 3) or (B, V, 3).
        faces: (F, 3).
        n: samples per mesh.
        generator: seeded generator for reproducible samples.

    Returns:
        points (..., n, 3) and the index of the face each lies on (..., n).
    """
    squeeze = vertices.dim() == 2
    v = vertices[None] if squeeze else vertices
    areas = face_areas(v, faces)
    fidx = torch.multinomial(areas.detach(), n, replacement=True, generator=generator)
    u = torch.rand(v.shape[0], n, 2, generator=generator, dtype=v.dtype, device="cpu").to(v.device)
    flip = u.sum(-1) > 1
    u = torch.where(flip[..., None], 1 - u, u)
    f = faces[fidx]  # (B, n, 3)
    b = torch.arange(v.shape[0], device=v.device)[:, None]
    p0, p1, p2 = v[b, f[..., 0]], v[b, f[..., 1]], v[b, f[..., 2]]
    pts = p0 + u[..., :1] * (p1 - p0) + u[..., 1:] * (p2 - p0)
    return (pts[0], fidx[0]) if squeeze else (pts, fidx)


def edge_face_counts(faces: np.ndarray | Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How many faces use each undirected edge, and the directed-edge balance.

    Returns:
        ``(edges (E, 2), count (E,), balance (E,))`` where ``balance`` is (#uses i->j) - (#uses j->i);
        a closed, consistently oriented 2-manifold has every count 2 and every balance 0.
    """
    f = np.asarray(faces.cpu() if isinstance(faces, Tensor) else faces, dtype=np.int64)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    s = np.sort(d, axis=1)
    sign = np.where(d[:, 0] < d[:, 1], 1, -1)
    edges, inv = np.unique(s, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    count = np.bincount(inv, minlength=len(edges))
    balance = np.bincount(inv, weights=sign, minlength=len(edges)).astype(np.int64)
    return edges, count, balance


def is_watertight(faces: np.ndarray | Tensor) -> bool:
    """Closed and consistently oriented: every edge shared by exactly two faces in opposite directions."""
    _, count, balance = edge_face_counts(faces)
    return bool(np.all(count == 2) and np.all(balance == 0))


def _seg_tri_hits(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Do segments pq cross triangles abc (strictly, exact arithmetic aside)? All (N, 3); returns (N,)."""
    def vol(x, y, z, w):
        return np.einsum("ij,ij->i", np.cross(y - x, z - x), w - x)

    s1 = vol(a, b, c, p)
    s2 = vol(a, b, c, q)
    crosses = s1 * s2 < 0
    t1 = vol(p, q, a, b)
    t2 = vol(p, q, b, c)
    t3 = vol(p, q, c, a)
    inside = ((t1 > 0) & (t2 > 0) & (t3 > 0)) | ((t1 < 0) & (t2 < 0) & (t3 < 0))
    return crosses & inside


def self_intersections(vertices: np.ndarray | Tensor, faces: np.ndarray | Tensor, chunk: int = 200_000) -> np.ndarray:
    """Pairs ``(edge, face)`` where a mesh edge pierces a face it does not touch.

    Two non-adjacent triangles intersect (in general position) iff an edge of one pierces the
    other, so an empty result means no self-intersection. Candidate pairs come from an
    axis-aligned bounding-box test; the exact test uses signed tetrahedron volumes.

    Args:
        vertices: (V, 3).
        faces: (F, 3).

    Returns:
        (K, 2) int64 array of ``(edge index into mesh_edges order, face index)`` pairs.
    """
    v = np.asarray(vertices.detach().cpu() if isinstance(vertices, Tensor) else vertices, dtype=np.float64)
    f = np.asarray(faces.cpu() if isinstance(faces, Tensor) else faces, dtype=np.int64)
    edges, _, _ = edge_face_counts(f)
    emin = np.minimum(v[edges[:, 0]], v[edges[:, 1]])
    emax = np.maximum(v[edges[:, 0]], v[edges[:, 1]])
    tri = v[f]
    fmin, fmax = tri.min(1), tri.max(1)
    # Sweep along x: sort faces by min x and, for each edge, only test faces whose x-range overlaps.
    order = np.argsort(fmin[:, 0])
    fmin_s, fmax_s = fmin[order], fmax[order]
    run_max = np.maximum.accumulate(fmax_s[:, 0])
    hits = []
    ei_all, fi_all = [], []
    for e in range(len(edges)):
        hi = np.searchsorted(fmin_s[:, 0], emax[e, 0], side="right")
        lo = np.searchsorted(run_max[:hi], emin[e, 0], side="left")
        cand = np.arange(lo, hi)
        ok = np.all((fmin_s[cand] <= emax[e]) & (fmax_s[cand] >= emin[e]), axis=1)
        cand = order[cand[ok]]
        if len(cand):
            ei_all.append(np.full(len(cand), e))
            fi_all.append(cand)
    if not ei_all:
        return np.zeros((0, 2), np.int64)
    ei = np.concatenate(ei_all)
    fi = np.concatenate(fi_all)
    touch = np.any(f[fi][:, :, None] == edges[ei][:, None, :], axis=(1, 2))
    ei, fi = ei[~touch], fi[~touch]
    for s in range(0, len(ei), chunk):
        e_, f_ = ei[s:s + chunk], fi[s:s + chunk]
        m = _seg_tri_hits(v[edges[e_, 0]], v[edges[e_, 1]], tri[f_, 0], tri[f_, 1], tri[f_, 2])
        if m.any():
            hits.append(np.stack([e_[m], f_[m]], 1))
    return np.concatenate(hits) if hits else np.zeros((0, 2), np.int64)


def decimate(vertices: np.ndarray | Tensor, faces: np.ndarray | Tensor, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A mesh simplified to at most ``max_faces`` faces by quadric edge collapse (Garland and
    Heckbert 1997, through ``fast_simplification``), e.g. a marching-cubes mesh for display.

    Args:
        vertices: (V, 3); faces: (F, 3).
        max_faces: face budget (>= 4); a mesh within it is returned unchanged (as numpy).

    Returns:
        ``(vertices (V', 3) float64, faces (F', 3) int64)`` with ``F' <= max_faces``.
    """
    v = np.asarray(vertices.detach().cpu() if isinstance(vertices, Tensor) else vertices, dtype=np.float64)
    f = np.asarray(faces.cpu() if isinstance(faces, Tensor) else faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"decimate needs vertices (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    if max_faces < 4:
        raise ValueError(f"max_faces must be >= 4, got {max_faces}")
    if len(f) <= max_faces:
        return v, f
    import fast_simplification

    target = max_faces
    for _ in range(20):  # the collapse stops near, not at, the requested reduction
        vd, fd = fast_simplification.simplify(v, f, target_reduction=1.0 - target / len(f))
        if len(fd) <= max_faces:
            return np.asarray(vd, np.float64), np.asarray(fd, np.int64)
        target = max(1, int(target * 0.9))
    raise RuntimeError(f"could not simplify a mesh of {len(f)} faces to {max_faces} (got {len(fd)})")
