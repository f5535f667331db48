"""Keypoint heatmaps: Gaussian targets from pixel coordinates and their sub-pixel inverse.

Coordinates follow hoikit's OpenCV convention (the centre of image pixel (column i, row j) is at
``(u, v) = (i, j)``). A heatmap at stride ``s`` has cell ``k`` covering image pixels
``k s .. k s + s - 1``, so the cell centre is at image coordinate ``k s + (s - 1) / 2`` and

    u_heatmap = (u_image - (s - 1) / 2) / s.

Targets (Tompson et al. 2014; Wei et al. 2016): ``exp(-|q - c|^2 / (2 sigma^2))`` with peak 1 at the
joint ``c`` (heatmap cells), ``q`` the cell centres. The read-out takes the integer argmax and
refines it per axis with the vertex of the parabola through the log-values of the peak and its
two neighbours (the Taylor / "distribution-aware" refinement of Zhang et al., CVPR 2020): the log
of a sampled Gaussian is exactly quadratic along each axis, so a target's peak is recovered exactly
wherever the peak is not on the map's border.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["HeatmapPeaks", "image_to_heatmap", "heatmap_to_image", "gaussian_heatmaps", "heatmap_argmax"]


@dataclass
class HeatmapPeaks:
    """Result of :func:`heatmap_argmax`.

    Attributes:
        points: (B, J, 2) sub-pixel peak positions, image pixels (u, v).
        confidence: (B, J) heatmap value at the integer peak.
    """

    points: Tensor
    confidence: Tensor


def image_to_heatmap(uv: Tensor, stride: int) -> Tensor:
    """Image pixel coordinates (..., 2) -> heatmap cell coordinates at ``stride``."""
    return (uv - (stride - 1) / 2.0) / stride


def heatmap_to_image(uv: Tensor, stride: int) -> Tensor:
    """Heatmap cell coordinates (..., 2) at ``stride`` -> image pixel coordinates."""
    return uv * stride + (stride - 1) / 2.0


def gaussian_heatmaps(points: Tensor, size: tuple[int, int], stride: int, sigma: float = 1.0) -> Tensor:
    """Gaussian target heatmaps, peak 1 at each joint.

    Args:
        points: (B, J, 2) joints, image pixels (u, v).
        size: ``(h, w)`` of the heatmaps.
        stride: image pixels per heatmap cell.
        sigma: standard deviation, heatmap cells.

    Returns:
        (B, J, h, w) heatmaps, dtype and device of ``points``.
    """
    if points.dim() != 3 or points.shape[-1] != 2:
        raise ValueError(f"points must be (B, J, 2) pixels, got {tuple(points.shape)}")
    if sigma <= 0 or stride < 1:
        raise ValueError(f"need sigma > 0 and stride >= 1, got sigma={sigma}, stride={stride}")
    h, w = int(size[0]), int(size[1])
    c = image_to_heatmap(points, stride)
    xs = torch.arange(w, dtype=points.dtype, device=points.device)
    ys = torch.arange(h, dtype=points.dtype, device=points.device)
    gx = torch.exp(-((xs - c[..., 0:1]) ** 2) / (2 * sigma**2))  # (B, J, w)
    gy = torch.exp(-((ys - c[..., 1:2]) ** 2) / (2 * sigma**2))  # (B, J, h)
    return gy[..., :, None] * gx[..., None, :]


def heatmap_argmax(heatmaps: Tensor, stride: int = 1, eps: float = 1e-10) -> HeatmapPeaks:
    """Sub-pixel peak of every heatmap (no gradient: an argmax read-out).

    Args:
        heatmaps: (B, J, h, w).
        stride: image pixels per heatmap cell (the result is in image pixels).
        eps: floor of the values before the logarithm.

    Returns:
        :class:`HeatmapPeaks`. Offsets are clamped to half a cell; a peak on the border keeps its
        integer position along that axis.
    """
    if heatmaps.dim() != 4:
        raise ValueError(f"heatmaps must be (B, J, h, w), got {tuple(heatmaps.shape)}")
    hm = heatmaps.detach()
    B, J, h, w = hm.shape
    flat = hm.reshape(B, J, -1)
    conf, idx = flat.max(-1)
    iy, ix = idx // w, idx % w
    logh = torch.log(hm.clamp_min(eps))

    def at(y: Tensor, x: Tensor) -> Tensor:
        return logh.reshape(B, J, -1).gather(-1, (y.clamp(0, h - 1) * w + x.clamp(0, w - 1))[..., None])[..., 0]

    def offset(lm: Tensor, l0: Tensor, lp: Tensor, inside: Tensor) -> Tensor:
        den = lm - 2 * l0 + lp
        ok = inside & (den < -1e-12)
        o = 0.5 * (lm - lp) / torch.where(ok, den, -torch.ones_like(den))
        return torch.where(ok, o.clamp(-0.5, 0.5), torch.zeros_like(o))

    l0 = at(iy, ix)
    ox = offset(at(iy, ix - 1), l0, at(iy, ix + 1), (ix > 0) & (ix < w - 1))
    oy = offset(at(iy - 1, ix), l0, at(iy + 1, ix), (iy > 0) & (iy < h - 1))
    uv = torch.stack([ix.to(hm.dtype) + ox, iy.to(hm.dtype) + oy], -1)
    return HeatmapPeaks(points=heatmap_to_image(uv, stride), confidence=conf)
