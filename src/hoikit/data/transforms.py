"""Square crops of a sample around its hand, resized to a model's input size, with their intrinsics.

Real datasets come at their own sizes (FreiHAND 224x224, RHD 320x320, STB 640x480, DexYCB 640x480,
...) while a model takes the square crops it was trained on. :func:`crop_sample` cuts the square
``box = (x0, y0, side)`` out of every image of a sample (rgb bilinear and antialiased, masks and
depth nearest, black / 0 outside the image), resizes it to ``out_size`` and carries the intrinsics
and the 2D joints along; 3D quantities stay as they are (a crop is a new camera with the same
centre and orientation: only ``K`` changes, through :func:`hoikit.geometry.camera.crop_intrinsics`).

Boxes are in edge coordinates, as bounding boxes ``x, y, w, h`` usually are: pixel ``i`` spans
``[i, i + 1]``, so a crop covers exactly ``[x0, x0 + side]``. Keypoints are in hoikit's pixel-centre
coordinates (pixel ``i``'s centre at ``i``); a keypoint at ``u`` lands at
``u' = (u + 0.5 - x0) * out_size / side - 0.5`` in the crop.

:func:`joints_box` gives the box the evaluations use when a dataset's images are not at the model's
size: the square of side ``context`` times the longer side of the 2D joints' box, centred on it.
The default context (:data:`JOINTS_CONTEXT` = 1.8) is the median, over synthetic ``paired``
samples, of the training crop's side over the joints' box (measured: 48 samples, median 1.82;
the hand's silhouette spans 1.26x the joints' box and fills 70 % of the crop).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = ["square_box", "joints_box", "crop_image", "crop_camera", "crop_sample", "JOINTS_CONTEXT", "BOX_CONTEXT"]

#: Crop side over the hand bbox's longer side (the synthetic training crops' hand fill is 0.55-0.85).
BOX_CONTEXT = 1.4
#: Crop side over the 2D joints' box's longer side (see the module docstring).
JOINTS_CONTEXT = 1.8

_NEAREST_PREFIXES = ("mask", "depth", "seg")


def square_box(size: tuple[int, int], bbox=None, context: float = BOX_CONTEXT) -> tuple[float, float, float]:
    """``(x0, y0, side)`` of the square crop around ``bbox`` of an image of ``size = (H, W)``.

    Args:
        size: ``(H, W)`` of the image.
        bbox: ``(x, y, w, h)`` in edge coordinates, or ``None`` for the square of side ``max(H, W)``
            centred on the image.
        context: crop side over the bbox's longer side.

    Raises:
        ValueError: a bbox with no pixel inside the image, or a non-positive context.
    """
    H, W = size
    if bbox is None:
        side = float(max(H, W))
        return (W - side) / 2.0, (H - side) / 2.0, side
    if not context > 0:
        raise ValueError(f"context must be positive, got {context}")
    x, y, w, h = (float(v) for v in bbox)
    ix0, iy0, ix1, iy1 = max(x, 0.0), max(y, 0.0), min(x + w, float(W)), min(y + h, float(H))
    if ix1 - ix0 < 1.0 or iy1 - iy0 < 1.0:
        raise ValueError(f"bbox {x:g},{y:g},{w:g},{h:g} holds no pixel of the {W}x{H} image: the crop would be empty")
    side = context * max(w, h)
    return x + w / 2.0 - side / 2.0, y + h / 2.0 - side / 2.0, side


def joints_box(joints_2d, valid=None, context: float = JOINTS_CONTEXT, min_side: float = 8.0) -> tuple[float, float, float]:
    """``(x0, y0, side)``: the square of side ``context * max(w, h)`` of the valid joints' box, centred on it.

    Args:
        joints_2d: (J, 2) keypoints, pixel-centre coordinates.
        valid: optional (J,) bool, the keypoints to use (partial labels).
        context: crop side over the joints' box's longer side.
        min_side: the smallest side (pixels), for one visible joint or a degenerate box.

    Raises:
        ValueError: no valid finite keypoint, a wrong shape or a non-positive context.
    """
    j = np.asarray(joints_2d, dtype=np.float64)
    if j.ndim != 2 or j.shape[-1] != 2:
        raise ValueError(f"joints_2d must have shape (J, 2), got {j.shape}")
    if not context > 0:
        raise ValueError(f"context must be positive, got {context}")
    ok = np.isfinite(j).all(-1)
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        if v.shape != ok.shape:
            raise ValueError(f"valid must have shape {ok.shape}, got {v.shape}")
        ok &= v
    if not ok.any():
        raise ValueError("no valid, finite 2D joint to place the crop around; pass a bbox instead")
    p = j[ok] + 0.5  # pixel centres -> edge coordinates
    lo, hi = p.min(0), p.max(0)
    side = max(context * float((hi - lo).max()), min_side)
    cx, cy = (lo + hi) / 2.0
    return cx - side / 2.0, cy - side / 2.0, side


def crop_image(image: np.ndarray, box: tuple[float, float, float], out_size: int, nearest: bool = False) -> np.ndarray:
    """The square ``box = (x0, y0, side)`` of an image resized to ``out_size x out_size``.

    Args:
        image: (H, W), (H, W, 1) or (H, W, C) array: uint8 colour (bilinear, antialiased), or with
            ``nearest`` a mask / depth / label map of any dtype (nearest neighbour: no mixed values).
        box: the crop in edge coordinates (see the module docstring); may leave the image, where
            the crop is 0 (black, background, no depth).
        out_size: side of the output, pixels.

    Returns:
        (out_size, out_size[, C]) array of the input's dtype and channel layout.
    """
    from PIL import Image

    if out_size < 1:
        raise ValueError(f"out_size must be >= 1, got {out_size}")
    a = np.asarray(image)
    if a.ndim not in (2, 3):
        raise ValueError(f"image must be (H, W) or (H, W, C), got shape {a.shape}")
    x0, y0, side = (float(v) for v in box)
    if not side > 0:
        raise ValueError(f"crop side must be positive, got {side}")
    H, W = a.shape[:2]
    pad_l, pad_t = max(0, math.ceil(-x0)), max(0, math.ceil(-y0))
    pad_r, pad_b = max(0, math.ceil(x0 + side - W)), max(0, math.ceil(y0 + side - H))
    if pad_l or pad_t or pad_r or pad_b:  # zeros just where the box leaves the image (Pillow stops at the border)
        a = np.pad(a, ((pad_t, pad_b), (pad_l, pad_r)) + ((0, 0),) * (a.ndim - 2))
    pil_box = (x0 + pad_l, y0 + pad_t, x0 + pad_l + side, y0 + pad_t + side)
    size = (out_size, out_size)
    if not nearest:
        if a.dtype != np.uint8 or a.ndim != 3:
            raise ValueError(f"bilinear crops take (H, W, C) uint8 colour images, got {a.dtype} {a.shape}; "
                             "pass nearest=True for masks and depth")
        return np.array(Image.fromarray(np.ascontiguousarray(a)).resize(size, Image.BILINEAR, box=pil_box))
    # nearest: sample each output pixel centre's source pixel directly (any dtype, any channel count)
    t = (np.arange(out_size) + 0.5) * side / out_size
    cols = np.clip(np.floor(x0 + pad_l + t).astype(np.int64), 0, a.shape[1] - 1)
    rows = np.clip(np.floor(y0 + pad_t + t).astype(np.int64), 0, a.shape[0] - 1)
    return np.ascontiguousarray(a[rows[:, None], cols[None, :]])


def crop_camera(K, box: tuple[float, float, float], out_size: int):
    """(1, 3, 3) float64 tensor: the intrinsics of the ``box`` crop of an image with intrinsics K (3, 3).

    ``box`` is in edge coordinates, i.e. the region ``[x0 - 0.5, x0 - 0.5 + side]`` in hoikit's
    pixel-centre coordinates, which is what ``crop_intrinsics`` takes for ``(x0, y0, side, side)``.
    """
    import torch

    from ..geometry.camera import crop_intrinsics

    x0, y0, side = (float(v) for v in box)
    b = torch.tensor([[x0, y0, side, side]], dtype=torch.float64)
    return crop_intrinsics(torch.as_tensor(np.asarray(K, dtype=np.float64)).reshape(1, 3, 3), b, (out_size, out_size))


def crop_points_2d(points: np.ndarray, box: tuple[float, float, float], out_size: int) -> np.ndarray:
    """(..., 2) pixel-centre keypoints of the full image -> those of the crop (module docstring)."""
    x0, y0, side = (float(v) for v in box)
    s = out_size / side
    p = np.asarray(points, dtype=np.float64)
    return np.stack([(p[..., 0] + 0.5 - x0) * s - 0.5, (p[..., 1] + 0.5 - y0) * s - 0.5], -1)


def crop_sample(sample: Mapping[str, Any], box: tuple[float, float, float], out_size: int) -> dict[str, Any]:
    """A single-view sample (a dict of :data:`hoikit.data.schema.FIELDS` arrays) cropped to ``box``.

    ``rgb`` and ``rgb_*`` are resampled bilinearly; ``mask*``, ``depth*`` and ``seg*`` by nearest
    neighbour; ``K`` becomes the crop's intrinsics and ``joints_2d`` (and any ``*_2d`` keypoints)
    move with it; the uncropped ``K`` and ``joints_2d`` are kept as ``K_full`` and
    ``joints_2d_full`` (metrics in the dataset's own pixels). Everything else is returned unchanged.

    Raises:
        ValueError: a multi-view sample, or a sample without ``K``.
    """
    if "K" not in sample:
        raise ValueError("crop_sample needs the sample's intrinsics K")
    K = np.asarray(sample["K"], dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"crop_sample takes single-view samples (K of shape (3, 3)), got K of shape {K.shape}")
    out: dict[str, Any] = {}
    for key, value in sample.items():
        if key == "K":
            out["K_full"] = K.astype(np.asarray(value).dtype)
            out["K"] = crop_camera(K, box, out_size)[0].numpy().astype(np.asarray(value).dtype)
        elif key.endswith("_2d"):
            out[f"{key}_full"] = value
            out[key] = crop_points_2d(value, box, out_size).astype(np.asarray(value).dtype)
        elif key == "rgb" or key.startswith("rgb_"):
            out[key] = crop_image(value, box, out_size)
        elif key.startswith(_NEAREST_PREFIXES) and np.ndim(value) >= 2:
            out[key] = crop_image(value, box, out_size, nearest=True)
        else:
            out[key] = value
    return out
