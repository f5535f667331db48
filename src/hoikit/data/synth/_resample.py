"""Mesh resampling for the synthetic objects: a closed mesh with exactly N vertices (quadric
decimation, then longest-edge splits to land on N), and re-meshing of a broken mesh through its
winding-number signed distance and marching cubes."""

from __future__ import annotations

import igl
import numpy as np

__all__ = ["signed_volume", "euler_characteristic", "is_closed_oriented", "exact_vertex_count", "split_longest_edges",
           "remesh_winding"]


def euler_characteristic(num_vertices: int, faces: np.ndarray) -> int:
    """V - E + F of a triangle mesh (2 for a closed sphere-like surface, 0 for a torus)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    n_edges = len(np.unique(e[:, 0] * (int(num_vertices) + 1) + e[:, 1]))
    return int(num_vertices) - n_edges + len(faces)


def is_closed_oriented(faces: np.ndarray, num_vertices: int) -> bool:
    """Fast test: every directed edge appears once and its reverse once (closed, 2-manifold edges,
    consistently oriented). Same answer as :func:`hoikit.geometry.mesh.is_watertight`."""
    f = np.asarray(faces, dtype=np.int64)
    if f.size == 0:
        return False
    n = int(num_vertices) + 1
    a, b = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)
    key = np.sort(a * n + b)
    if np.any(key[1:] == key[:-1]):
        return False
    return bool(np.array_equal(key, np.sort(b * n + a)))


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Enclosed volume of a closed mesh, positive when its faces point outwards (divergence theorem)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _simplifier():
    try:
        import fast_simplification
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("hoikit.data.synth needs fast-simplification for the 1000-vertex object meshes: "
                          "pip install 'fast-simplification>=0.1.7'") from e
    return fast_simplification


def _compact(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used, inv = np.unique(f.reshape(-1), return_inverse=True)
    return v[used], inv.reshape(f.shape).astype(np.int64)


def _midpoint_subdivide(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle into four at its edge midpoints (stays on flat faces; keeps orientation)."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(e, axis=1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    mid = len(v) + inv.reshape(3, -1).T  # (F, 3): midpoint of edges 01, 12, 20
    vn = np.concatenate([v, 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])])
    a, b, c = f.T
    m01, m12, m20 = mid.T
    fn = np.concatenate([np.stack(t, 1) for t in ((a, m01, m20), (m01, b, m12), (m20, m12, c), (m01, m12, m20))])
    return vn, fn.astype(np.int64)


def split_longest_edges(v: np.ndarray, f: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Add exactly ``count`` vertices by splitting the longest edges at their midpoints.

    Each split of an edge shared by two triangles turns them into four, so a closed, consistently
    oriented mesh stays closed and consistently oriented.
    """
    v, f = v.copy(), f.copy()
    while count > 0:
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        face_of = np.tile(np.arange(len(f)), 3)
        length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
        order = np.argsort(-length, kind="stable")
        busy = np.zeros(len(f), bool)
        done = 0
        new_v, new_f = [], []
        for idx in order:
            if done == count:
                break
            a, b = e[idx]
            f1 = face_of[idx]
            twin = np.nonzero((e[:, 0] == b) & (e[:, 1] == a))[0]
            if len(twin) != 1:
                raise ValueError("split_longest_edges: the mesh is not a closed, oriented manifold")
            f2 = face_of[twin[0]]
            if busy[f1] or busy[f2]:
                continue
            busy[f1] = busy[f2] = True
            mi = len(v) + len(new_v)
            new_v.append(0.5 * (v[a] + v[b]))
            c = int(np.setdiff1d(f[f1], (a, b))[0])
            d = int(np.setdiff1d(f[f2], (a, b))[0])
            new_f += [(a, mi, c), (mi, b, c), (b, mi, d), (mi, a, d)]
            done += 1
        keep = ~busy
        v = np.concatenate([v, np.asarray(new_v)])
        f = np.concatenate([f[keep], np.asarray(new_f, np.int64)])
        count -= done
    return v, f


def exact_vertex_count(vertices: np.ndarray, faces: np.ndarray, n: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Resample a closed, consistently oriented mesh to exactly ``n`` vertices, closed and oriented.

    Quadric-error decimation (``fast_simplification``, Garland & Heckbert 1997) to the face count a closed mesh of n
    vertices has (``F = 2 n - 2 chi``); meshes with too few vertices are first subdivided at edge
    midpoints; a count that lands short is completed by longest-edge splits.

    Args:
        vertices: (V, 3) float64.
        faces: (F, 3) int64, watertight.
        n: vertex count wanted.

    Returns:
        ``(vertices (n, 3) float64, faces (2 n - 2 chi, 3) int64)``.

    Raises:
        RuntimeError: when the result is not watertight (should not happen for a clean input).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    chi = len(v) - len(f) // 2  # V - E + F with E = 3F / 2 (closed input)
    while len(v) < 1.2 * n:
        v, f = _midpoint_subdivide(v, f)
    target = 2 * n - 2 * chi
    # A deterministic jitter of 1e-6 of the size breaks the exact ties of flat / ruled regions
    # (zero quadric error everywhere), on which the decimator otherwise stalls (10-50x slower).
    # The decimator sometimes (~1 % of mugs, on the handle) leaves a non-manifold edge; then retry
    # in stages (through 1.5x, then 2x and 1.4x the target) and with other jitters.
    ext = float(np.ptp(v, axis=0).max())
    simplify = _simplifier().simplify
    plans = [(0, ()), (0, (1.5,)), (0, (2.0, 1.4)), (1, ()), (1, (1.5,)), (2, (3.0, 2.0, 1.4))]
    for jitter, stages in plans:
        v2 = v + np.random.default_rng(jitter).uniform(-1e-6, 1e-6, v.shape) * ext
        f2 = f
        for stage in stages:
            if len(f2) > stage * target:
                v2, f2 = simplify(v2, f2, target_count=int(stage * target), agg=7.0)
                v2, f2 = _compact(np.asarray(v2, np.float64), np.asarray(f2, np.int64))
        for _ in range(6):  # it may stop early (its iteration cap): run it again from there
            v2, f2 = simplify(v2, f2, target_count=target, agg=7.0)
            v2, f2 = _compact(np.asarray(v2, np.float64), np.asarray(f2, np.int64))
            if len(v2) <= n:
                break
        if len(v2) <= n and is_closed_oriented(f2, len(v2)) and len(v2) - len(f2) // 2 == chi:
            break
    else:
        raise RuntimeError(f"exact_vertex_count: decimation to {n} vertices did not give a closed mesh "
                           f"of the same topology ({len(v2)} vertices)")
    if len(v2) < n:
        v2, f2 = split_longest_edges(v2, f2, n - len(v2))
    if len(v2) != n or not is_closed_oriented(f2, n):
        raise RuntimeError(f"exact_vertex_count: got {len(v2)} vertices (wanted {n}) or an open mesh")
    return np.ascontiguousarray(v2), np.ascontiguousarray(f2)


def remesh_winding(vertices: np.ndarray, faces: np.ndarray, resolution: int = 96,
                   max_faces: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """Rebuild a closed surface around a broken mesh (holes, soup, flipped parts): the zero level of
    its signed distance, signed by the generalised winding number (Jacobson et al. 2013, inside
    where w > 1/2), extracted by marching cubes (Lewiner) on a grid of ``resolution`` cells along
    the longest side, then decimated to at most ``max_faces`` faces.

    Returns:
        ``(vertices (V', 3) float64, faces (F', 3) int64)``, outward counter-clockwise.
    """
    try:
        from skimage.measure import marching_cubes
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("re-meshing a broken mesh needs scikit-image: pip install 'scikit-image>=0.21'") from e

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    lo, hi = v.min(0), v.max(0)
    h = float((hi - lo).max()) / resolution
    lo, hi = lo - (2 + 1 / np.pi) * h, hi + 2 * h  # an odd offset: axis-aligned faces miss the grid planes
    shape = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[i] + h * np.arange(shape[i]) for i in range(3)]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    tree = igl.AABB()
    tree.init(v, f)
    d2, _, _ = tree.squared_distance(v, f, q)
    w = igl.fast_winding_number(v, f, q)
    sdf = (np.sqrt(d2) * np.where(w > 0.5, -1.0, 1.0)).reshape(tuple(shape))
    mv, mf, _, _ = marching_cubes(sdf, level=0.0, spacing=(h, h, h), allow_degenerate=False)
    mv = np.asarray(mv, np.float64) + lo
    mv, mf = _compact(mv, np.asarray(mf, np.int64))
    if signed_volume(mv, mf) < 0:  # orient outwards whatever skimage's winding convention is
        mf = mf[:, ::-1].copy()
    if len(mf) > max_faces:
        mv, mf = _simplifier().simplify(mv, mf, target_count=max_faces)
        mv, mf = _compact(np.asarray(mv, np.float64), np.asarray(mf, np.int64))
    return mv, mf
