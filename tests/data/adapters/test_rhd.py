"""RHD adapter on a fixture in the RHD_published_v2 layout (anno_*.pickle, colour/mask/depth PNGs)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from hoikit.data.adapters import DatasetFormatError, open_rhd
from hoikit.hand.joints import KEYPOINT_NAMES

from .conftest import assert_round_trip, hand_joints, project, read_image, save_image, smooth_image

K = np.array([[283.1, 0.0, 160.0], [0.0, 283.1, 160.0], [0.0, 0.0, 1.0]], dtype=np.float32)
#: RHD's per-hand order (README): wrist, then thumb .. pinky, each tip -> MCP
RHD_NAMES = ["wrist"] + [f"{f}_{p}" for f in ("thumb", "index", "middle", "ring", "little") for p in ("tip", "dip", "pip", "mcp")]
_HOIKIT = {"thumb_dip": "thumb_ip", "thumb_pip": "thumb_mcp", "thumb_mcp": "thumb_cmc"}


def write_rhd(root, split="evaluation", ids=(0, 1, 2)):
    """Sample 0: the left hand dominates the mask; samples 1, 2: the right hand."""
    rng = np.random.default_rng(11)
    d = root / split
    anno = {}
    for k, sid in enumerate(ids):
        left, right = hand_joints(rng, (-0.1, 0.0, 0.6)), hand_joints(rng, (0.1, 0.0, 0.6))
        xyz = np.concatenate([left, right]).astype(np.float32)
        uv = project(xyz, K)
        vis = rng.random(42) > 0.3
        anno[sid] = {"xyz": xyz, "uv_vis": np.concatenate([uv, vis[:, None]], 1).astype(np.float32), "K": K}
        mask = np.zeros((320, 320), np.uint8)
        mask[:, :20] = 1  # the person
        mask[50:150, 30:130] = 5 if k == 0 else 0  # left index finger part
        mask[60:100, 200:240] = 20  # right hand
        save_image(d / "mask" / f"{sid:05d}.png", mask)
        save_image(d / "color" / f"{sid:05d}.png", smooth_image(320, 320, k))
        depth_m = 0.3 + 0.001 * np.arange(320)[None, :].repeat(320, 0)
        code = np.rint(depth_m / 5.0 * (2**16 - 1)).astype(np.int64)
        save_image(d / "depth" / f"{sid:05d}.png", np.stack([code // 256, code % 256, 0 * code], -1).astype(np.uint8))
    with open(d / f"anno_{split}.pickle", "wb") as fh:
        pickle.dump(anno, fh, protocol=2)
    return anno


@pytest.fixture(scope="module")
def rhd(tmp_path_factory):
    root = tmp_path_factory.mktemp("RHD_published_v2")
    return root, write_rhd(root)


def _expected(xyz42, side):
    hand = xyz42[:21] if side == "left" else xyz42[21:]
    out = np.empty_like(hand)
    for p, name in enumerate(RHD_NAMES):
        out[KEYPOINT_NAMES.index(_HOIKIT.get(name, name))] = hand[p]
    return out


def test_hand_choice_order_and_labels(rhd):
    root, anno = rhd
    ds = open_rhd(root, "evaluation")
    assert len(ds) == 3
    for sid, side in ((0, "left"), (1, "right")):
        s, a = ds[sid], anno[sid]
        assert s.hand_side == side and s.sample_id == sid
        np.testing.assert_array_equal(s.joints_3d, _expected(a["xyz"], side))
        # projecting the joints with K gives RHD's own 2D labels, visibility follows
        np.testing.assert_allclose(project(s.joints_3d, s.K), s.joints_2d, atol=1e-3)
        np.testing.assert_array_equal(s.joints_2d, _expected(a["uv_vis"][:, :2], side))
        np.testing.assert_array_equal(s.joint_visible, _expected(a["uv_vis"][:, 2:], side)[:, 0] == 1)
    m0, m1 = ds[0].mask_hand, ds[1].mask_hand
    assert m0.sum() == 100 * 100 and m1.sum() == 40 * 40 and m0[60, 210] == 0
    s = ds[2]
    np.testing.assert_allclose(s.depth[5], 0.3 + 0.001 * np.arange(320), atol=5.0 / 2**16)
    np.testing.assert_array_equal(s.rgb, read_image(root / "evaluation" / "color" / "00002.png"))
    forced = open_rhd(root, "evaluation", hand="right")[0]
    assert forced.hand_side == "right" and forced.mask_hand.sum() == 40 * 40


def test_errors(rhd, tmp_path):
    root, _ = rhd
    with pytest.raises(FileNotFoundError, match=r"anno_training\.pickle|training"):
        open_rhd(root, "training")
    with pytest.raises(ValueError, match="unknown split"):
        open_rhd(root, "val")
    d = tmp_path / "evaluation"
    for sub in ("color", "mask", "depth"):
        (d / sub).mkdir(parents=True)
    with open(d / "anno_evaluation.pickle", "wb") as fh:
        pickle.dump({0: {"xyz": np.zeros((21, 3)), "uv_vis": np.zeros((21, 3)), "K": np.eye(3)}}, fh, protocol=2)
    with pytest.raises(DatasetFormatError, match=r"\(42, 3\)"):
        open_rhd(tmp_path, "evaluation")
    with open(d / "anno_evaluation.pickle", "wb") as fh:
        pickle.dump({0: {"xyz": np.zeros((42, 3)), "K": DatasetFormatError}}, fh)  # a class: refused
    with pytest.raises(DatasetFormatError, match="refusing"):
        open_rhd(tmp_path, "evaluation")


def test_round_trip_through_store(rhd, tmp_path):
    root, _ = rhd
    assert_round_trip("rhd", root, "evaluation", tmp_path)


def test_maker_and_dataset_pickle(rhd):
    """``hoikit data convert --workers N`` and DataLoader workers pickle the maker / dataset."""
    from hoikit.data.adapters import AdapterMaker

    root, _ = rhd
    m = AdapterMaker("rhd", str(root), "evaluation", {"depth": False})
    a = m(1)
    m2 = pickle.loads(pickle.dumps(m))
    assert m2._ds is None
    b = m2(1)
    assert np.array_equal(a.joints_3d, b.joints_3d) and b.depth is None
    ds = pickle.loads(pickle.dumps(open_rhd(root)))
    assert len(ds) == 3 and ds[0].hand_side == "left"
