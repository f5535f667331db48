"""View-canonical object labels: the box corners and the template vertices the network is trained on.

Why. A data engine's object box (``object_corners``) lives in the object's own frame. For a
symmetric object (a sphere, cylinder, bottle, bowl, torus: most of the engine's families) the
rotation about the symmetry axis is invisible in the image, so the box's corners -- and a
shrink-wrap of the template in that frame -- are not a function of the input: a network regressing
them learns their mean, and the 8 corners collapse to the centre (the first 1500-step run did
exactly this: corner error 9.3 cm while the centre error was 2-3 cm).

What. Labels in a frame built only from things the network sees (the Sensors 2026 RGB-D paper does
not specify one; this is our choice):

* origin ``c``: the object's centre (the data engine's object-frame origin, camera frame);
* ``z``: the viewing direction ``c / |c|``;
* ``x``: the direction from the object to the hand's wrist, made orthogonal to ``z`` (camera x when
  the wrist lies on the viewing ray, within 1 mm); ``y = z x x``.

The box is the object's axis-aligned box in that frame; the template is shrink-wrapped in the
box's normalised coordinates (``(u - m) / h`` for box centre ``m`` and half-extents ``h``), so the
ground-truth vertex ``i`` lies on the ray through the point where the network's initial mesh puts
it (:func:`.mam.box_trilinear` of the template sphere). Both are exactly equivariant to a rotation
of the camera about any axis through its centre (the frame rotates with the scene), so
:func:`.batch.rotate_batch` may rotate them as it rotates every other label.
"""

from __future__ import annotations

import numpy as np

from ...data.synth.objects import box_corners
from .graphs import shrink_wrap

__all__ = ["object_view_frame", "canonical_object_box", "canonical_object_labels"]


def object_view_frame(center, wrist) -> np.ndarray:
    """The view-canonical object frame (see the module docstring).

    Args:
        center: (3,) object centre, camera frame, metres (in front of the camera).
        wrist: (3,) hand wrist, camera frame.

    Returns:
        (3, 3) float64 rotation whose columns are the frame's x, y, z axes in camera coordinates.

    Raises:
        ValueError: a wrong shape, a non-finite value, or a centre at the camera.
    """
    c, w = np.asarray(center, np.float64), np.asarray(wrist, np.float64)
    if c.shape != (3,) or w.shape != (3,):
        raise ValueError(f"object_view_frame: center and wrist must have shape (3,), got {c.shape} and {w.shape}")
    if not (np.isfinite(c).all() and np.isfinite(w).all()):
        raise ValueError("object_view_frame: center or wrist contains NaN or inf")
    n = np.linalg.norm(c)
    if n < 1e-6:
        raise ValueError("object_view_frame: the object centre is at the camera centre; no viewing direction")
    z = c / n
    d = w - c
    d = d - (d @ z) * z
    if np.linalg.norm(d) < 1e-3:
        d = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        d = d - (d @ z) * z
    x = d / np.linalg.norm(d)
    return np.stack([x, np.cross(z, x), z], 1)


def _in_frame(vertices, center, wrist) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise ValueError(f"canonical object labels: vertices must have shape (V, 3) with V >= 3, got {v.shape}")
    c = np.asarray(center, np.float64)
    F = object_view_frame(c, wrist)
    return (v - c) @ F, F, c


def canonical_object_box(vertices, center, wrist) -> np.ndarray:
    """The object's box in its view-canonical frame: (8, 3) float64 corners, camera frame
    (:func:`hoikit.data.synth.objects.box_corners` order of the frame's axes). Arguments as
    :func:`canonical_object_labels` (no faces needed)."""
    u, F, c = _in_frame(vertices, center, wrist)
    return box_corners(u.min(0), u.max(0)) @ F.T + c


def canonical_object_labels(vertices, faces, center, wrist) -> tuple[np.ndarray, np.ndarray]:
    """Box corners and template shrink-wrap of an object in its view-canonical frame.

    Args:
        vertices: (V, 3) object mesh, camera frame, metres.
        faces: (F, 3) its triangles.
        center: (3,) its centre (the object translation), camera frame.
        wrist: (3,) the hand's wrist, camera frame.

    Returns:
        ``(corners, wrap)``: (8, 3) box corners in :func:`hoikit.data.synth.objects.box_corners`
        order of the frame's axes, and (1000, 3) template vertices on the object's surface
        (:func:`.graphs.shrink_wrap` order), both float64, camera frame.

    Raises:
        ValueError: bad shapes or values (see :func:`object_view_frame`, :func:`.graphs.shrink_wrap`).
    """
    u, F, c = _in_frame(vertices, center, wrist)
    lo, hi = u.min(0), u.max(0)
    m, h = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-5)
    wrap_n = shrink_wrap((u - m) / h, faces, center=np.zeros(3)).double().numpy()
    corners = box_corners(lo, hi) @ F.T + c
    wrap = (wrap_n * h + m) @ F.T + c
    return corners, wrap
