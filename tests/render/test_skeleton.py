"""2D skeleton overlays: geometry of what is drawn, colours, input checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hoikit.hand.joints import KEYPOINT_PARENTS
from hoikit.render import BONES, FINGER_COLORS, draw_skeleton, draw_skeleton_on, to_uint8


def _straight_index(step: float = 12.0, y: float = 30.0):
    """All joints at (4, 4) but the index finger (joints 5-8), laid along the row ``y`` from x = 10,
    ``step`` pixels apart."""
    j = np.full((21, 2), 4.0)
    j[5:9] = [[10 + k * step, y] for k in range(4)]
    return j


def test_bones_are_the_keypoint_tree_and_colour_their_finger():
    assert BONES == tuple((KEYPOINT_PARENTS[c], c) for c in range(1, 21)) and len(FINGER_COLORS) == 5
    img = np.zeros((64, 64, 3), np.uint8)
    out = draw_skeleton(img, _straight_index())
    assert out.shape == (64, 64, 3) and out.dtype == np.uint8
    index = np.asarray(FINGER_COLORS[1])
    assert all((out[30, x] == index).all() for x in (16, 28, 40))  # between the dots, on the row of the bones
    assert not out[34:].any() and not out[:, 50:].any()  # nothing far from the joints
    assert (out[30, 46] == 255).all() and (out[30, 10] == 255).all()  # white joint dots at the tip and the MCP


def test_scale_zooms_the_image_and_keeps_pixel_centres():
    img = np.zeros((16, 16, 3), np.uint8)
    img[3, 5] = 200
    j = np.full((21, 2), np.nan)
    out = draw_skeleton(img, j, scale=3)  # nothing to draw: the nearest-neighbour zoom only
    assert out.shape == (48, 48, 3) and (out[9:12, 15:18] == 200).all() and out.sum() == 200 * 3 * 9
    assert np.array_equal(draw_skeleton(img, j), img)
    z = draw_skeleton(np.zeros((32, 32, 3), np.uint8), _straight_index(6.0, 10.0) / [2, 1], scale=2)
    # joints 5 and 6 at (5, 10) and (8, 10): zoomed centres (10.5, 20.5) and (16.5, 20.5); the bone between
    assert (z[20, 13] == np.asarray(FINGER_COLORS[1])).all() and (z[20, 16] == 255).all()


def test_boxes_and_a_reference_below():
    img = np.zeros((40, 40, 3), np.uint8)
    out = draw_skeleton(img, _straight_index(y=20.0), reference=_straight_index(y=10.0), boxes=[(2, 2, 36, 34)])
    box = np.asarray([255, 220, 0])
    # the box's edges on the pixel borders x - 0.5 and x + w - 0.5 (Pillow rounds them down)
    assert (out[1, 20] == box).all() and (out[35, 20] == box).all() and (out[20, 1] == box).all()
    assert (out[10, 16] == 255).all() and (out[20, 16] == FINGER_COLORS[1]).all()  # the reference's bone: white


def test_bones_or_dots_only_on_a_drawing():
    from PIL import Image, ImageDraw

    a, b = Image.new("RGB", (64, 64)), Image.new("RGB", (64, 64))
    draw_skeleton_on(ImageDraw.Draw(a), _straight_index(), 1, 1.5, dots=False)
    draw_skeleton_on(ImageDraw.Draw(b), _straight_index(), 1, 1.5, bones=False)
    a, b = np.asarray(a), np.asarray(b)
    assert (a[30, 16] == FINGER_COLORS[1]).all() and not (a == 255).all(-1).any()
    assert not b[30, 16].any() and (b[30, 46] == 255).all()


def test_inputs():
    chw = torch.full((3, 8, 8), 0.5)
    assert (to_uint8(chw) == 128).all() and to_uint8(chw).shape == (8, 8, 3)
    assert (to_uint8(np.full((8, 8, 3), np.nan)) == 0).all()
    with pytest.raises(ValueError, match=r"\(3, H, W\) or \(H, W, 3\)"):
        to_uint8(np.zeros((8, 8)))
    img = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ValueError, match=r"\(21, 2\)"):
        draw_skeleton(img, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="scale"):
        draw_skeleton(img, _straight_index(), scale=0)
