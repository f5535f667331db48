"""Procedural objects for the synthetic hand-object data engine, and user mesh files.

Families (:data:`FAMILIES`), each with randomised dimensions in graspable sizes (largest bounding
box side 3-25 cm): ``box`` (sharp or with rounded edges), ``cylinder``, ``sphere``, ``ellipsoid``,
``capsule``, ``cone`` (a cone or a frustum), ``bottle`` (lathe profile with body, shoulder, neck and
cap), ``mug`` (thick-walled body + handle, built as ONE closed surface: the handle tube's end rings
are the boundary loops of two holes cut in the body's wall), ``bowl`` (thick-walled) and ``torus``.
:func:`load_object_file` turns any closed mesh file (OBJ/PLY/STL/GLB/... through trimesh) into the
same :class:`SynthObject`.

Object frame: metres; the origin is the centre of the axis-aligned bounding box (so
``corners == box_corners(-h, h)``); lathe objects (cylinder, sphere, ellipsoid, capsule, cone,
bottle, mug, bowl) and the torus have their axis along z, opening / neck / top towards +z. Every
mesh is closed, 2-manifold and consistently oriented with counter-clockwise faces seen from outside
(positive signed volume).

Appearance: ``solid`` (per-vertex colour) or a procedural (128, 128, 3) uint8 texture (``stripes``,
``checker``, ``noise``) with per-vertex uv in :mod:`hoikit.render.scene`'s convention. UVs are
seamless (the vertices are shared, so u is a triangle wave of the angle about z): cylindrical for
lathe objects (v along the profile's arc length), around the box's sides and over its top and
bottom, (major, minor) angles for the torus, spherical for files.
"""

from __future__ import annotations

import colorsys
import itertools
import os
from dataclasses import dataclass, field

import numpy as np

from ...geometry.mesh import edge_face_counts
from ...geometry.sdf import MeshSDF
from ._lathe import revolve, rounded_profile, sweep_handle
from ._resample import exact_vertex_count, remesh_winding, signed_volume

__all__ = ["SynthObject", "FAMILIES", "APPEARANCES", "box_corners", "make_object", "random_object", "load_object_file"]

#: The procedural families, in :func:`random_object`'s order.
FAMILIES: tuple[str, ...] = ("box", "cylinder", "sphere", "ellipsoid", "capsule", "cone", "bottle", "mug", "bowl", "torus")
#: Appearance kinds and their probabilities when not given.
APPEARANCES: tuple[str, ...] = ("solid", "stripes", "checker", "noise")
_APPEARANCE_P = (0.4, 0.2, 0.2, 0.2)
_N_THETA = 64  # columns around a lathe object's axis
_TEX = 128  # texture side, texels


def box_corners(lo, hi) -> np.ndarray:
    """The 8 corners of an axis-aligned box, in lexicographic order of (x, y, z), lo before hi.

    Corner ``k = 4 i + 2 j + l`` is ``(x_i, y_j, z_l)`` with index 0 = lo, 1 = hi: k = 0 is
    (lo, lo, lo), 1 is (lo, lo, hi), 2 is (lo, hi, lo), ..., 7 is (hi, hi, hi).

    Args:
        lo, hi: (3,) minimum and maximum corner.

    Returns:
        (8, 3) float64.
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"box_corners: lo and hi must have shape (3,), got {lo.shape} and {hi.shape}")
    return np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64)


@dataclass(eq=False)
class SynthObject:
    """A closed object mesh and everything the data engine stores about it.

    Attributes:
        vertices: (V, 3) float64, object frame (see the module docstring), metres.
        faces: (F, 3) int64, closed 2-manifold, counter-clockwise seen from outside.
        family: one of :data:`FAMILIES`, or ``'file'``.
        object_id: integer id stored with every sample.
        corners: (8, 3) float64 bounding-box corners, :func:`box_corners` order.
        vertices_1000: (1000, 3) float64 the surface resampled to exactly 1000 vertices.
        faces_1000: (F', 3) int64 faces of that closed mesh (F' = 2000 - 2 chi: 1996 for genus 0).
        colors: (V, 3) float32 per-vertex albedo in [0, 1], or None when textured.
        uv: (V, 2) float32 texture coordinates (with ``texture``), else None.
        texture: (128, 128, 3) uint8 procedural texture, or None.
        appearance: ``'solid' | 'stripes' | 'checker' | 'noise'``.
        params: the family's dimensions, metres (e.g. ``{'radius': r, 'height': h}``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    family: str
    object_id: int
    corners: np.ndarray
    vertices_1000: np.ndarray
    faces_1000: np.ndarray
    colors: np.ndarray | None
    uv: np.ndarray | None
    texture: np.ndarray | None
    appearance: str
    params: dict = field(default_factory=dict)
    _cache: dict | None = field(default=None, init=False, repr=False)

    def __getstate__(self) -> dict:  # the igl tree is rebuilt after unpickling (worker processes)
        state = self.__dict__.copy()
        state["_cache"] = None
        return state

    def extent(self) -> float:
        """Largest side of the axis-aligned bounding box, metres."""
        return float((self.vertices.max(0) - self.vertices.min(0)).max())

    def _sdf_cache(self) -> MeshSDF:
        if self._cache is None:
            self._cache = MeshSDF(self.vertices, self.faces)
        return self._cache

    def closest_points(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact signed distance, closest surface point and its face, for each query point
        (:meth:`hoikit.geometry.sdf.MeshSDF.closest_points`; the tree is built once per object).

        Args:
            points: (N, 3) object frame, metres.

        Returns:
            ``(sdf (N,) float64, negative inside; closest (N, 3) float64; face (N,) int64)``.
        """
        return self._sdf_cache().closest_points(points)

    def sdf(self, points, sign: str = "pseudonormal") -> np.ndarray:
        """Exact signed distance to the surface, negative inside.

        Args:
            points: (N, 3) object frame, metres.
            sign: ``'pseudonormal'`` (default; see :meth:`closest_points`) or ``'winding'`` (the
                fast winding number sign; the reference, robust to imperfect meshes).

        Returns:
            (N,) float64, metres.
        """
        if sign == "pseudonormal":
            return self.closest_points(points)[0]
        if sign != "winding":
            raise ValueError(f"sign must be 'pseudonormal' or 'winding', got {sign!r}")
        return self._sdf_cache().winding_sdf(points)


# ---------------------------------------------------------------------------------- families
def _lathe_object(corners, radii, segments: int = 48):
    prof_len = float(np.linalg.norm(np.diff(np.asarray(corners, float), axis=0), axis=1).sum())
    prof, _ = rounded_profile(corners, radii, prof_len / segments)
    lat = revolve(prof, _N_THETA)
    return lat.vertices, lat.faces, lat.uv


def _box(rng):
    c = rng.uniform(0.05, 0.20)
    b = rng.uniform(0.03, min(c, 0.12))
    a = rng.uniform(0.015, min(b, 0.08))
    size = np.array([a, b, c])[rng.permutation(3)]
    r = float(rng.uniform(0.08, 0.4) * a) if rng.random() < 0.6 else 0.0
    h = size / 2
    inner = h - r
    area = 2 * (size[0] * size[1] + size[1] * size[2] + size[0] * size[2])
    step = np.sqrt(area / 1800)
    kr = max(2, int(np.ceil(np.pi * r / 4 / step))) if r > 0 else 0
    axes = []
    for i in range(3):
        k = 2 * max(1, int(round(inner[i] / step)))  # even: grid lines on x = 0, y = 0 (uv folds)
        mid = np.linspace(-inner[i], inner[i], k + 1)
        if r > 0:
            mid = np.concatenate([np.linspace(-h[i], -inner[i], kr + 1)[:-1], mid, np.linspace(inner[i], h[i], kr + 1)[1:]])
        axes.append(mid)
    pts, quads, base = [], [], 0
    for ax in range(3):
        b_, c_ = (ax + 1) % 3, (ax + 2) % 3
        nb, nc = len(axes[b_]), len(axes[c_])
        for s in (-1.0, 1.0):
            g = np.zeros((nb, nc, 3))
            g[..., ax] = s * h[ax]
            g[..., b_] = axes[b_][:, None]
            g[..., c_] = axes[c_][None, :]
            idx = base + np.arange(nb * nc).reshape(nb, nc)
            q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
            quads.append(q if s > 0 else q[:, ::-1])  # e_b x e_c = e_ax: counter-clockwise about +ax
            pts.append(g.reshape(-1, 3))
            base += nb * nc
    pts = np.concatenate(pts)
    quads = np.concatenate(quads)
    sharp, inv = np.unique(pts, axis=0, return_inverse=True)
    quads = inv.reshape(-1)[quads]
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int64)
    verts = sharp.copy()
    if r > 0:
        q = np.clip(sharp, -inner, inner)
        dlt = sharp - q
        verts = q + r * dlt / np.linalg.norm(dlt, axis=1, keepdims=True)
    # uv: around the sides (u), and v along bottom -> sides -> top, continuous over the edges.
    hb = 0.5 * (h[0] + h[1])
    rho = np.maximum(np.abs(sharp[:, 0]) / h[0], np.abs(sharp[:, 1]) / h[1])
    z = sharp[:, 2]
    s = np.where(z <= -h[2], rho * hb, np.where(z >= h[2], hb + 2 * h[2] + (1 - rho) * hb, hb + z + h[2]))
    uv = np.stack([np.abs(np.arctan2(sharp[:, 1] / h[1], sharp[:, 0] / h[0])) / np.pi, 1 - s / (2 * hb + 2 * h[2])], 1)
    return verts, faces, uv.astype(np.float32), {"size": size, "radius": r}


def _cylinder(rng):
    R, H = rng.uniform(0.015, 0.05), rng.uniform(0.03, 0.22)
    f = min(rng.uniform(0.001, 0.004), 0.3 * R, 0.15 * H)
    v, fc, uv = _lathe_object([(0, 0), (R, 0), (R, H), (0, H)], [0, f, f, 0])
    return v, fc, uv, {"radius": R, "height": H, "fillet": f}


def _sphere_profile(n: int = 32) -> np.ndarray:
    a = np.linspace(-np.pi / 2, np.pi / 2, n + 1)
    p = np.stack([np.cos(a), np.sin(a)], 1)
    p[[0, -1], 0] = 0.0
    return p


def _sphere(rng):
    R = rng.uniform(0.015, 0.06)
    lat = revolve(R * _sphere_profile(), _N_THETA)
    return lat.vertices, lat.faces, lat.uv, {"radius": R}


def _ellipsoid(rng):
    axes = rng.uniform(0.015, 0.08, 3)
    lat = revolve(_sphere_profile(), _N_THETA)
    return lat.vertices * axes, lat.faces, lat.uv, {"semi_axes": axes}


def _capsule(rng):
    R = rng.uniform(0.012, 0.04)
    L = rng.uniform(0.01, 0.16)
    a = np.linspace(-np.pi / 2, 0, 13)
    bottom = np.stack([R * np.cos(a), -L / 2 + R * np.sin(a)], 1)
    n_side = max(1, int(np.ceil(L / (np.pi * R / 24))))
    side = np.stack([np.full(n_side - 1, R), np.linspace(-L / 2, L / 2, n_side + 1)[1:-1]], 1)
    top = np.stack([R * np.cos(-a[::-1]), L / 2 + R * np.sin(-a[::-1])], 1)
    prof = np.concatenate([bottom, side, top])
    prof[[0, -1], 0] = 0.0
    lat = revolve(prof, _N_THETA)
    return lat.vertices, lat.faces, lat.uv, {"radius": R, "length": L}


def _cone(rng):
    Rb, H = rng.uniform(0.02, 0.06), rng.uniform(0.04, 0.2)
    Rt = 0.0 if rng.random() < 0.35 else rng.uniform(0.2, 1.1) * Rb
    f = min(rng.uniform(0.001, 0.003), 0.2 * Rb)
    if Rt > 0:
        v, fc, uv = _lathe_object([(0, 0), (Rb, 0), (Rt, H), (0, H)], [0, f, f, 0])
    else:
        v, fc, uv = _lathe_object([(0, 0), (Rb, 0), (0, H)], [0, f, 0])
    return v, fc, uv, {"bottom_radius": Rb, "top_radius": Rt, "height": H, "fillet": f}


def _bottle(rng):
    Rb = rng.uniform(0.022, 0.045)
    H = rng.uniform(0.12, 0.25)
    Rn = float(np.clip(rng.uniform(0.3, 0.45) * Rb, 0.008, 0.016))
    Rc = Rn + rng.uniform(0.001, 0.003)
    hc, hn = rng.uniform(0.012, 0.02), rng.uniform(0.015, 0.04)
    hs = rng.uniform(0.15, 0.3) * H
    Hb = H - hs - hn - hc
    corners = [(0, 0), (Rb, 0), (Rb, Hb), (Rn, Hb + hs), (Rn, H - hc), (Rc, H - hc), (Rc, H), (0, H)]
    radii = [0, rng.uniform(0.003, 0.006), rng.uniform(0.6, 1.2) * Rb, rng.uniform(0.5, 1.0) * (Rb - Rn),
             0.0005, 0.0005, 0.0015, 0]
    v, f, uv = _lathe_object(corners, radii, segments=48)
    return v, f, uv, {"body_radius": Rb, "height": H, "neck_radius": Rn, "cap_radius": Rc}


def _mug(rng):
    R, H = rng.uniform(0.03, 0.05), rng.uniform(0.07, 0.12)
    t, tb = rng.uniform(0.003, 0.006), rng.uniform(0.005, 0.01)
    corners = [(0, 0), (R, 0), (R, H), (R - t, H), (R - t, tb), (0, tb)]
    radii = [0, rng.uniform(0.002, 0.006), t, t, rng.uniform(0.003, 0.008), 0]
    step = (2 * R + 2 * H) / 64
    prof, straight = rounded_profile(corners, radii, step)
    w0, w1 = straight[1]  # the outer wall: uniform rows at radius R
    dz = prof[w0 + 1, 1] - prof[w0, 1]
    m = max(2, int(round(rng.uniform(0.008, 0.012) / dz)))

    def rows(zc):
        a = int(round((zc - prof[w0, 1]) / dz - m / 2))
        a = int(np.clip(a, 1, w1 - w0 - m - 1)) + w0
        return a, a + m

    r1, r2 = rows(H * rng.uniform(0.72, 0.8)), rows(H * rng.uniform(0.2, 0.3))
    k = max(2, int(round(rng.uniform(0.012, 0.02) / 2 / (2 * np.pi * R / _N_THETA))))
    skip = np.zeros((len(prof) - 1, _N_THETA), bool)
    cols = np.arange(-k, k) % _N_THETA
    for a, b in (r1, r2):
        skip[np.ix_(np.arange(a, b), cols)] = True
    lat = revolve(prof, _N_THETA, skip)
    hu = R * np.sin(2 * np.pi * k / _N_THETA)
    hv = 0.5 * m * dz
    reach = rng.uniform(0.022, 0.034)
    sq = rng.uniform(2.0, 3.0)
    v, f, n_new = sweep_handle(lat, r1, r2, k, reach, sq, (0.85 * hu, max(0.8 * hv, 0.003)), n_rings=30)
    # Handle uv: u = 0 (the wall's u at angle 0), v = the wall's v at the same height.
    wall_z, wall_v = prof[w0:w1 + 1, 1], lat.uv[lat.grid[w0:w1 + 1, 0], 1]
    hv_uv = np.stack([np.zeros(n_new), np.interp(v[-n_new:, 2], wall_z, wall_v)], 1)
    uv = np.concatenate([lat.uv, hv_uv.astype(np.float32)])
    used, f = np.unique(f, return_inverse=True)  # drop the vertices inside the holes
    v, f, uv = v[used], f.reshape(-1, 3).astype(np.int64), uv[used]
    return v, f, uv, {"radius": R, "height": H, "wall": t, "handle_reach": reach}


def _bowl(rng):
    R = rng.uniform(0.05, 0.1)
    H = rng.uniform(0.35, 0.6) * R
    t = rng.uniform(0.003, 0.006)
    Rb = rng.uniform(0.3, 0.55) * R
    d = np.array([R - Rb, H]) / np.hypot(R - Rb, H)
    o = np.array([Rb, 0.0]) + t * np.array([-d[1], d[0]])  # a point of the inner wall line
    Ri = o[0] + (H - o[1]) / d[1] * d[0]
    Rbi = o[0] + (t - o[1]) / d[1] * d[0]
    ro = rng.uniform(0.4, 0.8) * H
    corners = [(0, 0), (Rb, 0), (R, H), (Ri, H), (Rbi, t), (0, t)]
    v, f, uv = _lathe_object(corners, [0, ro, t, t, max(ro - t, 0.001), 0], segments=48)
    return v, f, uv, {"radius": R, "height": H, "wall": t}


def _torus(rng):
    R = rng.uniform(0.025, 0.09)
    r = rng.uniform(0.006, min(0.4 * R, 0.03))
    nu, nv = 64, 32
    th = 2 * np.pi * np.arange(nu) / nu
    ph = 2 * np.pi * np.arange(nv) / nv
    T, P = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([(R + r * np.cos(P)) * np.cos(T), (R + r * np.cos(P)) * np.sin(T), r * np.sin(P)], -1).reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx, np.roll(idx, -1, 0)
    c, d = np.roll(b, -1, 1), np.roll(a, -1, 1)
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    U, W = np.meshgrid(1 - np.abs(1 - 2 * np.arange(nu) / nu), 1 - np.abs(1 - 2 * np.arange(nv) / nv), indexing="ij")
    return v, f.astype(np.int64), np.stack([U, W], -1).reshape(-1, 2).astype(np.float32), {"major_radius": R, "minor_radius": r}


_BUILDERS = {"box": _box, "cylinder": _cylinder, "sphere": _sphere, "ellipsoid": _ellipsoid, "capsule": _capsule,
             "cone": _cone, "bottle": _bottle, "mug": _mug, "bowl": _bowl, "torus": _torus}


# ---------------------------------------------------------------------------------- appearance
def _color(rng) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.3, 0.9), rng.uniform(0.35, 0.95)), np.float32)


def _upsample(g: np.ndarray, n: int) -> np.ndarray:
    """Bilinear upsampling of a (h, w) grid to (n, n), the grid's corners on the image's corners."""
    y = np.linspace(0, g.shape[0] - 1, n)
    x = np.linspace(0, g.shape[1] - 1, n)
    y0 = np.minimum(y.astype(int), g.shape[0] - 2)
    x0 = np.minimum(x.astype(int), g.shape[1] - 2)
    fy, fx = (y - y0)[:, None], (x - x0)[None, :]
    g00, g01 = g[y0][:, x0], g[y0][:, x0 + 1]
    g10, g11 = g[y0 + 1][:, x0], g[y0 + 1][:, x0 + 1]
    return (1 - fy) * ((1 - fx) * g00 + fx * g01) + fy * ((1 - fx) * g10 + fx * g11)


def _texture(kind: str, rng, n: int = _TEX) -> np.ndarray:
    c1, c2 = _color(rng), _color(rng)
    while np.abs(c1 - c2).sum() < 0.4:  # keep the pattern visible
        c2 = _color(rng)
    t = (np.arange(n) + 0.5) / n
    if kind == "stripes":
        count, duty = rng.integers(3, 11), rng.uniform(0.3, 0.7)
        band = (t * count) % 1.0 < duty
        mix = np.repeat(band[:, None], n, 1) if rng.random() < 0.7 else np.repeat(band[None, :], n, 0)
    elif kind == "checker":
        nu, nv = rng.integers(2, 7), rng.integers(3, 9)
        mix = (np.floor(t[None, :] * nu) + np.floor(t[:, None] * nv)) % 2 == 1
    else:  # noise: two octaves of value noise plus grain
        mix = 0.7 * _upsample(rng.random((5, 5)), n) + 0.3 * _upsample(rng.random((17, 17)), n)
        mix = np.clip((mix - mix.min()) / max(np.ptp(mix), 1e-9) + rng.normal(0, 0.04, (n, n)), 0, 1)
    mix = np.asarray(mix, np.float32)[..., None]
    img = (1 - mix) * c1 + mix * c2
    return np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)


def _spherical_uv(v: np.ndarray) -> np.ndarray:
    r = np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    u = np.abs(np.arctan2(v[:, 1], v[:, 0])) / np.pi
    return np.stack([u, np.arccos(np.clip(v[:, 2] / r, -1, 1)) / np.pi], 1).astype(np.float32)


def _finish(v, f, uv, family, object_id, appearance, rng, params) -> SynthObject:
    """Recentre on the bounding box, add corners, the 1000-vertex mesh and the appearance."""
    v = np.asarray(v, np.float64)
    lo, hi = v.min(0), v.max(0)
    v = np.ascontiguousarray(v - 0.5 * (lo + hi))
    half = 0.5 * (hi - lo)
    f = np.ascontiguousarray(f, dtype=np.int64)
    v1k, f1k = exact_vertex_count(v, f, 1000)
    if appearance is None:
        appearance = APPEARANCES[rng.choice(len(APPEARANCES), p=_APPEARANCE_P)]
    if appearance == "solid":
        colors, tex, uv = np.tile(_color(rng), (len(v), 1)), None, None
    else:
        colors, tex, uv = None, _texture(appearance, rng), np.ascontiguousarray(uv, dtype=np.float32)
    return SynthObject(v, f, family, int(object_id), box_corners(-half, half), v1k, f1k, colors, uv, tex,
                       appearance, params)


def _rng(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return np.random.default_rng(int(seed))
    raise ValueError(f"seed must be a non-negative int or a numpy Generator, got {seed!r}")


def _check_appearance(appearance) -> None:
    if appearance is not None and appearance not in APPEARANCES:
        raise ValueError(f"appearance must be one of {APPEARANCES} or None, got {appearance!r}")


def make_object(family: str, seed: int | np.random.Generator, object_id: int = 0, appearance: str | None = None) -> SynthObject:
    """Build one procedural object of a family, its dimensions and appearance drawn from ``seed``.

    Args:
        family: one of :data:`FAMILIES`.
        seed: int or ``np.random.Generator`` (advanced in place); same seed, same arrays.
        object_id: id stored in the object.
        appearance: one of :data:`APPEARANCES`, or None to draw it (solid 40 %, each texture 20 %).

    Returns:
        :class:`SynthObject` (bounding-box-centred object frame, see the module docstring).
    """
    if family not in _BUILDERS:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    _check_appearance(appearance)
    rng = _rng(seed)
    v, f, uv, params = _BUILDERS[family](rng)
    return _finish(v, f, uv, family, object_id, appearance, rng, params)


def random_object(seed, object_id: int = 0, families: tuple[str, ...] = FAMILIES) -> SynthObject:
    """A procedural object of a family drawn uniformly from ``families``, then :func:`make_object`."""
    families = tuple(families)
    bad = [x for x in families if x not in _BUILDERS]
    if not families or bad:
        raise ValueError(f"families must be a non-empty subset of {FAMILIES}, got {families!r}")
    rng = _rng(seed)
    return make_object(families[int(rng.integers(len(families)))], rng, object_id)


# ---------------------------------------------------------------------------------- files
def _topology_problem(f: np.ndarray) -> str | None:
    """None for a closed 2-manifold (every edge in exactly two faces), else what is wrong."""
    _, count, _ = edge_face_counts(f)
    open_e, nonman = int((count == 1).sum()), int((count > 2).sum())
    if open_e == 0 and nonman == 0:
        return None
    parts = []
    if open_e:
        parts.append(f"{open_e} boundary edges (holes: edges used by one face only)")
    if nonman:
        parts.append(f"{nonman} non-manifold edges (used by more than two faces)")
    return ", ".join(parts)


def load_object_file(path, scale: float | None = None, recentre: bool = True, *, repair: bool = False,
                     object_id: int = 0, appearance: str = "solid", seed: int = 0) -> SynthObject:
    """Load a closed mesh file (anything trimesh reads: OBJ, PLY, STL, GLB/GLTF, OFF, ...) as a
    :class:`SynthObject` of family ``'file'``.

    Vertices are merged by position (uv / normal seams do not open the surface), degenerate faces
    dropped, a scene's meshes concatenated; a closed mesh with inconsistent or inward winding is
    re-oriented (lossless). File textures are not used: the appearance is procedural.

    Args:
        path: mesh file; its units are taken as metres unless ``scale`` is given.
        scale: if given, the mesh is scaled uniformly so that its largest bounding-box side is
            ``scale`` metres.
        recentre: move the bounding-box centre to the origin (otherwise the file's frame is kept).
        repair: for a mesh that is not closed: fill holes (``trimesh.repair``) and, if it is still
            open or non-manifold, re-mesh its winding-number signed distance with marching cubes.
        object_id: id stored in the object.
        appearance: one of :data:`APPEARANCES` (textures get spherical uv).
        seed: draws the colours / texture.

    Raises:
        FileNotFoundError: no such file.
        ValueError: unreadable file, no triangles, or a mesh that is not closed (saying how, and
            how to fix it) when ``repair`` is False.
    """
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"load_object_file: no such file: {path!r}")
    if appearance not in APPEARANCES:
        raise ValueError(f"appearance must be one of {APPEARANCES}, got {appearance!r}")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number of metres (the wanted max extent), got {scale!r}")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as e:  # noqa: BLE001 - any reader failure becomes a ValueError naming the file
        raise ValueError(f"load_object_file: trimesh could not read {path!r}: {type(e).__name__}: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"load_object_file: {path!r} holds no triangle mesh")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    f0 = np.asarray(mesh.faces)
    mesh.update_faces((f0[:, 0] != f0[:, 1]) & (f0[:, 1] != f0[:, 2]) & (f0[:, 0] != f0[:, 2]))  # collapsed by the merge
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    problem = _topology_problem(np.asarray(mesh.faces))
    if problem is not None:
        if not repair:
            raise ValueError(
                f"load_object_file: {path!r} is not a closed (watertight) surface: {problem}. Objects need a "
                "closed mesh for their inside/outside and signed distance. Fix: close the mesh in a mesh "
                "editor, or pass repair=True (fills holes with trimesh.repair, else re-meshes the "
                "winding-number signed distance with marching cubes, which smooths detail below ~1% of "
                "the size).")
        trimesh.repair.fill_holes(mesh)
        if _topology_problem(np.asarray(mesh.faces)) is not None:
            v, f = remesh_winding(np.asarray(mesh.vertices), np.asarray(mesh.faces))
            mesh = trimesh.Trimesh(v, f, process=False)
            if _topology_problem(f) is not None:
                raise ValueError(f"load_object_file: could not repair {path!r} into a closed surface")
    trimesh.repair.fix_winding(mesh)
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    if signed_volume(v, f) < 0:
        f = f[:, ::-1]
    if recentre:
        v = v - 0.5 * (v.min(0) + v.max(0))
    if scale is not None:
        ext = float((v.max(0) - v.min(0)).max())
        if ext <= 0:
            raise ValueError(f"load_object_file: {path!r} has zero extent, cannot scale it")
        v = v * (float(scale) / ext)
    rng = _rng(seed)
    v = np.ascontiguousarray(v)
    f = np.ascontiguousarray(f)
    lo, hi = v.min(0), v.max(0)
    v1k, f1k = exact_vertex_count(v, f, 1000)
    if appearance == "solid":
        colors, tex, uv = np.tile(_color(rng), (len(v), 1)), None, None
    else:
        colors, tex, uv = None, _texture(appearance, rng), _spherical_uv(v - 0.5 * (lo + hi))
    return SynthObject(v, f, "file", int(object_id), box_corners(lo, hi), v1k, f1k, colors, uv, tex, appearance,
                       {"path": path, "scale": scale})
