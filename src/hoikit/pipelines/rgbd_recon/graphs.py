"""Coarse-to-fine mesh graphs of the sparse-to-dense mesh recovery of the Sensors 2026 RGB-D paper
(Sec. 3.2, Table 1).

The dense mesh network grows the 29-node pose graph (21 joints + 8 box corners) through three
stages of ``112 -> 445 -> 1778`` nodes: hand ``56 / 222 / 778`` and object ``56 / 223 / 1000``. Each
stage starts with an unpooling along a fixed parent-child map, so a :class:`MeshHierarchy` holds,
per level, the faces, the undirected edges (the GCN's graph), the template vertices, and the map
``parents[l]`` from level ``l + 1`` to level ``l`` (unpooling is ``x_fine = x_coarse[parents[l]]``).

* Hand (:func:`hand_hierarchy`): the HandModel rest mesh (778 vertices), simplified by quadric
  edge collapse (Garland & Heckbert, SIGGRAPH 1997; the ``fast-simplification`` package) to 222
  and then to 56 vertices. A mesh open at the wrist (MANO's) is closed first by fanning each
  boundary loop, with no new vertex.
* Object (:func:`object_hierarchy`): one shared template, a Fibonacci sphere (Gonzalez, Math.
  Geosci. 2010) triangulated by its convex hull, at 1000, 223 and 56 vertices. The coarse levels
  are the same construction at fewer points rather than a quadric decimation of the 1000-vertex
  sphere: decimating a sphere leaves very uneven vertices (nearest-neighbour spacing varies by 17 %
  of its mean at 223 vertices against 2 % for the Fibonacci set), and an even graph suits the GCN.
* :func:`shrink_wrap` puts the 1000-vertex template onto any object mesh by casting rays from the
  object's centre (the paper's "shrink-wrapped onto each object"), so every object shares one
  topology and vertex losses have correspondences.

Parents are each fine node's nearest coarse node in the template, so every level is deterministic.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial import ConvexHull, cKDTree
from torch import Tensor

from hoikit.geometry import is_watertight, mesh_edges

__all__ = [
    "MeshHierarchy", "hand_hierarchy", "object_hierarchy", "shrink_wrap", "normalized_adjacency",
    "fibonacci_sphere", "HAND_SIZES", "OBJECT_SIZES", "OBJECT_TEMPLATE_RADIUS",
]

#: Vertex counts of the hand levels, coarse to fine (the RGB-D paper's Table 1).
HAND_SIZES: tuple[int, int, int] = (56, 222, 778)
#: Vertex counts of the object levels, coarse to fine (the RGB-D paper's Table 1).
OBJECT_SIZES: tuple[int, int, int] = (56, 223, 1000)
#: Radius of the object template sphere, metres (a graspable object's scale).
OBJECT_TEMPLATE_RADIUS: float = 0.05


@dataclass
class MeshHierarchy:
    """Three mesh levels, coarse to fine, with the unpooling maps between them.

    Attributes:
        sizes: vertex count per level, e.g. hand ``(56, 222, 778)``, object ``(56, 223, 1000)``.
        faces: per level ``(F_l, 3)`` int64, closed and consistently oriented (outward normals).
        edges: per level ``(E_l, 2)`` int64, undirected, each edge once as ``(i, j)`` with ``i < j``.
        parents: ``parents[l]`` is ``(sizes[l + 1],)`` int64: the level-``l`` node each level-``l+1``
            node copies its feature from (its nearest template vertex); two maps for three levels.
        template: per level ``(sizes[l], 3)`` float32 template vertices, metres, canonical frame
            (the hand: HandModel's template frame, wrist at the origin; the object: a sphere of
            radius :data:`OBJECT_TEMPLATE_RADIUS` centred at the origin).
        representatives: per level ``(sizes[l],)`` int64: for each node of level ``l`` the node of
            the finest level nearest to it in the template; ``x_fine[..., representatives[l], :]``
            gives coarse targets from a dense mesh (see :meth:`downsample`). The last is the identity.

    The instances returned by :func:`hand_hierarchy` / :func:`object_hierarchy` are cached and
    shared: do not modify their tensors in place (use :meth:`to` for a copy).
    """

    sizes: tuple[int, int, int]
    faces: list[Tensor]
    edges: list[Tensor]
    parents: list[Tensor]
    template: list[Tensor]
    representatives: list[Tensor] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.sizes)
        if not (len(self.faces) == len(self.edges) == len(self.template) == n and len(self.parents) == n - 1):
            raise ValueError(
                f"MeshHierarchy: expected {n} faces/edges/template and {n - 1} parents, got "
                f"{len(self.faces)}/{len(self.edges)}/{len(self.template)} and {len(self.parents)}"
            )
        for lvl in range(n - 1):
            if tuple(self.parents[lvl].shape) != (self.sizes[lvl + 1],):
                raise ValueError(f"parents[{lvl}]: expected shape ({self.sizes[lvl + 1]},), got {tuple(self.parents[lvl].shape)}")
        if not self.representatives:
            fine = self.template[-1]
            self.representatives = [_nearest(t, fine) for t in self.template]

    @property
    def num_levels(self) -> int:
        return len(self.sizes)

    def unpool(self, x: Tensor, level: int) -> Tensor:
        """Copy node features of ``level`` to ``level + 1`` along :attr:`parents`.

        Args:
            x: (..., sizes[level], C) features or positions.
            level: 0 or 1.

        Returns:
            (..., sizes[level + 1], C).
        """
        if not 0 <= level < self.num_levels - 1:
            raise ValueError(f"unpool: level must be in [0, {self.num_levels - 2}], got {level}")
        if x.dim() < 2 or x.shape[-2] != self.sizes[level]:
            raise ValueError(f"unpool: expected (..., {self.sizes[level]}, C) at level {level}, got {tuple(x.shape)}")
        return x.index_select(x.dim() - 2, self.parents[level].to(x.device))

    def downsample(self, x: Tensor, level: int) -> Tensor:
        """Values of the finest level at the nodes of ``level`` (each node's nearest fine node).

        Args:
            x: (..., sizes[-1], C), e.g. ground-truth dense vertices (B, 778, 3).
            level: target level.

        Returns:
            (..., sizes[level], C).
        """
        if not 0 <= level < self.num_levels:
            raise ValueError(f"downsample: level must be in [0, {self.num_levels - 1}], got {level}")
        if x.dim() < 2 or x.shape[-2] != self.sizes[-1]:
            raise ValueError(f"downsample: expected (..., {self.sizes[-1]}, C), got {tuple(x.shape)}")
        return x.index_select(x.dim() - 2, self.representatives[level].to(x.device))

    def adjacency(self, level: int, dtype: torch.dtype = torch.float32) -> Tensor:
        """``normalized_adjacency(edges[level], sizes[level])``: (n, n)."""
        return normalized_adjacency(self.edges[level], self.sizes[level], dtype)

    def to(self, device=None, dtype: torch.dtype | None = None) -> MeshHierarchy:
        """A copy on ``device``; ``dtype`` (if given) applies to the template vertices."""
        mv = lambda ts: [t.to(device, copy=True) for t in ts]  # noqa: E731
        return MeshHierarchy(
            tuple(self.sizes), mv(self.faces), mv(self.edges), mv(self.parents),
            [t.to(device=device, dtype=dtype or t.dtype, copy=True) for t in self.template], mv(self.representatives),
        )


# ----------------------------------------------------------------------------- helpers


def _nearest(queries: Tensor, points: Tensor) -> Tensor:
    """Index into ``points`` (N, 3) of the nearest point to each of ``queries`` (M, 3); (M,) int64."""
    _, idx = cKDTree(points.double().numpy()).query(queries.double().numpy(), k=1)
    return torch.as_tensor(np.asarray(idx, dtype=np.int64))


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def _close_boundary_loops(faces: np.ndarray) -> np.ndarray:
    """Close every boundary loop of a consistently oriented mesh with a fan of triangles.

    A boundary half-edge ``a -> b`` has no twin ``b -> a``; chaining them gives loops
    ``v0 -> v1 -> ... -> v_{k-1} -> v0`` and the fan ``(v0, v_{i+1}, v_i)`` uses each twin once
    (``v0`` is the first loop vertex none of whose fan diagonals is already an edge of the mesh).
    No vertex is added, so the vertex count (e.g. MANO's 778) is kept.
    """
    d = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0)
    have = {(int(a), int(b)) for a, b in d}
    undirected = {(min(a, b), max(a, b)) for a, b in have}
    nxt: dict[int, int] = {}
    for a, b in have:
        if (b, a) not in have:
            if a in nxt:
                raise ValueError("hand mesh: a boundary vertex lies on two holes (non-manifold); cannot close it")
            nxt[a] = b
    new = []
    while nxt:
        start = min(nxt)
        loop = [start]
        while True:
            b = nxt.pop(loop[-1])
            if b == start:
                break
            if b not in nxt:
                raise ValueError("hand mesh: an open boundary does not form a closed loop; cannot close it")
            loop.append(b)
        new += _fan(loop, undirected)
    return np.concatenate([faces, np.asarray(new, dtype=np.int64).reshape(-1, 3)], 0)


def _fan(loop: list[int], undirected: set) -> list[tuple[int, int, int]]:
    """Fan triangles of a boundary loop from the first loop vertex whose diagonals are all new edges."""
    k = len(loop)
    for s in range(k):
        lp = loop[s:] + loop[:s]
        if all((min(lp[0], b), max(lp[0], b)) not in undirected for b in lp[2:-1]):
            return [(lp[0], lp[i + 1], lp[i]) for i in range(1, k - 1)]
    raise ValueError(f"hand mesh: cannot fan a boundary loop of {k} vertices without duplicating an edge")


def _simplify_exact(v: np.ndarray, f: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse simplification of a closed mesh to exactly ``n_vertices`` vertices.

    A closed genus-g triangle mesh has ``F = 2 (V - 2 + 2 g)`` faces, so the face target is exact;
    a few aggressiveness settings are tried until the result is closed with that vertex count.
    """
    import fast_simplification

    chi = len(v) - len(f) // 2  # V - E + F with E = 3F/2
    target = 2 * (n_vertices - chi)
    for agg in (7.0, 5.0, 3.0, 8.0, 10.0):
        p, t = fast_simplification.simplify(v, f, target_count=target, agg=agg)
        t = np.asarray(t, dtype=np.int64)
        used = np.unique(t)
        if len(p) == n_vertices and len(used) == n_vertices and is_watertight(t):
            if _signed_volume(p, t) < 0:
                t = t[:, ::-1].copy()
            return np.asarray(p, dtype=np.float64), t
    raise RuntimeError(f"quadric simplification could not reach a closed mesh of {n_vertices} vertices")


def _build(levels: list[tuple[np.ndarray, np.ndarray]]) -> MeshHierarchy:
    template = [torch.as_tensor(v, dtype=torch.float32) for v, _ in levels]
    faces = [torch.as_tensor(np.ascontiguousarray(f), dtype=torch.int64) for _, f in levels]
    for lvl, f in enumerate(faces):
        if not is_watertight(f):
            raise RuntimeError(f"mesh level {lvl} is not watertight")
    edges = [mesh_edges(f) for f in faces]
    parents = [_nearest(template[i + 1], template[i]) for i in range(len(levels) - 1)]
    return MeshHierarchy(tuple(len(v) for v, _ in levels), faces, edges, parents, template)


# ----------------------------------------------------------------------------- hierarchies

_CACHE: dict = {}


def hand_hierarchy(hand_model=None) -> MeshHierarchy:
    """The hand's three mesh levels (56, 222, 778 vertices), cached per hand template.

    The rest mesh of ``hand_model`` (its ``v_template`` and ``faces``) is simplified by quadric edge
    collapse to 222 vertices and that to 56, so the levels nest. An open mesh (MANO's wrist) is
    closed by fanning its boundary loops first (the finest level's faces then include the fan).

    Args:
        hand_model: a :class:`hoikit.hand.HandModel` with 778 vertices; ``None`` for ``HandModel()``.

    Returns:
        :class:`MeshHierarchy` with template vertices in the model's template frame, metres.
    """
    if hand_model is None:
        from hoikit.hand import HandModel

        hand_model = HandModel()
    v = hand_model.v_template.detach().cpu().double().numpy()
    f = hand_model.faces.detach().cpu().numpy().astype(np.int64)
    if v.shape != (HAND_SIZES[-1], 3):
        raise ValueError(f"hand_hierarchy: expected a hand template of shape ({HAND_SIZES[-1]}, 3), got {v.shape}")
    key = ("hand", hashlib.sha1(v.tobytes() + f.tobytes()).hexdigest())
    if key not in _CACHE:
        if not is_watertight(f):
            f = _close_boundary_loops(f)
            if not is_watertight(f):
                raise ValueError("hand_hierarchy: the hand mesh is not a consistently oriented manifold; cannot close it")
        mid = _simplify_exact(v, f, HAND_SIZES[1])
        coarse = _simplify_exact(mid[0], mid[1], HAND_SIZES[0])
        _CACHE[key] = _build([coarse, mid, (v, f)])
    return _CACHE[key]


def fibonacci_sphere(n: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` near-uniform points on a sphere (Fibonacci lattice) and their convex-hull triangulation.

    Point ``i`` has ``z = 1 - 2 (i + 1/2) / n`` and longitude ``pi (1 + sqrt 5) i`` (Gonzalez 2010).

    Returns:
        vertices (n, 3) float64 and faces (2n - 4, 3) int64 with outward (counter-clockwise) winding.
    """
    if n < 4:
        raise ValueError(f"fibonacci_sphere: need n >= 4 points, got {n}")
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    lon = np.pi * (1.0 + 5.0**0.5) * (i - 0.5)
    v = radius * np.stack([r * np.cos(lon), r * np.sin(lon), z], 1)
    f = ConvexHull(v).simplices.astype(np.int64)
    tri = v[f]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(1)) > 0
    f = np.where(outward[:, None], f, f[:, ::-1])
    return v, np.ascontiguousarray(f)


def object_hierarchy() -> MeshHierarchy:
    """The shared object template's three levels (56, 223, 1000 vertices), cached.

    Each level is a Fibonacci sphere of radius :data:`OBJECT_TEMPLATE_RADIUS` centred at the origin
    (see the module docstring for why the coarse levels are not a decimation).
    """
    key = ("object", OBJECT_SIZES, OBJECT_TEMPLATE_RADIUS)
    if key not in _CACHE:
        _CACHE[key] = _build([fibonacci_sphere(n, OBJECT_TEMPLATE_RADIUS) for n in OBJECT_SIZES])
    return _CACHE[key]


# ----------------------------------------------------------------------------- shrink-wrap


def _moller_trumbore(origin: np.ndarray, d: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Ray parameters of the pairs ``origin + t d[i]`` x ``tri[i]``: (P,) ``t``, NaN where the ray
    misses the triangle or ``t <= 0`` (Moller & Trumbore, J. Graphics Tools 1997). d (P, 3), tri (P, 3, 3)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    s = origin[None] - tri[:, 0]
    q = np.cross(s, e1)
    p = np.cross(d, e2)
    det = (p * e1).sum(1)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    u = (p * s).sum(1) * inv
    v = (d * q).sum(1) * inv
    t = (e2 * q).sum(1) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-12)
    return np.where(hit, t, np.nan)


def _ray_hits_all_pairs(origin: np.ndarray, dirs: np.ndarray, tri: np.ndarray,
                        chunk: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ray_hits` by testing every (ray, triangle) pair (the form used until 2026-12-24;
    the slow reference of the tests)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    s = origin[None] - tri[:, 0]  # (F, 3)
    q = np.cross(s, e1)  # (F, 3), independent of the ray
    first = np.full(len(dirs), np.nan)
    last = np.full(len(dirs), np.nan)
    step = max(1, chunk // max(1, len(tri)))
    for a in range(0, len(dirs), step):
        d = dirs[a:a + step]  # (R, 3)
        p = np.cross(d[:, None, :], e2[None])  # (R, F, 3)
        det = np.einsum("rfk,fk->rf", p, e1)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        u = np.einsum("rfk,fk->rf", p, s) * inv
        v = np.einsum("rk,fk->rf", d, q) * inv
        t = np.einsum("fk,fk->f", e2, q)[None] * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-12)
        any_hit = hit.any(1)
        first[a:a + step] = np.where(any_hit, np.where(hit, t, np.inf).min(1), np.nan)
        last[a:a + step] = np.where(any_hit, np.where(hit, t, -np.inf).max(1), np.nan)
    return first, last


def _ray_hits(origin: np.ndarray, dirs: np.ndarray, tri: np.ndarray, chunk: int = 4_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Nearest and farthest ray parameters ``t > 0`` of rays ``origin + t d`` against triangles.

    Every ray is tested (Moller & Trumbore 1997) only against the triangles whose bounding cone
    from ``origin`` contains it: a triangle seen from the origin covers a spherical triangle, which
    lies in the cap about its mean vertex direction that just holds its three vertex directions
    whenever that cap is under a hemisphere (such caps are geodesically convex). A
    triangle with a wider cap, or touching the origin, is tested against every ray. The result is
    that of testing all pairs (:func:`_ray_hits_all_pairs`, the tests' reference), at a few
    candidate triangles per ray instead of all of them.

    Args:
        origin: (3,) ray origin; dirs: (R, 3) directions (``t`` is in units of their length);
        tri: (F, 3, 3) triangles.

    Returns:
        ``(t_first, t_last)`` each (R,), NaN for a ray that hits nothing.
    """
    rel = tri - origin[None, None]
    dist = np.linalg.norm(rel, axis=2)  # (F, 3)
    unit = rel / np.maximum(dist, 1e-300)[..., None]
    axis = unit.sum(1)
    norm = np.linalg.norm(axis, axis=1)
    axis = axis / np.where(norm > 1e-9, norm, 1.0)[:, None]
    cos_r = (unit * axis[:, None]).sum(2).min(1)  # the cap's angular radius, as a cosine
    wide = (norm <= 1e-9) | (cos_r <= 1e-6) | (dist.min(1) < 1e-12)
    cos_lim = np.cos(np.minimum(np.arccos(np.clip(cos_r, -1.0, 1.0)) + 1e-6, np.pi))  # a margin of 1e-6 rad
    first = np.full(len(dirs), np.inf)
    last = np.full(len(dirs), -np.inf)
    step = max(1, chunk // max(1, len(tri)))
    for a in range(0, len(dirs), step):
        d = dirs[a:a + step]
        dn = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        r, f = np.nonzero((dn @ axis.T >= cos_lim[None]) | wide[None])
        t = _moller_trumbore(origin, d[r], tri[f])
        hit = ~np.isnan(t)
        np.minimum.at(first, a + r[hit], t[hit])
        np.maximum.at(last, a + r[hit], t[hit])
    first[~np.isfinite(first)] = np.nan
    last[~np.isfinite(last)] = np.nan
    return first, last


def shrink_wrap(vertices, faces, center=None, hierarchy: MeshHierarchy | None = None, mode: str = "farthest") -> Tensor:
    """Fit the shared object template to an object mesh: one ray per template vertex.

    Each finest-level template vertex ``u_i`` (a unit direction ``d_i`` from the template centre)
    is cast as the ray ``c + t d_i`` from the object's centre ``c``; the vertex goes to the farthest
    (``mode="farthest"``, the outer hull, which skips cavities such as a mug's inside) or the first
    (``mode="first"``) intersection with the mesh. The result is exact for a shape that is
    star-shaped from ``c`` (boxes, cylinders, spheres, bottles).

    Fallback for rays that hit nothing -- the centre is outside the solid (a torus, whose centre
    lies in its hole) or the ray leaves through an opening (a mug's or bowl's mouth): the vertex
    goes to the closest surface point of ``c + R d_i``, with ``R`` the radius of the bounding sphere
    about ``c`` (a closest-point projection of the bounding sphere). Every output vertex therefore
    lies on the surface; the wrap spans holes and openings with a skin (a torus's hole, a mug's
    mouth), which is what a genus-0 template can represent.

    Args:
        vertices: (V, 3) object mesh vertices, metres (numpy array or tensor).
        faces: (F, 3) integer triangles.
        center: (3,) ray origin, metres; default the centre of the axis-aligned bounding box (the
            data engine's object-frame origin).
        hierarchy: the template; default :func:`object_hierarchy`.
        mode: ``"farthest"`` or ``"first"`` hit.

    Returns:
        (sizes[-1], 3) vertices on the object surface, in the finest level's vertex order (use
        ``hierarchy.faces[-1]`` as faces); the dtype and device of ``vertices`` when it is a floating
        tensor, else float32.
    """
    import igl

    if mode not in ("farthest", "first"):
        raise ValueError(f"shrink_wrap: mode must be 'farthest' or 'first', got {mode!r}")
    like = vertices if isinstance(vertices, Tensor) and vertices.is_floating_point() else None
    v = np.asarray(vertices.detach().cpu() if isinstance(vertices, Tensor) else vertices, dtype=np.float64)
    f = np.asarray(faces.detach().cpu() if isinstance(faces, Tensor) else faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise ValueError(f"shrink_wrap: vertices must have shape (V, 3) with V >= 3, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"shrink_wrap: faces must be an integer array of shape (F, 3), got {f.dtype} {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"shrink_wrap: face indices must lie in [0, {len(v) - 1}], got [{f.min()}, {f.max()}]")
    if not np.isfinite(v).all():
        raise ValueError("shrink_wrap: vertices contain NaN or inf")
    f = f.astype(np.int64)
    c = 0.5 * (v.min(0) + v.max(0)) if center is None else np.asarray(
        center.detach().cpu() if isinstance(center, Tensor) else center, dtype=np.float64)
    if c.shape != (3,):
        raise ValueError(f"shrink_wrap: center must have shape (3,), got {c.shape}")
    h = hierarchy if hierarchy is not None else object_hierarchy()
    d = h.template[-1].double().numpy()
    d = d - d.mean(0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    first, last = _ray_hits(c, d, v[f])
    t = last if mode == "farthest" else first
    out = c + np.nan_to_num(t)[:, None] * d
    miss = np.isnan(t)
    if miss.any():
        radius = np.linalg.norm(v - c, axis=1).max()
        _, _, closest = igl.point_mesh_squared_distance(c + radius * d[miss], v, f)
        out[miss] = closest
    if like is not None:
        return torch.as_tensor(out, dtype=like.dtype).to(like.device)
    return torch.as_tensor(out, dtype=torch.float32)


# ----------------------------------------------------------------------------- graph operator


def normalized_adjacency(edges: Tensor, n: int, dtype: torch.dtype = torch.float32) -> Tensor:
    """Renormalised GCN propagation matrix ``D^-1/2 (A + I) D^-1/2`` (Kipf & Welling, ICLR 2017, Eq. 2).

    Args:
        edges: (E, 2) integer node pairs, undirected (either orientation; duplicates and self-loops
            are ignored: ``A`` is the binary symmetric adjacency).
        n: number of nodes.
        dtype: floating dtype of the result.

    Returns:
        (n, n) dense symmetric matrix on ``edges``' device; ``D`` is the degree of ``A + I``.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"normalized_adjacency: n must be a positive integer, got {n!r}")
    e = torch.as_tensor(edges)
    if e.dim() != 2 or e.shape[1] != 2 or e.is_floating_point():
        raise ValueError(f"normalized_adjacency: edges must be an integer tensor of shape (E, 2), got {e.dtype} {tuple(e.shape)}")
    if e.numel() and (e.min() < 0 or e.max() >= n):
        raise ValueError(f"normalized_adjacency: edge indices must lie in [0, {n - 1}], got [{int(e.min())}, {int(e.max())}]")
    e = e.long()
    a = torch.zeros(n, n, dtype=dtype, device=e.device)
    a[e[:, 0], e[:, 1]] = 1.0
    a[e[:, 1], e[:, 0]] = 1.0
    a.fill_diagonal_(1.0)
    dinv = a.sum(1).rsqrt()
    return dinv[:, None] * a * dinv[None, :]
