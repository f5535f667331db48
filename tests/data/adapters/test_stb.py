"""STB adapter on a fixture in the published layout (images/<SEQ>/, labels/<SEQ>_{SK,BB}.mat)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

from hoikit.data.adapters import DatasetFormatError, open_stb
from hoikit.data.adapters._common import rodrigues
from hoikit.data.adapters.stb import BB_K, SK_DEPTH_K, SK_K, SK_ROT_VEC, SK_TRANS_MM
from hoikit.hand.joints import KEYPOINT_NAMES

from .conftest import assert_round_trip, hand_joints, project, read_image, save_image, smooth_image

FRAMES = 2
#: STB's joint names (readme): palm, then little, ring, middle, index, thumb, each MCP -> tip.
STB_NAMES = ["palm"] + [f"{f}_{p}" for f in ("little", "ring", "middle", "index", "thumb") for p in ("mcp", "pip", "dip", "tip")]
#: the same joints in hoikit's vocabulary (the thumb's 4 keypoints are hoikit's CMC, MCP, IP, tip)
_HOIKIT = {"palm": "wrist", "thumb_mcp": "thumb_cmc", "thumb_pip": "thumb_mcp", "thumb_dip": "thumb_ip"}


def write_stb(root, seqs=("B1Counting", "B1Random")):
    """SK colour/depth and BB left/right PNGs with SK and BB labels (mm, STB joint order)."""
    rng = np.random.default_rng(7)
    R, t = rodrigues(SK_ROT_VEC), np.asarray(SK_TRANS_MM)
    truth = {}
    for s, seq in enumerate(seqs):
        color = np.stack([hand_joints(rng, (0.0, 0.0, 0.45)) for _ in range(FRAMES)])  # SK colour frame, m
        bb_left = np.stack([hand_joints(rng, (0.0, 0.0, 0.5)) for _ in range(FRAMES)])
        depth_frame_mm = color * 1000 @ R.T + t  # x_d = R x_c + t: colour -> depth (readme)
        (root / "labels").mkdir(parents=True, exist_ok=True)
        savemat(root / "labels" / f"{seq}_SK.mat", {"handPara": depth_frame_mm.transpose(2, 1, 0)})
        savemat(root / "labels" / f"{seq}_BB.mat", {"handPara": (bb_left * 1000).transpose(2, 1, 0)})
        for i in range(FRAMES):
            for k, name in enumerate(("SK_color", "BB_left", "BB_right")):
                save_image(root / "images" / seq / f"{name}_{i}.png", smooth_image(480, 640, 10 * s + 3 * i + k))
            # a fronto-parallel plane 600 mm in front of the depth camera, R + 256 G
            d = np.full((480, 640), 600, np.int64)
            save_image(root / "images" / seq / f"SK_depth_{i}.png", np.stack([d % 256, d // 256, 0 * d], -1).astype(np.uint8))
        truth[seq] = dict(color=color, bb_left=bb_left)
    return truth


@pytest.fixture(scope="module")
def stb(tmp_path_factory):
    root = tmp_path_factory.mktemp("stb")
    return root, write_stb(root)


def _to_hoikit(j_stb):
    out = np.empty_like(j_stb)
    for p, name in enumerate(STB_NAMES):
        out[KEYPOINT_NAMES.index(_HOIKIT.get(name, name))] = j_stb[p]
    return out


def test_sk_labels_in_the_colour_camera(stb):
    root, truth = stb
    ds = open_stb(root, "test")
    assert len(ds) == 2 * FRAMES and ds.options["camera"] == "SK"
    s = ds[FRAMES + 1]  # B1Random frame 1
    want = _to_hoikit(truth["B1Random"]["color"][1])
    np.testing.assert_allclose(s.joints_3d, want, atol=1e-6)
    np.testing.assert_allclose(s.joints_2d, project(want, SK_K), atol=1e-3)
    np.testing.assert_allclose(s.K, SK_K, atol=1e-4)
    assert (s.sequence_id, s.frame_index, s.hand_side) == (1, 1, "left")
    np.testing.assert_array_equal(s.rgb, read_image(root / "images" / "B1Random" / "SK_color_1.png"))
    # the palm stays in slot 0 by default; the wrist option extrapolates 2 palm - ring MCP
    w = open_stb(root, "test", root_joint="wrist")[FRAMES + 1].joints_3d
    np.testing.assert_allclose(w[0], 2 * want[0] - want[KEYPOINT_NAMES.index("ring_mcp")], atol=1e-6)
    np.testing.assert_allclose(w[1:], want[1:], atol=1e-6)


def test_bb_cameras(stb):
    root, truth = stb
    left, right = open_stb(root, "test", camera="BB_left")[0], open_stb(root, "test", camera="BB_right")[0]
    want = _to_hoikit(truth["B1Counting"]["bb_left"][0])
    np.testing.assert_allclose(left.joints_3d, want, atol=1e-6)
    np.testing.assert_allclose(right.joints_3d, want - [0.120054, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(right.K, BB_K, atol=1e-4)
    np.testing.assert_array_equal(right.rgb, read_image(root / "images" / "B1Counting" / "BB_right_0.png"))


def test_depth_registered_into_the_colour_camera(stb):
    root, _ = stb
    s = open_stb(root, "test", depth=True)[0]
    valid = s.depth > 0
    assert valid.mean() > 0.5
    # the 600 mm plane of the depth camera, seen from the colour camera: z_c = (x_d - t) @ R
    R, t = rodrigues(SK_ROT_VEC), np.asarray(SK_TRANS_MM) / 1000
    corners = np.array([[x, y, 0.6] for x in (-0.3, 0.3) for y in (-0.2, 0.2)])
    zc = ((corners - t) @ R)[:, 2]
    assert zc.min() - 1e-3 <= s.depth[valid].min() and s.depth[valid].max() <= zc.max() + 1e-3
    with pytest.raises(ValueError, match="only for the SK"):
        open_stb(root, "test", camera="BB_left", depth=True)
    assert SK_DEPTH_K[0, 0] > 0


def test_errors(stb, tmp_path):
    root, _ = stb
    with pytest.raises(FileNotFoundError, match="B2Counting"):
        open_stb(root, "train")  # the training sequences B2-B6 are not in this copy
    with pytest.raises(FileNotFoundError, match="images/ and labels/"):
        open_stb(tmp_path, "test")
    (tmp_path / "labels").mkdir()
    (tmp_path / "images" / "B1Counting").mkdir(parents=True)
    savemat(tmp_path / "labels" / "B1Counting_SK.mat", {"handPara": np.zeros((3, 20, 2))})
    with pytest.raises(DatasetFormatError, match=r"\(3, 21, frames\)"):
        open_stb(tmp_path, "test")


def test_round_trip_through_store(stb, tmp_path):
    root, _ = stb
    assert_round_trip("stb", root, "test", tmp_path, {"depth": True})
