"""DexYCB adapter on a fixture in the published layout (dex-ycb-toolkit): 10 subjects x 100 sequences
with meta.yml, calibration/, models/, and the frames of two s0 test sequences."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hoikit.data.adapters import DatasetFormatError, open_dexycb
from hoikit.data.adapters._yaml import parse_yaml
from hoikit.data.adapters.dexycb import SERIALS, SUBJECTS, YCB_CLASSES

from .conftest import assert_round_trip, mano_forward, mano_model, project, read_image, save_image

NUM_FRAMES = 6
OBJ_LO, OBJ_HI = np.array([-0.02, -0.03, -0.015]), np.array([0.02, 0.03, 0.015])
ACTIVE = {4: "right", 9: "left"}  # subject 3's sequences with frames (both s0 test sequences: i % 5 == 4)


def _box_obj(lo, hi) -> str:
    import itertools

    v = list(itertools.product(*zip(lo, hi)))
    f = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2), (3, 4, 8), (3, 8, 7), (1, 3, 7), (1, 7, 5),
         (2, 6, 8), (2, 8, 4)]
    return "".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in f)


def _depth_mm(f: int) -> np.ndarray:
    return np.repeat((np.arange(480) * 3 + 400 + 100 * f)[:, None], 640, 1).astype(np.uint16)


def _K(c: int) -> np.ndarray:
    return np.array([[610.0 + c, 0.0, 320.0 + 0.5 * c], [0.0, 611.0 + c, 240.0 - 0.5 * c], [0.0, 0.0, 1.0]])


def write_dexycb(root, mano_dir):
    """The DexYCB layout. Subject 3 (s0 test), sequences 4 (right hand) and 9 (left hand) hold 6 frames
    per camera; every other sequence has num_frames 0. Frame 5 of camera 0 of sequence 4 has no hand;
    the grasped object touches the hand in frame 0 and is 30 cm away in the other frames."""
    calib = root / "calibration"
    for c, s in enumerate(SERIALS):  # PyYAML block style (default_flow_style=False)
        K = _K(c)
        (calib / "intrinsics").mkdir(parents=True, exist_ok=True)
        (calib / "intrinsics" / f"{s}_640x480.yml").write_text(
            f"color:\n  fx: {K[0, 0]}\n  fy: {K[1, 1]}\n  ppx: {K[0, 2]}\n  ppy: {K[1, 2]}\n"
            f"depth:\n  fx: 385.0\n  fy: 385.0\n  ppx: 320.0\n  ppy: 240.0\n")
    rng = np.random.default_rng(0)
    betas = {side: rng.normal(0, 0.5, 10) for side in ("right", "left")}
    for side in ("right", "left"):  # PyYAML flow style for the betas list
        d = calib / f"mano_20200820-subject-03_{side}"
        d.mkdir(parents=True)
        (d / "mano.yml").write_text("betas: [" + ", ".join(repr(float(b)) for b in betas[side]) + "]\n")
    (root / "models" / YCB_CLASSES[14]).mkdir(parents=True)
    (root / "models" / YCB_CLASSES[14] / "textured_simple.obj").write_text(_box_obj(OBJ_LO, OBJ_HI))
    truth = {}
    for si, subj in enumerate(SUBJECTS):
        for q in range(100):
            seq = root / subj / f"2020{si:04d}_{q:06d}"
            seq.mkdir(parents=True)
            nf = NUM_FRAMES if (si == 2 and q in ACTIVE) else 0
            side = ACTIVE.get(q, "right")
            seq.joinpath("meta.yml").write_text(
                "extrinsics: '20200702_151821'\nmano_calib:\n- 20200820-subject-03_" + side + "\nmano_sides:\n- " + side +
                f"\nnum_frames: {nf}\nserials:\n" + "".join(f"- '{s}'\n" for s in SERIALS) +
                "ycb_grasp_ind: 1\nycb_ids:\n- 2\n- 14\n")
            if not nf:
                continue
            model = mano_model(mano_dir, side, use_pca=True, ncomps=45, flat_hand_mean=False)
            poses = np.zeros((8, nf, 51), np.float32)
            poses[..., :48] = rng.normal(0, 0.3, (8, nf, 48))
            poses[..., 48:] = np.array([[[0.01 * c, -0.02, 0.6 + 0.01 * f] for f in range(nf)] for c in range(8)])
            V, J = mano_forward(model, poses[..., :48].reshape(-1, 48), betas[side], poses[..., 48:].reshape(-1, 3))
            for c, s in enumerate(SERIALS):
                cam = seq / s
                cam.mkdir()
                for f in range(nf):
                    pose_m = poses[c, f][None].copy()
                    verts, joints = V[c * nf + f], J[c * nf + f]
                    no_hand = (q == 4 and c == 0 and f == 5)
                    if no_hand:
                        pose_m[:] = 0
                    j3 = -np.ones((1, 21, 3), np.float32) if no_hand else joints[None].astype(np.float32)
                    j2 = -np.ones((1, 21, 2), np.float32) if no_hand else project(joints, _K(c))[None].astype(np.float32)
                    center = verts[100] + (0 if f == 0 else np.array([0.0, 0.0, 0.3]))
                    R = np.eye(3)
                    pose_y = np.stack([np.concatenate([np.eye(3), [[0.3], [0.1], [0.9]]], 1),
                                       np.concatenate([R, center[:, None]], 1)]).astype(np.float32)
                    seg = np.zeros((480, 640), np.uint8)
                    seg[100:200, 100:300] = 255
                    seg[250:300, 200:260] = 14
                    seg[300:350, 400:460] = 2
                    np.savez_compressed(cam / f"labels_{f:06d}.npz", seg=seg, pose_y=pose_y, pose_m=pose_m,
                                        joint_3d=j3, joint_2d=j2)
                    col = np.zeros((480, 640, 3), np.uint8)
                    col[..., 0], col[..., 1], col[..., 2] = 10 * c, 20 * f, 30
                    save_image(cam / f"color_{f:06d}.jpg", col)
                    save_image(cam / f"aligned_depth_to_color_{f:06d}.png",
                               _depth_mm(f))
                    truth[(q, c, f)] = dict(pose_m=pose_m, verts=verts, joints=j3[0], j2=j2[0], pose_y=pose_y,
                                            seg=seg, betas=betas[side], side=side, no_hand=no_hand)
    return truth


@pytest.fixture(scope="module")
def dexycb(tmp_path_factory, mano_dir):
    root = tmp_path_factory.mktemp("dexycb")
    return root, write_dexycb(root, mano_dir)


def _index(q: int, c: int, f: int) -> int:
    """Toolkit index in s0_test: subject 3's sequences 4 then 9 come first, camera-major, frame-minor."""
    return (0 if q == 4 else 8 * NUM_FRAMES) + c * NUM_FRAMES + f


def test_toolkit_order_and_exact_values(dexycb):
    root, truth = dexycb
    ds = open_dexycb(root, "s0_test", filtered=False)
    assert len(ds) == 2 * 8 * NUM_FRAMES
    i = _index(4, 3, 2)
    s, t = ds[i], truth[(4, 3, 2)]
    assert s.sample_id == i and s.source == "dexycb:s0:test" and (s.sequence_id, s.frame_index) == (0, 2)
    np.testing.assert_allclose(s.K, _K(3), atol=1e-4)
    np.testing.assert_array_equal(s.joints_3d, t["joints"])
    np.testing.assert_array_equal(s.joints_2d, t["j2"])
    np.testing.assert_allclose(project(s.joints_3d, s.K), s.joints_2d, atol=1e-3)  # the dataset's own 2D labels
    assert s.hand_side == "right" and np.allclose(s.hand_shape, t["betas"])
    np.testing.assert_array_equal(s.hand_trans, t["pose_m"][0, 48:])
    np.testing.assert_array_equal(s.mask_hand, (t["seg"] == 255).astype(np.uint8))
    np.testing.assert_array_equal(s.mask_object, (t["seg"] == 14).astype(np.uint8))
    dep = _depth_mm(2) / 1000.0
    np.testing.assert_allclose(s.depth, dep, atol=1e-6)
    np.testing.assert_array_equal(s.rgb, read_image(root / ds.sequences[0] / SERIALS[3] / "color_000002.jpg"))
    assert s.object_id == 14 and s.object_family == "025_mug"
    P = t["pose_y"][1].astype(np.float64)
    np.testing.assert_allclose(s.object_t, P[:, 3], atol=1e-7)
    from hoikit.data.synth.objects import box_corners

    np.testing.assert_allclose(s.object_corners, box_corners(OBJ_LO, OBJ_HI) @ P[:, :3].T + P[:, 3], atol=1e-6)
    assert s.hand_pose is None and s.hand_vertices is None  # no MANO model given
    empty = ds[_index(4, 0, 5)]
    assert empty.joints_3d is None and empty.joints_2d is None and empty.hand_trans is None


def test_mano_parameters_give_the_meshes(dexycb, mano_dir):
    root, truth = dexycb
    ds = open_dexycb(root, "s0_test", filtered=False, mano=mano_dir)
    for q, c, f in ((4, 1, 3), (9, 2, 4)):
        s, t = ds[_index(q, c, f)], truth[(q, c, f)]
        assert s.hand_side == t["side"]
        # hoikit's convention: flat-mean axis-angle; a flat-mean model reproduces the PCA / mean-pose mesh
        flat = mano_model(mano_dir, t["side"], flat_hand_mean=True)
        v, j = mano_forward(flat, s.hand_pose, s.hand_shape, s.hand_trans)
        np.testing.assert_allclose(v, t["verts"], atol=2e-6)
        np.testing.assert_allclose(j, s.joints_3d, atol=2e-6)
        np.testing.assert_allclose(s.hand_vertices, t["verts"], atol=2e-6)


def test_filtered_split_list_and_contact_rule(dexycb, mano_dir, tmp_path):
    root, _ = dexycb
    with pytest.raises(FileNotFoundError, match=r"test_s0_5k\.json"):
        open_dexycb(root, "s0_test")  # the Sensors 2026 RGB-D paper's filter: no list here and no MANO for the rule
    # the rule: right hand, 6 fps (f % 5 == 0), hand annotated, object within 5 mm of the hand mesh
    ds = open_dexycb(root, "s0_test", mano=mano_dir)
    assert [it[0] for it in ds._items] == [_index(4, c, 0) for c in range(8)]
    lst = tmp_path / "test_s0_5k.json"
    lst.write_text(json.dumps(["00000001", "00000007", "00000050"]))
    assert [s.sample_id for s in open_dexycb(root, "s0_test", split_file=lst)] == [1, 7, 50]
    lst.write_text(json.dumps(["00099999"]))
    with pytest.raises(DatasetFormatError, match="another DexYCB copy"):
        open_dexycb(root, "s0_test", split_file=lst)
    with pytest.raises(ValueError, match="no filtered"):
        open_dexycb(root, "s1_test", filtered=True)


def test_layout_errors(dexycb, tmp_path):
    root, _ = dexycb
    with pytest.raises(FileNotFoundError, match="DEX_YCB_DIR"):
        open_dexycb(tmp_path, "s0_test", filtered=False)
    with pytest.raises(ValueError, match="s0_test"):
        open_dexycb(root, "test")
    (tmp_path / "calibration" / "intrinsics").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="836212060125_640x480.yml"):
        open_dexycb(tmp_path, "s0_test", filtered=False)


def test_yaml_reader_formats():
    text = ("color: {fx: 616.5, fy: 616.0, ppx: 313.1, ppy: 238.2}\nserials:\n- '836212060125'\n- 839512060362\n"
            "betas: [0.1, -2.0e-1, 3]\nnested:\n  a: true\n  b: null  # comment\n")
    y = parse_yaml(text)
    assert y["color"] == {"fx": 616.5, "fy": 616.0, "ppx": 313.1, "ppy": 238.2}
    assert y["serials"] == ["836212060125", 839512060362] and y["betas"] == [0.1, -0.2, 3]
    assert y["nested"] == {"a": True, "b": None}


def test_round_trip_through_store(dexycb, mano_dir, tmp_path):
    root, _ = dexycb
    lst = tmp_path / "l.json"
    lst.write_text(json.dumps(["00000000", "00000005", "00000052"]))
    assert_round_trip("dexycb", root, "s0_test", tmp_path, {"split_file": str(lst), "mano": str(mano_dir)})
