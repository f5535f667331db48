"""2D hand skeletons drawn over images (Pillow): one palette and one drawer for every overlay
(the photo overlays of :mod:`hoikit.detect`, the da_pose report and predictions, the dataset
contact sheets of :mod:`hoikit.report`)."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..hand.joints import KEYPOINT_PARENTS

__all__ = ["FINGER_COLORS", "BONES", "to_uint8", "draw_skeleton", "draw_skeleton_on"]

#: Bone colours per finger (thumb, index, middle, ring, little), RGB 0-255.
FINGER_COLORS: tuple[tuple[int, int, int], ...] = (
    (230, 60, 60), (60, 200, 60), (60, 140, 255), (240, 200, 40), (220, 80, 220))
#: Skeleton bones as (parent, child) joint pairs of the 21 keypoints, hoikit order.
BONES: tuple[tuple[int, int], ...] = tuple((KEYPOINT_PARENTS[j], j) for j in range(1, 21))

_BOX_COLOR = (255, 220, 0)


def to_uint8(image: Any) -> np.ndarray:
    """An (H, W, 3) uint8 copy of an (H, W, 3) uint8 or (3, H, W) / (H, W, 3) float image in [0, 1]
    (numpy or torch; NaN reads as 0)."""
    if hasattr(image, "detach"):
        image = image.detach().cpu().float().numpy()
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:
        a = np.moveaxis(a, 0, -1)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"expected a (3, H, W) or (H, W, 3) image, got shape {a.shape}")
    if a.dtype != np.uint8:
        a = np.clip(np.nan_to_num(a.astype(np.float64)) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def _joints(j: Any) -> np.ndarray:
    if hasattr(j, "detach"):
        j = j.detach().cpu().numpy()
    j = np.asarray(j, dtype=np.float64)
    if j.shape != (21, 2):
        raise ValueError(f"joints_2d must be (21, 2) pixels, got {j.shape}")
    return j


def draw_skeleton_on(draw, joints_2d: Any, line_width: int, radius: float, bones: bool = True, dots: bool = True,
                     colored: bool = True, scale: float = 1.0) -> None:
    """Draw one skeleton on a ``PIL.ImageDraw.Draw``.

    Args:
        draw: the Pillow drawing context.
        joints_2d: (21, 2) joints in pixels of the unscaled image (pixel centres at integers),
            hoikit order; a skeleton with any non-finite joint is skipped.
        line_width: bone width in pixels of the drawing.
        radius: joint dot radius in pixels of the drawing.
        bones: draw the bones (finger colours, or white when not ``colored``).
        dots: draw the joints (white dots, or grey when not ``colored``, black outline).
        colored: finger colours (else a plain white / grey skeleton, e.g. a reference below).
        scale: zoom from the joints' image to the drawing (pixel centres kept aligned).
    """
    j = _joints(joints_2d)
    if not np.isfinite(j).all():
        return

    def px(p) -> tuple[float, float]:
        return ((float(p[0]) + 0.5) * scale - 0.5, (float(p[1]) + 0.5) * scale - 0.5)

    if bones:
        for p, c in BONES:
            draw.line([px(j[p]), px(j[c])], fill=FINGER_COLORS[(c - 1) // 4] if colored else (255, 255, 255),
                      width=line_width)
    if dots:
        for u, v in (px(q) for q in j):
            draw.ellipse([u - radius, v - radius, u + radius, v + radius],
                         fill=(255, 255, 255) if colored else (200, 200, 200), outline=(0, 0, 0))


def draw_skeleton(image: Any, joints_2d: Any, scale: int = 1, reference: Any = None,
                  boxes: Sequence[tuple[float, float, float, float]] = ()) -> np.ndarray:
    """The image with a hand skeleton drawn over it.

    Args:
        image: (H, W, 3) uint8 or (3, H, W) float in [0, 1].
        joints_2d: (21, 2) joints, pixels of ``image`` (pixel centres at integers), hoikit order.
        scale: integer zoom applied first (nearest neighbour), so small crops get readable lines.
        reference: optional (21, 2) second skeleton (e.g. the ground truth), drawn in white below.
        boxes: rectangles ``(x, y, w, h)`` in pixels of ``image`` drawn in yellow (the bbox, the crop).

    Returns:
        (H * scale, W * scale, 3) uint8.
    """
    from PIL import Image, ImageDraw

    if int(scale) != scale or scale < 1:
        raise ValueError(f"scale must be a positive integer, got {scale}")
    rgb = to_uint8(image)
    _joints(joints_2d)  # the shape is checked even when nothing is drawn
    H, W = rgb.shape[:2]
    im = Image.fromarray(rgb).resize((W * scale, H * scale), Image.NEAREST) if scale > 1 else Image.fromarray(rgb)
    d = ImageDraw.Draw(im)
    side = max(H, W) * scale
    lw, rad = max(1, round(side / 160)), max(1.5, side / 130)
    for x, y, w, h in boxes:
        # the box's edges at pixel borders: x - 0.5 ... x + w - 0.5 in pixels of ``image``
        d.rectangle([(x * scale - 0.5, y * scale - 0.5), ((x + w) * scale - 0.5, (y + h) * scale - 0.5)],
                    outline=_BOX_COLOR, width=lw)
    if reference is not None:
        draw_skeleton_on(d, reference, lw, rad, colored=False, scale=scale)
    draw_skeleton_on(d, joints_2d, lw, rad, scale=scale)
    return np.asarray(im)
