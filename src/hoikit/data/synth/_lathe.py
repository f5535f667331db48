"""Surfaces of revolution (lathe) from a rounded profile polyline, and a swept handle tube that joins
two rectangular holes of a lathe grid into one closed manifold (the mug's body + handle).

Conventions: the lathe axis is z; a profile is a polyline of ``(r, z)`` points, metres, that starts
and ends on the axis (``r = 0``) and walks the solid's boundary so that the solid lies on its right
(e.g. bottom centre -> outer wall -> top centre). Revolved counter-clockwise about +z, such a profile
gives outward-facing, counter-clockwise triangles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["rounded_profile", "Lathe", "revolve", "sweep_handle"]


def _segment(p0: np.ndarray, p1: np.ndarray, step: float, min_n: int = 1) -> np.ndarray:
    """Points of segment p0 -> p1 at spacing <= step, p0 excluded, p1 included. (n, 2)."""
    n = max(min_n, int(np.ceil(np.linalg.norm(p1 - p0) / step - 1e-9)))
    t = np.arange(1, n + 1)[:, None] / n
    return p0 + t * (p1 - p0)


def rounded_profile(corners, radii, step: float, min_arc: int = 4) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Discretise a profile polyline whose interior corners are rounded by tangent circular arcs.

    Each corner k (not the two end points) gets an arc of radius ``radii[k]`` tangent to both of its
    segments; a radius too large for its segments is reduced so that neighbouring arcs never overlap
    (each tangent length is at most half of each adjacent segment).

    Args:
        corners: (K, 2) ``(r, z)`` corner points, metres; the first and last on the axis.
        radii: (K,) fillet radius per corner, metres (ends ignored; 0 keeps a sharp corner).
        step: largest spacing of the output points along straight parts and arcs, metres.
        min_arc: fewest segments per rounded corner.

    Returns:
        ``(points (P, 2), straight)`` where ``straight[k] = (i0, i1)`` are the first and last point
        indices of straight segment k (between corners k and k + 1), uniformly spaced.
    """
    c = np.asarray(corners, dtype=np.float64)
    rad = np.asarray(radii, dtype=np.float64)
    K = len(c)
    seg = c[1:] - c[:-1]
    seg_len = np.linalg.norm(seg, axis=1)
    if np.any(seg_len <= 0):
        raise ValueError("rounded_profile: two consecutive corners coincide")
    d = seg / seg_len[:, None]
    # Tangent points of each interior corner: (T_in, T_out, arc points between them excluded).
    t_in, t_out, arcs = [c[0]], [c[0]], [np.zeros((0, 2))]
    for k in range(1, K - 1):
        d1, d2 = d[k - 1], d[k]
        cross = d1[0] * d2[1] - d1[1] * d2[0]
        alpha = float(np.arccos(np.clip(d1 @ d2, -1.0, 1.0)))
        if rad[k] <= 0 or alpha < 1e-6:
            t_in.append(c[k]); t_out.append(c[k]); arcs.append(np.zeros((0, 2)))  # noqa: E702
            continue
        tan_len = min(rad[k] * np.tan(alpha / 2), 0.499 * seg_len[k - 1], 0.499 * seg_len[k])
        rho = tan_len / np.tan(alpha / 2)
        s = 1.0 if cross > 0 else -1.0  # left (+) or right (-) turn
        a = c[k] - d1 * tan_len
        b = c[k] + d2 * tan_len
        centre = a + s * rho * np.array([-d1[1], d1[0]])
        a0 = np.arctan2(a[1] - centre[1], a[0] - centre[0])
        n = max(min_arc, int(np.ceil(rho * alpha / step)))
        ang = a0 + s * alpha * np.arange(1, n) / n
        arcs.append(centre + rho * np.stack([np.cos(ang), np.sin(ang)], 1))
        t_in.append(a); t_out.append(b)  # noqa: E702
    t_in.append(c[-1]); t_out.append(c[-1])  # noqa: E702
    pts = [c[0]]
    straight = []
    for k in range(K - 1):  # pts ends at t_out[k]
        i0 = len(pts) - 1
        if k == K - 2 or np.linalg.norm(t_in[k + 1] - t_out[k]) > 0.1 * step:  # else: arcs (nearly) meet
            pts.extend(_segment(t_out[k], t_in[k + 1], step))
        straight.append((i0, len(pts) - 1))
        if k + 1 < K - 1:
            pts.extend(arcs[k + 1])
            if np.linalg.norm(t_out[k + 1] - pts[-1]) > 1e-12:
                pts.append(t_out[k + 1])
    return np.asarray(pts), straight


@dataclass
class Lathe:
    """A revolved profile.

    Attributes:
        vertices: (V, 3) float64, metres.
        faces: (F, 3) int64, outward counter-clockwise.
        grid: (P, N) int64 vertex index of profile point i at column j (angle ``2 pi j / N``); the
            two end rows repeat their pole vertex.
        uv: (V, 2) float32: ``u = 1 - |1 - 2 j / N|`` (a seamless triangle wave of the angle) and
            ``v = 1 -`` normalised arc length along the profile (bottom pole v = 1, top pole v = 0).
    """

    vertices: np.ndarray
    faces: np.ndarray
    grid: np.ndarray
    uv: np.ndarray


def revolve(profile: np.ndarray, n_theta: int, skip: np.ndarray | None = None) -> Lathe:
    """Revolve a profile (see the module docstring) into a closed surface.

    Args:
        profile: (P, 2) ``(r, z)``, first and last point on the axis, the others with r > 0.
        n_theta: columns around the axis (even, so that a column lies at angle pi).
        skip: optional (P - 1, n_theta) bool, True for the quads (profile i..i+1, column j..j+1) to
            leave out (holes; the result is then open there).

    Returns:
        :class:`Lathe`.
    """
    prof = np.asarray(profile, dtype=np.float64)
    P, N = len(prof), int(n_theta)
    if P < 3 or abs(prof[0, 0]) > 1e-12 or abs(prof[-1, 0]) > 1e-12 or np.any(prof[1:-1, 0] <= 0):
        raise ValueError("revolve: the profile must start and end on the axis with r > 0 in between")
    th = 2 * np.pi * np.arange(N) / N
    ring = prof[1:-1]
    vr = np.stack([ring[:, :1] * np.cos(th), ring[:, :1] * np.sin(th), np.repeat(ring[:, 1:], N, 1)], -1)
    verts = np.concatenate([[[0.0, 0.0, prof[0, 1]]], vr.reshape(-1, 3), [[0.0, 0.0, prof[-1, 1]]]])
    top = len(verts) - 1
    grid = np.empty((P, N), np.int64)
    grid[0] = 0
    grid[1:-1] = 1 + np.arange((P - 2) * N).reshape(P - 2, N)
    grid[-1] = top
    j1 = (np.arange(N) + 1) % N
    a, b = grid[:-1], grid[:-1][:, j1]
    c, d = grid[1:][:, j1], grid[1:]
    keep = np.ones((P - 1, N), bool) if skip is None else ~np.asarray(skip, bool)
    t1 = np.stack([a, b, c], -1)
    t2 = np.stack([a, c, d], -1)
    t1_ok = keep.copy()
    t1_ok[0] = False  # bottom fan: a = b = pole, only (pole, c, d) is a triangle
    t2_ok = keep.copy()
    t2_ok[-1] = False  # top fan: c = d = pole, only (a, b, pole) is a triangle
    faces = np.concatenate([t1[t1_ok], t2[t2_ok]]).astype(np.int64)
    # uv: seamless triangle wave around, arc length along the profile.
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(prof, axis=0), axis=1))])
    v_row = 1.0 - s / s[-1]
    u_col = 1.0 - np.abs(1.0 - 2.0 * np.arange(N) / N)
    uv = np.empty((len(verts), 2), np.float32)
    uv[grid[1:-1].reshape(-1), 0] = np.tile(u_col, P - 2)
    uv[grid[1:-1].reshape(-1), 1] = np.repeat(v_row[1:-1], N)
    uv[0] = (0.5, v_row[0])
    uv[top] = (0.5, v_row[-1])
    return Lathe(verts, faces, grid, uv)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def sweep_handle(lathe: Lathe, rows1: tuple[int, int], rows2: tuple[int, int], k: int, reach: float,
                 squareness: float, tube: tuple[float, float], n_rings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Add a handle tube joining two rectangular holes cut in a lathe's outer cylindrical wall at angle 0.

    The holes span profile rows ``rows1 = (a1, a1 + m)`` (upper) and ``rows2`` (lower, same m),
    columns ``-k .. k``, and must already be left out of ``lathe.faces`` (``revolve(..., skip)``).
    The tube follows a superellipse arc in the xz-plane from the upper hole's centre outwards by
    ``reach`` and back into the lower hole; its cross-section morphs from the hole's rectangle (so
    its end rings *are* the holes' boundary loops, and the surface closes) into an ellipse, giving a
    fillet-like flare where the handle meets the body.

    Args:
        lathe: the body, with the holes left out.
        rows1, rows2: first and last profile row of each hole (the rows must lie on a straight,
            vertical wall of radius R with uniform spacing).
        k: the holes span columns -k..k.
        reach: how far the handle's centre line leaves the wall, metres.
        squareness: superellipse exponent of the centre line (2: half ellipse; larger: D-shaped).
        tube: semi-axes (across, in the plane of the arc) of the tube's elliptical section, metres.
        n_rings: rings along the tube (end rings included).

    Returns:
        ``(vertices (V', 3), faces (F', 3), new_vertex_count)``: the body's vertices followed by
        the tube's, and all faces (body + tube) oriented outwards.
    """
    V, grid = lathe.vertices, lathe.grid
    N = grid.shape[1]
    (a1, b1), (a2, b2) = rows1, rows2
    m = b1 - a1
    if b2 - a2 != m or m < 1 or k < 1:
        raise ValueError("sweep_handle: the two holes must have the same number (>= 1) of rows and k >= 1")
    # Boundary loop of the upper hole: (row offset, column) pairs, counter-clockwise in (u, v).
    loop = ([(0, c) for c in range(-k, k)] + [(r, k) for r in range(m)]
            + [(m, c) for c in range(k, -k, -1)] + [(r, -k) for r in range(m, 0, -1)])
    r_off = np.array([p[0] for p in loop])
    col = np.array([p[1] for p in loop]) % N
    ring0 = grid[a1 + r_off, col]
    ring1 = grid[a2 + (m - r_off), col]  # the frame's normal flips along the arc: v -> -v
    p0, p1 = V[ring0], V[ring1]
    R = float(np.hypot(p0[0, 0], p0[0, 1]))
    z1 = 0.5 * (V[grid[a1, 0], 2] + V[grid[b1, 0], 2])
    z2 = 0.5 * (V[grid[a2, 0], 2] + V[grid[b2, 0], 2])
    hu = R * np.sin(2 * np.pi * k / N)
    hv = 0.5 * (V[grid[b1, 0], 2] - V[grid[a1, 0], 2])
    u0, v0 = p0[:, 1], p0[:, 2] - z1  # local (across, up) coordinates of the hole boundary
    ang = np.arctan2(v0 / hv, u0 / hu)
    ell = np.stack([tube[0] * np.cos(ang), tube[1] * np.sin(ang)], 1)
    # Centre line: superellipse, phi = pi s, from (R, z1) out to (R + reach, .) and back to (R, z2).
    n = float(squareness)
    hh, zm = 0.5 * (z1 - z2), 0.5 * (z1 + z2)

    def centre(s):
        phi = np.pi * s
        sn, cs = np.sin(phi), np.cos(phi)
        rr = (np.abs(sn) ** n + np.abs(cs) ** n) ** (-1.0 / n)
        return np.stack([R + reach * rr * sn, np.zeros_like(s), zm + hh * rr * cs], -1)

    # Rings at uniform arc length along the centre line.
    s_f = np.linspace(0, 1, 1025)
    c_f = centre(s_f)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c_f, axis=0), axis=1))])
    s = np.interp(np.linspace(0, arc[-1], n_rings), arc, s_f)
    C = centre(s)
    eps = 1e-5
    T = centre(np.clip(s + eps, 0, 1)) - centre(np.clip(s - eps, 0, 1))
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    y = np.array([0.0, 1.0, 0.0])
    Nrm = np.cross(T, y)  # in the arc's plane; +z at the upper hole, -z at the lower one
    # Blend: hole rectangle -> ellipse over the first/last fraction of the arc length.
    frac = np.linspace(0, 1, n_rings)
    end = np.minimum(frac, 1 - frac) / 0.18
    beta = _smoothstep(end)[:, None, None]
    sec = (1 - beta) * np.stack([u0, v0], 1)[None] + beta * ell[None]  # (S, L, 2)
    pts = C[:, None, :] + sec[..., :1] * y + sec[..., 1:] * Nrm[:, None, :]
    # Offsets that put the end rings exactly on the (curved) wall, fading out with the blend.
    d0 = p0 - pts[0]
    d1 = p1 - pts[-1]
    w0 = (1 - _smoothstep(frac / 0.18))[:, None, None]
    w1 = (1 - _smoothstep((1 - frac) / 0.18))[:, None, None]
    pts = pts + w0 * d0[None] + w1 * d1[None]
    inner = pts[1:-1].reshape(-1, 3)
    L = len(loop)
    rings = np.concatenate([ring0[None], len(V) + np.arange(len(inner)).reshape(n_rings - 2, L), ring1[None]])
    i1 = (np.arange(L) + 1) % L
    a, b = rings[:-1], rings[:-1][:, i1]
    c, d = rings[1:][:, i1], rings[1:]
    tf = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    # Orient the tube against the body: the body must use each hole edge in the opposite direction.
    body = lathe.faces
    e0, e1 = ring0[0], ring0[1]
    if np.any((body == e0) & (np.roll(body, -1, axis=1) == e1)):
        tf = tf[:, ::-1]
    return np.concatenate([V, inner]), np.concatenate([body, tf]).astype(np.int64), len(inner)
