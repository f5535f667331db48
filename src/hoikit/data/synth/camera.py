"""Cameras of the data engine: look-at extrinsics, hand-centred crop intrinsics, multi-view rigs.

All cameras are OpenCV pinholes (x right, y down, z forward); an extrinsic ``(R, t)`` maps world
points into the camera: ``x_cam = x @ R.T + t``.
"""

from __future__ import annotations

import numpy as np
from ...geometry.transforms import unit

__all__ = ["look_at", "random_direction", "crop_intrinsics_for", "sample_view", "ring_rig"]


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0]), roll: float = 0.0):
    """World-to-camera extrinsics of a camera at ``eye`` looking at ``target``.

    Args:
        eye, target: (3,) world positions, metres.
        up: (3,) world direction that appears "up" (image -y) before ``roll``.
        roll: in-plane rotation of the image, radians (about the optical axis).

    Returns:
        ``(R (3, 3), t (3,))`` with ``x_cam = x @ R.T + t``; ``target`` lands on the optical axis.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = unit(target - eye)
    if abs(np.dot(z, unit(up))) > 0.99:  # up parallel to the view: pick any perpendicular
        up = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = unit(np.cross(z, up))  # image right; y = z x x points image-down (OpenCV)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    return R, -R @ eye


def random_direction(rng: np.random.Generator) -> np.ndarray:
    """(3,) unit vector uniform on the sphere."""
    v = rng.standard_normal(3)
    return v / max(np.linalg.norm(v), 1e-12)


def crop_intrinsics_for(points_cam: np.ndarray, size: tuple[int, int], fill: float, shift=(0.0, 0.0)) -> np.ndarray:
    """Intrinsics of a hand-centred crop: the points' projection spans ``fill`` of the image.

    The points are projected through a unit-focal camera; the focal length scales their larger
    extent to ``fill * min(H, W)`` pixels and the principal point centres their box, moved by
    ``shift`` (a fraction of the image size), as benchmark crops around a hand box do.

    Args:
        points_cam: (N, 3) points in the camera frame, z > 0, metres.
        size: ``(H, W)`` pixels.
        fill: fraction of the image the points' box spans (0, 1].
        shift: ``(dx, dy)`` offset of the box centre, fractions of ``W`` and ``H``.

    Returns:
        (3, 3) float64 K.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    if (p[:, 2] <= 1e-6).any():
        raise ValueError("crop_intrinsics_for: every point must lie in front of the camera (z > 0)")
    uv = p[:, :2] / p[:, 2:3]
    lo, hi = uv.min(0), uv.max(0)
    H, W = size
    f = fill * min(H, W) / max(float((hi - lo).max()), 1e-9)
    centre = (lo + hi) / 2
    cx = (W - 1) / 2 - f * centre[0] + shift[0] * W
    cy = (H - 1) / 2 - f * centre[1] + shift[1] * H
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def sample_view(rng: np.random.Generator, target: np.ndarray, distance: tuple[float, float], roll: bool = True,
                direction: np.ndarray | None = None):
    """A random camera looking at ``target`` from ``distance`` (uniform range, metres).

    Returns:
        ``(R, t, eye)``; the direction is uniform on the sphere unless given.
    """
    d = random_direction(rng) if direction is None else unit(np.asarray(direction, dtype=np.float64))
    eye = np.asarray(target, dtype=np.float64) + d * rng.uniform(*distance)
    up = random_direction(rng)
    R, t = look_at(eye, target, up, roll=rng.uniform(-np.pi, np.pi) if roll else 0.0)
    return R, t, eye


def ring_rig(num_views: int, target: np.ndarray, radius: float, elevations_deg=(-20.0, 25.0),
             up: np.ndarray = np.array([0.0, 0.0, 1.0]), phase: float = 0.0):
    """A calibrated rig of cameras on a ring (alternating elevations) around ``target``.

    Args:
        num_views: number of cameras.
        target: (3,) the point every camera looks at.
        radius: distance of each camera from the target, metres.
        elevations_deg: elevations the cameras alternate between.
        up: the rig's up axis.
        phase: azimuth of camera 0, radians.

    Returns:
        ``(R (V, 3, 3), t (V, 3))`` world-to-camera extrinsics.
    """
    if num_views < 1:
        raise ValueError(f"num_views must be >= 1, got {num_views}")
    up = unit(np.asarray(up, dtype=np.float64))
    a = unit(np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0.0, 1.0, 0.0]))
    b = np.cross(up, a)
    Rs, ts = [], []
    for k in range(num_views):
        az = phase + 2 * np.pi * k / num_views
        el = np.deg2rad(elevations_deg[k % len(elevations_deg)])
        d = np.cos(el) * (np.cos(az) * a + np.sin(az) * b) + np.sin(el) * up
        R, t = look_at(np.asarray(target) + radius * d, target, up)
        Rs.append(R)
        ts.append(t)
    return np.stack(Rs), np.stack(ts)
