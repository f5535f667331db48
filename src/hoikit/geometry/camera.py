"""Pinhole cameras in the OpenCV frame (x right, y down, z forward), intrinsics ``K (B, 3, 3)``."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["project", "unproject", "crop_intrinsics", "intrinsics_from_fov"]


def _check_K(K: Tensor, B: int) -> None:
    if K.dim() != 3 or K.shape[1:] != (3, 3) or K.shape[0] not in (1, B):
        raise ValueError(f"K must have shape (B, 3, 3) with B={B} (or 1), got {tuple(K.shape)}")


def project(points: Tensor, K: Tensor, eps: float = 1e-9) -> Tensor:
    """Perspective projection ``u = fx x/z + cx``, ``v = fy y/z + cy`` (with skew ``K[0, 1]``).

    Args:
        points: (B, N, 3) points in the camera frame, metres; z must be positive.
        K: (B, 3, 3) intrinsics (or (1, 3, 3) shared).
        eps: lower clamp on z to keep the division finite for points on the camera plane.

    Returns:
        (B, N, 2) pixel coordinates in OpenCV's convention: the centre of pixel (column i, row j)
        is at (u, v) = (i, j), so pixel (0, 0) covers [-0.5, 0.5) x [-0.5, 0.5). hoikit's
        renderers sample every pixel at its centre under this convention.
    """
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must have shape (B, N, 3), got {tuple(points.shape)}")
    _check_K(K, points.shape[0])
    z = points[..., 2:].clamp_min(eps)
    p = points @ K.transpose(1, 2)
    return p[..., :2] / z


def unproject(uv: Tensor, depth: Tensor, K: Tensor) -> Tensor:
    """Back-projection of pixels with metric depth (z, not ray length).

    Args:
        uv: (B, N, 2) pixel coordinates.
        depth: (B, N) z in the camera frame, metres.
        K: (B, 3, 3) intrinsics.

    Returns:
        (B, N, 3) camera-frame points; ``project(unproject(uv, d, K), K) == uv``.
    """
    if uv.dim() != 3 or uv.shape[-1] != 2 or depth.shape != uv.shape[:2]:
        raise ValueError(f"expected uv (B, N, 2) and depth (B, N), got {tuple(uv.shape)} and {tuple(depth.shape)}")
    _check_K(K, uv.shape[0])
    ones = torch.ones_like(uv[..., :1])
    rays = torch.cat([uv, ones], -1) @ torch.linalg.inv(K).transpose(1, 2)
    return rays * depth[..., None]


def crop_intrinsics(K: Tensor, box: Tensor, out_size: tuple[int, int]) -> Tensor:
    """Intrinsics of an image crop resized to ``out_size``, with hoikit's pixel centres at integers.

    The crop covers the region ``[x0 - 0.5, x0 - 0.5 + w] x [y0 - 0.5, y0 - 0.5 + h]`` of the full
    image (pixel ``i`` spans ``[i - 0.5, i + 0.5]``; so ``x0, y0`` is the centre of the crop's
    first source pixel when it starts on the pixel grid), resampled to ``W x H`` pixels whose
    centres are again at integers: ``u' = (u - x0 + 0.5) W / w - 0.5``. For ``w = W`` this is the
    plain shift ``u' = u - x0``.

    Args:
        K: (B, 3, 3) intrinsics of the full image.
        box: (B, 4) crop ``(x0, y0, width, height)`` in pixels of the full image.
        out_size: ``(H, W)`` of the resized crop.

    Returns:
        (B, 3, 3) intrinsics of the crop.
    """
    if box.dim() != 2 or box.shape[-1] != 4:
        raise ValueError(f"box must have shape (B, 4) as (x0, y0, w, h), got {tuple(box.shape)}")
    _check_K(K, box.shape[0])
    H, W = out_size
    sx = W / box[:, 2]
    sy = H / box[:, 3]
    S = torch.zeros(box.shape[0], 3, 3, dtype=K.dtype, device=K.device)
    S[:, 0, 0] = sx
    S[:, 1, 1] = sy
    S[:, 0, 2] = (0.5 - box[:, 0]) * sx - 0.5
    S[:, 1, 2] = (0.5 - box[:, 1]) * sy - 0.5
    S[:, 2, 2] = 1.0
    return S @ K


def intrinsics_from_fov(fov_deg: float, size: tuple[int, int], dtype=torch.float32) -> Tensor:
    """Square-pixel intrinsics with the given horizontal field of view, principal point at the image
    centre ``((W - 1) / 2, (H - 1) / 2)`` (pixel centres at integers).

    Args:
        fov_deg: horizontal field of view in degrees.
        size: ``(H, W)`` image size in pixels.

    Returns:
        (1, 3, 3) intrinsics.
    """
    H, W = size
    f = 0.5 * W / torch.tan(torch.deg2rad(torch.tensor(fov_deg / 2.0, dtype=torch.float64)))
    K = torch.tensor([[f, 0.0, (W - 1) / 2.0], [0.0, f, (H - 1) / 2.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return K.to(dtype)[None]
