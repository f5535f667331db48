"""A figure of :func:`.fit_detect.detect_views`: each view with its detected keypoints and the boxes searched."""

from __future__ import annotations

import numpy as np
from torch import Tensor

from ...geometry import project
from .fit_detect import MultiViewDetections
from .views import ObservedViews

__all__ = ["draw_detections"]


def draw_detections(views: ObservedViews, detections: MultiViewDetections, reference: Tensor | None = None,
                    scale: int = 2) -> np.ndarray:
    """A strip of the views with their detected keypoints and the boxes searched (yellow).

    Args:
        views: the views the detections were made in.
        detections: their :class:`MultiViewDetections`.
        reference: optional (21, 3) world joints (the ground truth), drawn in white.
        scale: integer zoom of each view.

    Returns:
        (H * scale, V * W * scale, 3) uint8; a view whose keypoints were not used in the
        triangulation has a red bar under it, one without a detection a grey one.
    """
    from PIL import Image, ImageDraw

    from ...render.skeleton import draw_skeleton, draw_skeleton_on, to_uint8

    if len(detections.views) != views.num_views:
        raise ValueError(f"detections hold {len(detections.views)} views, the views {views.num_views}")
    cols = []
    for r in detections.views:
        v = r.view
        ref = None
        if reference is not None:
            ref = project((reference.double() @ views.cam_R[v].double().T + views.cam_t[v].double())[None],
                          views.K[v].double()[None])[0]
        boxes = [b for _, b in r.tried if b is not None]
        if r.detection is not None:
            img = draw_skeleton(views.rgb[v], r.detection.keypoints_2d, scale=scale, reference=ref, boxes=boxes)
        else:  # the boxes and the reference only
            rgb = to_uint8(views.rgb[v])
            H, W = rgb.shape[:2]
            im = Image.fromarray(rgb).resize((W * scale, H * scale), Image.NEAREST)
            d = ImageDraw.Draw(im)
            lw = max(1, round(max(H, W) * scale / 160))
            for x, y, w, h in boxes:
                d.rectangle([(x * scale - 0.5, y * scale - 0.5), ((x + w) * scale - 0.5, (y + h) * scale - 0.5)],
                            outline=(255, 220, 0), width=lw)
            if ref is not None:
                draw_skeleton_on(d, ref, lw, max(1.5, max(H, W) * scale / 130), colored=False, scale=scale)
            img = np.asarray(im)
        if not r.used:
            img = img.copy()
            img[-3 * scale:] = (200, 30, 30) if r.detection is not None else (128, 128, 128)
        cols.append(img)
    return np.concatenate(cols, 1)
