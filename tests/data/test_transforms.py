"""hoikit.data.transforms: square crops of samples, their intrinsics and keypoints agree."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hoikit.data.transforms import (
    JOINTS_CONTEXT, crop_camera, crop_image, crop_sample, joints_box, square_box,
)
from hoikit.geometry.camera import project


def _sample(H=120, W=160, seed=0):
    rng = np.random.default_rng(seed)
    K = np.array([[200.0, 0.0, 81.0], [0.0, 210.0, 58.0], [0.0, 0.0, 1.0]], np.float32)
    X = np.column_stack([rng.uniform(-0.03, 0.03, 21), rng.uniform(-0.03, 0.03, 21), rng.uniform(0.45, 0.55, 21)])
    uv = project(torch.from_numpy(X[None]), torch.from_numpy(K[None]).double())[0].numpy()
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = np.where(rng.random((H, W)) < 0.5, rng.uniform(0.3, 0.9, (H, W)), 0.0).astype(np.float32)
    return {"rgb": rgb, "depth": depth, "mask_hand": (rng.random((H, W)) < 0.3).astype(np.uint8), "K": K,
            "joints_2d": uv.astype(np.float32), "joints_3d": X.astype(np.float32), "hand_side": "right"}


def test_keypoints_follow_the_crop_camera():
    s = _sample()
    box = joints_box(s["joints_2d"])
    c = crop_sample(s, box, 64)
    # the crop's K projects the unchanged 3D joints onto the moved 2D joints
    uv = project(torch.from_numpy(c["joints_3d"][None]).double(), torch.from_numpy(c["K"][None]).double())[0].numpy()
    assert np.abs(uv - c["joints_2d"]).max() < 1e-3
    assert np.array_equal(c["joints_2d_full"], s["joints_2d"]) and np.array_equal(c["K_full"], s["K"])
    assert c["joints_3d"] is s["joints_3d"] and c["hand_side"] == "right"
    # the joints' box fills 1 / context of the crop, centred
    lo, hi = c["joints_2d"].min(0) + 0.5, c["joints_2d"].max(0) + 0.5
    assert (hi - lo).max() == pytest.approx(64 / JOINTS_CONTEXT, rel=1e-4)
    assert (lo + hi) / 2 == pytest.approx([32.0, 32.0], abs=1e-3)
    assert c["rgb"].shape == (64, 64, 3) and c["rgb"].dtype == np.uint8
    assert c["depth"].shape == (64, 64) and c["mask_hand"].dtype == np.uint8


def test_nearest_crops_keep_values_and_pixels():
    s = _sample()
    # an integer box at unit scale is a plain slice, for every map
    c = crop_sample(s, (30.0, 20.0, 50.0), 50)
    assert np.array_equal(c["rgb"], s["rgb"][20:70, 30:80])
    assert np.array_equal(c["depth"], s["depth"][20:70, 30:80])
    assert np.array_equal(c["mask_hand"], s["mask_hand"][20:70, 30:80])
    # 2x down-sampling by nearest keeps only values of the source (no mixed depths at edges)
    d = crop_image(s["depth"], (10.0, 10.0, 80.0), 40, nearest=True)
    assert set(np.unique(d)) <= set(np.unique(s["depth"]))
    src = s["depth"][10:90, 10:90]
    assert np.array_equal(d, src[1::2, 1::2])  # output centre (i + 0.5) * 2 -> source pixel 2 i + 1
    # outside the image: zeros
    o = crop_image(s["mask_hand"] * 0 + 1, (-20.0, -20.0, 40.0), 40, nearest=True)
    assert o[:20].max() == 0 and o[:, :20].max() == 0 and o[20:, 20:].min() == 1


def test_a_bright_pixel_lands_where_the_crop_camera_puts_it():
    img = np.zeros((100, 100, 3), np.uint8)
    img[37, 61] = 255
    box = (50.0, 30.0, 64.0 / 4)  # 4x up-sampling
    crop = crop_image(img, box, 64)
    iy, ix = np.unravel_index(np.argmax(crop[..., 0]), crop.shape[:2])
    K = np.array([[100.0, 0, 50.0], [0, 100.0, 50.0], [0, 0, 1]])
    X = torch.tensor([[[(61 - 50.0) / 100.0, (37 - 50.0) / 100.0, 1.0]]], dtype=torch.float64)
    u, v = project(X, crop_camera(K, box, 64))[0, 0].tolist()
    # bilinear up-sampling: the peak is one of the two output pixels nearest the projected centre
    assert abs(ix - u) <= 0.5 + 1e-9 and abs(iy - v) <= 0.5 + 1e-9
    assert (u, v) == pytest.approx(((61 + 0.5 - 50) * 4 - 0.5, (37 + 0.5 - 30) * 4 - 0.5))


def test_boxes_and_errors():
    uv = np.array([[10.0, 20.0], [30.0, 60.0], [np.nan, 0.0]])
    x0, y0, side = joints_box(uv, context=2.0)
    assert side == pytest.approx(80.0) and (x0 + side / 2, y0 + side / 2) == pytest.approx((20.5, 40.5))
    assert joints_box(uv, valid=[True, False, False])[2] == 8.0  # one joint: the minimal side
    with pytest.raises(ValueError, match="no valid, finite 2D joint"):
        joints_box(uv, valid=[False, False, True])
    with pytest.raises(ValueError, match=r"\(J, 2\)"):
        joints_box(np.zeros((21, 3)))
    with pytest.raises(ValueError, match="context must be positive"):
        joints_box(uv, context=0)
    with pytest.raises(ValueError, match="nearest=True"):
        crop_image(np.zeros((8, 8), np.float32), (0, 0, 8), 4)
    with pytest.raises(ValueError, match="single-view"):
        crop_sample({"K": np.zeros((2, 3, 3))}, (0, 0, 8), 4)
    assert square_box((100, 200), (10, 20, 30, 40), 1.5) == pytest.approx((-5.0, 10.0, 60.0))
