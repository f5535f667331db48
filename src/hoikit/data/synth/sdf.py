"""Signed-distance samples of a hand-object pair (the Sensors 2026 RGB-D paper, Sec. 4.3;
DeepSDF-style sampling).

The pair is centred on the hand root (wrist joint) and scaled so that both meshes fit the cube
``[-1, 1]^3``: ``p_n = (x - offset) * scale``. Points are drawn uniformly in the cube and near
each surface (surface points moved by Gaussian noise of two scales, as Park et al. 2019 sample
near-surface points); exact signed distances to the hand and the object (libigl, point-to-triangle
distance with the pseudo-normal sign, negative inside) are computed at every point, and the stored
set holds exactly ``n_inside`` points inside and ``n_outside`` outside each surface plus
``n_uniform`` uniform points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import igl
import numpy as np

from ...geometry.sdf import MeshSDF

__all__ = ["SDFSampleConfig", "SDFSamples", "sdf_samples", "mesh_sdf"]


@dataclass
class SDFSampleConfig:
    """How many SDF samples to store and how near the surface they lie."""

    n_inside: int = 500
    """Points inside each surface (hand and object)."""
    n_outside: int = 500
    """Points outside each surface."""
    n_uniform: int = 500
    """Points uniform in the cube [-1, 1]^3."""
    sigmas: tuple[float, float] = (0.05, 0.015)
    """Std of the near-surface offsets, normalised units (half the points each)."""
    margin: float = 0.9
    """The pair's largest coordinate after centring maps to this (inside the unit cube)."""


@dataclass
class SDFSamples:
    """Output of :func:`sdf_samples`: points (N, 3), sdf_hand (N,), sdf_object (N,) in normalised
    units, offset (3,) metres, scale (scalar, 1/m)."""

    points: np.ndarray
    sdf_hand: np.ndarray
    sdf_object: np.ndarray
    offset: np.ndarray
    scale: float


def mesh_sdf(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) exact signed distance of points to a closed mesh (negative inside), libigl."""
    if len(points) == 0:
        return np.zeros(0)
    return igl.signed_distance(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(vertices, dtype=np.float64),
                               np.ascontiguousarray(faces, dtype=np.int64), sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]


def _surface_points(rng, V, F, n):
    """n area-weighted surface points and their face normals."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(b - a, c - a)
    area = np.linalg.norm(cr, axis=1)
    f = rng.choice(len(F), n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    return w[:, :1] * a[f] + w[:, 1:2] * b[f] + w[:, 2:] * c[f], cr[f] / np.maximum(area[f], 1e-30)[:, None]


def _pick(rng, sd, n_in, n_out, what):
    inside, outside = np.flatnonzero(sd < 0), np.flatnonzero(sd >= 0)
    if len(inside) < n_in or len(outside) < n_out:
        raise RuntimeError(f"{what}: {len(inside)} inside / {len(outside)} outside candidates for {n_in} / {n_out}")
    return np.concatenate([rng.choice(inside, n_in, replace=False), rng.choice(outside, n_out, replace=False)])


def sdf_samples(rng: np.random.Generator, hand_vertices: np.ndarray, hand_faces: np.ndarray, wrist: np.ndarray,
                obj_vertices: np.ndarray | None, obj_faces: np.ndarray | None, config: SDFSampleConfig | None = None,
                obj_sdf: Callable[[np.ndarray], np.ndarray] | None = None) -> SDFSamples:
    """Sample points and their exact signed distances to the hand and the object.

    Near-surface candidates are surface points moved along the face normal by a Gaussian offset
    (two scales, half the points each), the negative half first; the exact distance to their own
    surface decides which ones are kept, so every stored sign is exact.

    Args:
        rng: the sample's generator.
        hand_vertices: (Vh, 3) posed hand, metres; hand_faces (Fh, 3) (closed mesh).
        wrist: (3,) hand root, the centre of the normalised frame.
        obj_vertices, obj_faces: the object mesh (closed), same frame; None for a hand alone
            (``sdf_object`` is then None).
        config: counts and scales.
        obj_sdf: optional exact signed distance of world points to the object, metres (e.g. a
            :class:`~hoikit.data.synth.objects.SynthObject`'s cached ``sdf`` composed with its
            pose), used instead of rebuilding a distance tree per call.

    Returns:
        :class:`SDFSamples`; points ordered hand-inside, hand-outside, object-inside, object-outside,
        uniform.
    """
    c = config or SDFSampleConfig()
    Vh = np.asarray(hand_vertices, np.float64)
    off = np.asarray(wrist, np.float64)
    allv = Vh if obj_vertices is None else np.concatenate([Vh, np.asarray(obj_vertices, np.float64)])
    scale = c.margin / max(float(np.abs(allv - off).max()), 1e-9)
    to_n = lambda x: (x - off) * scale  # noqa: E731
    Vhn = to_n(Vh)
    meshes = [(Vhn, hand_faces)]
    dists = [MeshSDF(Vhn, hand_faces)]  # one distance tree for all the hand's queries
    if obj_vertices is not None:
        Von = to_n(np.asarray(obj_vertices, np.float64))
        meshes.append((Von, obj_faces))
        if obj_sdf is None:
            dists.append(MeshSDF(Von, obj_faces))
        else:
            dists.append(lambda p: np.asarray(obj_sdf(p / scale + off), np.float64) * scale)
    picked, own = [], []
    need = c.n_inside + c.n_outside
    for k, (V, F) in enumerate(meshes):
        got = None
        for attempt in range(4):  # more candidates (and smaller offsets) for thin parts
            n = int(need * (1.15 + 0.5 * attempt))
            p, nrm = _surface_points(rng, V, F, n)
            sig = np.where(np.arange(n) % 2 == 0, c.sigmas[0], c.sigmas[1]) / (1 + attempt)
            delta = np.abs(rng.standard_normal(n)) * sig
            delta[: n * c.n_inside // need] *= -1.0  # inwards for the inside share, outwards for the rest
            p = p + delta[:, None] * nrm
            sd = dists[k](p)
            try:
                sel = _pick(rng, sd, c.n_inside, c.n_outside, "hand" if k == 0 else "object")
                got = (p[sel], sd[sel])
                break
            except RuntimeError:
                continue
        if got is None:
            raise RuntimeError(f"could not draw {c.n_inside} points inside the {'hand' if k == 0 else 'object'} mesh; "
                               "is it closed and outward-facing?")
        picked.append(got[0])
        own.append(got[1])
    uni = rng.uniform(-1, 1, (c.n_uniform, 3))
    P = np.concatenate(picked + [uni])
    # each surface's own candidates already carry their distance to it: query only the rest
    if obj_vertices is None:
        sdf_h, sdf_o = np.concatenate([own[0], dists[0](uni)]), None
    else:
        rest_h = dists[0](np.concatenate([picked[1], uni]))
        rest_o = dists[1](np.concatenate([picked[0], uni]))
        nh = len(picked[0])
        sdf_h = np.concatenate([own[0], rest_h])
        sdf_o = np.concatenate([rest_o[:nh], own[1], rest_o[nh:]])
    return SDFSamples(P.astype(np.float32), sdf_h.astype(np.float32), None if sdf_o is None else sdf_o.astype(np.float32),
                      off.astype(np.float32), float(scale))
