"""What both renderers draw and how: the scene description and the shading model they share.

Conventions (DESIGN.md): camera frame = OpenCV (x right, y down, z forward), the camera at the
origin; meshes are given in the camera frame, metres; intrinsics ``K (3, 3)`` map a camera point to
pixels with ``u = fx x / z + s y / z + cx``, ``v = fy y / z + cy``, where the centre of pixel
(column i, row j) is at ``(u, v) = (i, j)`` (OpenCV). Every pixel is sampled at its centre.

Outputs of a render, per camera:

* ``rgb``: shaded colour, ``albedo * (ambient + sum_i intensity_i * max(0, n . l_i))`` clipped to
  [0, 1], where ``albedo`` is the perspective-correct interpolation of the per-vertex colours (or
  the face's colour for per-face colours, or the texture sampled at the interpolated UV), ``n`` the unit, perspective-correctly interpolated
  vertex normal (area-weighted vertex normals of the posed mesh, re-normalised per pixel) and
  ``l_i`` the unit direction towards light i in the camera frame; background = ``background``.
* ``depth``: z of the nearest surface in the camera frame, metres, 0 where empty.
* ``mask``: instance id of the nearest surface: 0 background, mesh k -> its ``instance_id``
  (default k + 1: hand 1, object 2, ...).
* ``normals`` (optional): the shading normal ``n`` in the camera frame, 0 where empty.

Textures: ``uv (V, 2)`` per vertex, ``u`` along the texture's columns (left to right) and ``v``
along its rows (top to bottom), both in [0, 1] over the whole image, so texel (column i, row j)
has its centre at ``((i + 0.5) / Wt, (j + 0.5) / Ht)``; bilinear filtering, clamped to the edge
(OpenGL's GL_LINEAR + CLAMP_TO_EDGE, ``grid_sample(align_corners=False, padding_mode="border")``).

Only triangles in front of the near plane ``znear`` are drawn (no clipping of straddling triangles
beyond what the rasterisers do; keep meshes in front of the camera).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

__all__ = ["Lights", "MeshInstance", "shade", "DEFAULT_GREY", "texture_array"]

#: Albedo of a mesh given without colours or texture.
DEFAULT_GREY = 0.7


@dataclass
class Lights:
    """Ambient + directional lights, camera frame.

    Attributes:
        ambient: ambient term in [0, 1].
        directions: (L, 3) directions from the surface towards each light (normalised on use),
            camera frame; the default light comes from the camera (towards -z).
        intensities: (L,) intensity of each light.
    """

    ambient: float = 0.35
    directions: tuple[tuple[float, float, float], ...] = ((0.0, -0.3, -1.0),)
    intensities: tuple[float, ...] = (0.75,)

    def direction_array(self) -> np.ndarray:
        d = np.asarray(self.directions, dtype=np.float64).reshape(-1, 3)
        if len(d) != len(self.intensities):
            raise ValueError(f"Lights: {len(d)} directions but {len(self.intensities)} intensities")
        n = np.linalg.norm(d, axis=1, keepdims=True)
        if (n < 1e-12).any():
            raise ValueError("Lights: a light direction is zero")
        return d / n


@dataclass
class MeshInstance:
    """One mesh of a scene.

    Attributes:
        vertices: (V, 3) camera frame, metres (numpy or torch).
        faces: (F, 3) int, counter-clockwise seen from outside.
        colors: (V, 3) per-vertex or (F, 3) per-face colours in [0, 1]; grey when None.
        instance_id: value written to the mask (default: position in the scene + 1).
        uv: (V, 2) texture coordinates (see the module docstring), with ``texture``.
        texture: (Ht, Wt, 3) image, float in [0, 1] or uint8; replaces ``colors`` when given.
    """

    vertices: object
    faces: object
    colors: object | None = None
    instance_id: int | None = None
    uv: object | None = None
    texture: object | None = None
    extra: dict = field(default_factory=dict)


def shade(albedo: Tensor, normals: Tensor, lights: Lights) -> Tensor:
    """The shared shading model: ``albedo * (ambient + sum_i I_i max(0, n . l_i))``, clipped to [0, 1].

    Args:
        albedo: (..., 3) colours in [0, 1].
        normals: (..., 3) unit normals, camera frame.
        lights: :class:`Lights`.

    Returns:
        (..., 3) shaded colours.
    """
    d = torch.as_tensor(lights.direction_array(), dtype=normals.dtype, device=normals.device)
    inten = torch.as_tensor(lights.intensities, dtype=normals.dtype, device=normals.device)
    lam = (torch.clamp(normals @ d.T, min=0.0) * inten).sum(-1, keepdim=True)
    return (albedo * (lights.ambient + lam)).clamp(0.0, 1.0)


def texture_array(texture, name: str = "texture") -> np.ndarray:
    """Validate a texture: (Ht, Wt, 3) float in [0, 1] or uint8 -> float32 (Ht, Wt, 3) in [0, 1]."""
    t = texture.detach().cpu().numpy() if isinstance(texture, Tensor) else np.asarray(texture)
    if t.ndim != 3 or t.shape[2] != 3 or t.shape[0] < 1 or t.shape[1] < 1:
        raise ValueError(f"{name} must have shape (Ht, Wt, 3), got {t.shape}")
    t = t.astype(np.float32) / 255.0 if t.dtype == np.uint8 else t.astype(np.float32)
    if not np.isfinite(t).all() or t.min() < 0 or t.max() > 1:
        raise ValueError(f"{name} values must be finite and in [0, 1] (or uint8)")
    return t
