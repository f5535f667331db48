"""HO3D adapter on fixtures in the published v2 / v3 layouts (OpenGL frame, MANO order, RGB-coded depth)."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from hoikit.data.adapters import DatasetFormatError, ho3d_submission, open_ho3d
from hoikit.data.adapters._common import rodrigues
from hoikit.data.adapters.ho3d import HO3D_DEPTH_SCALE
from hoikit.hand.joints import from_hoikit, to_hoikit

from .conftest import F_GL, assert_round_trip, mano_forward, mano_model, read_image, save_image, smooth_image

K = np.array([[614.6, 0.0, 312.4], [0.0, 614.9, 241.1], [0.0, 0.0, 1.0]], dtype=np.float32)
TRAIN = ["ABF10/0000", "ABF10/0001", "MC1/0003"]
EVAL = ["SM1/0000", "SM1/0002"]
REST = np.array(list(np.ndindex(2, 2, 2)), dtype=np.float64)[[0, 1, 3, 2, 4, 5, 7, 6]] * [0.06, 0.09, 0.05] - [0.03, 0.045, 0.025]


def ho3d_project(pts3d, cam_mat):
    """HO3D's utils/vis_utils.project_3D_points(..., is_OpenGL_coords=True)."""
    coord_change = np.array([[1.0, 0.0, 0.0], [0, -1.0, 0.0], [0.0, 0.0, -1.0]], dtype=np.float32)
    p = pts3d.dot(coord_change.T).dot(cam_mat.T)
    return np.stack([p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]], axis=1)


def _depth_png(d_m: np.ndarray) -> np.ndarray:
    units = np.rint(d_m / HO3D_DEPTH_SCALE).astype(np.int64)
    return np.stack([units % 256, units // 256, np.zeros_like(units)], -1).astype(np.uint8)  # R, G (cv2 reads BGR)


def write_ho3d(root, mano_dir, version="v3"):
    """train/ and evaluation/ sequences with rgb/, depth/, meta/ and the two list files. Frame
    MC1/0003 has no annotation (None values, as HO3D marks them)."""
    ext = ".jpg" if version == "v3" else ".png"
    rng = np.random.default_rng(3)
    model = mano_model(mano_dir, "right", flat_hand_mean=True)  # forwardKinematics: full pose, flat_hand_mean=True
    truth = {}
    for split, names in (("train", TRAIN), ("evaluation", EVAL)):
        (root / f"{split}.txt").write_text("\n".join(names) + "\n")
        for k, name in enumerate(names):
            seq, fid = name.split("/")
            base = root / split / seq
            save_image(base / "rgb" / f"{fid}{ext}", smooth_image(480, 640, k))
            dm = 0.4 + 0.3 * np.random.default_rng(k).random((480, 640))
            save_image(base / "depth" / f"{fid}.png", _depth_png(dm))
            pose = rng.normal(0, 0.4, 48)
            beta = rng.normal(0, 0.5, 10)
            trans = np.array([0.02, -0.01, -0.55])  # OpenGL: the hand lies along -z
            verts_gl, joints_gl = mano_forward(model, pose, beta, trans)
            rot, otr = rng.normal(0, 1, (3, 1)), np.array([0.0, 0.05, -0.6])
            meta = {"camMat": K, "objRot": rot, "objTrans": otr, "objName": "006_mustard_bottle", "objLabel": 5,
                    "objCorners3DRest": REST.astype(np.float32),
                    "objCorners3D": (REST @ rodrigues(rot).T + otr).astype(np.float32)}
            if split == "train":
                meta.update(handPose=pose, handBeta=beta, handTrans=trans,
                            handJoints3D=from_hoikit(joints_gl, "ho3d"), handVertContact=np.zeros(778))
                if name == "MC1/0003":
                    meta.update(handPose=None, handBeta=None, handTrans=None, handJoints3D=None, objRot=None,
                                objTrans=None, objCorners3D=None)
            else:
                meta.update(handJoints3D=from_hoikit(joints_gl, "ho3d")[0], handBoundingBox=[100, 120, 300, 330])
            (base / "meta").mkdir(parents=True, exist_ok=True)
            with open(base / "meta" / f"{fid}.pkl", "wb") as fh:
                pickle.dump(meta, fh, protocol=2)
            truth[name] = dict(meta=meta, verts_gl=verts_gl, joints_gl=joints_gl, depth=dm)
    return truth


@pytest.fixture(scope="module")
def ho3d(tmp_path_factory, mano_dir):
    root = tmp_path_factory.mktemp("HO3D_v3")
    return root, write_ho3d(root, mano_dir, "v3")


def test_train_frames_opengl_to_opencv(ho3d):
    root, truth = ho3d
    ds = open_ho3d(root, "train", version="v3")
    assert len(ds) == 3 and ds.version == "v3"
    s, t = ds[1], truth["ABF10/0001"]
    m = t["meta"]
    assert (s.sequence_id, s.frame_index, s.hand_side, s.source) == (0, 1, "right", "ho3d:train")
    np.testing.assert_allclose(s.joints_3d, to_hoikit(m["handJoints3D"], "ho3d") @ F_GL.T, atol=1e-6)
    assert s.joints_3d[:, 2].min() > 0  # in front of an OpenCV camera
    # the dataset's own projection of its (OpenGL, MANO-order) joints == K applied to ours
    np.testing.assert_allclose(s.joints_2d, to_hoikit(ho3d_project(m["handJoints3D"], K), "ho3d"), atol=1e-3)
    np.testing.assert_array_equal(s.K, K)
    np.testing.assert_array_equal(s.rgb, read_image(root / "train" / "ABF10" / "rgb" / "0001.jpg"))
    np.testing.assert_allclose(s.depth, t["depth"], atol=HO3D_DEPTH_SCALE)
    R = F_GL @ rodrigues(m["objRot"])
    np.testing.assert_allclose(s.object_R, R, atol=1e-6)
    np.testing.assert_allclose(s.object_t, F_GL @ m["objTrans"], atol=1e-7)
    from hoikit.data.synth.objects import box_corners

    want = box_corners(REST.min(0), REST.max(0)) @ R.T + F_GL @ m["objTrans"]
    np.testing.assert_allclose(s.object_corners, want, atol=1e-6)
    # the same 8 points as HO3D's objCorners3D, reordered into hoikit's corner order
    dist = np.linalg.norm(s.object_corners[:, None] - (m["objCorners3D"] @ F_GL.T)[None], axis=-1)
    assert np.all(dist.min(1) < 1e-5) and len(set(dist.argmin(1))) == 8
    assert s.object_family == "006_mustard_bottle" and s.object_id == 6
    # without MANO: shape and the re-framed pose, no translation (it needs the model's root joint)
    from hoikit.geometry import axis_angle_to_matrix
    import torch

    Rg = axis_angle_to_matrix(torch.as_tensor(s.hand_pose[:3], dtype=torch.float64)[None])[0].numpy()
    Rgl = axis_angle_to_matrix(torch.as_tensor(m["handPose"][:3])[None])[0].numpy()
    np.testing.assert_allclose(Rg, F_GL @ Rgl, atol=1e-5)
    np.testing.assert_allclose(s.hand_pose[3:], m["handPose"][3:], atol=1e-6)
    assert s.hand_trans is None and s.hand_vertices is None
    empty = ds[2]
    assert empty.joints_3d is None and empty.hand_pose is None and empty.object_R is None and empty.depth is not None


def test_mano_parameters_in_opencv(ho3d, mano_dir):
    root, truth = ho3d
    ds = open_ho3d(root, "train", mano=mano_dir)
    s, t = ds[0], truth["ABF10/0000"]
    flat = mano_model(mano_dir, "right", flat_hand_mean=True)
    v, j = mano_forward(flat, s.hand_pose, s.hand_shape, s.hand_trans)
    np.testing.assert_allclose(v, t["verts_gl"] @ F_GL.T, atol=2e-6)
    np.testing.assert_allclose(j, s.joints_3d, atol=2e-6)
    np.testing.assert_allclose(s.hand_vertices, t["verts_gl"] @ F_GL.T, atol=2e-6)


def test_evaluation_split_and_submission(ho3d, tmp_path):
    root, truth = ho3d
    ds = open_ho3d(root, "evaluation")
    assert len(ds) == 2
    s = ds[1]
    assert s.joints_3d is None and s.hand_pose is None  # the evaluation ground truth stays on CodaLab
    assert s.object_R is not None and s.depth is not None and s.frame_index == 2
    # a submission of the right joints in hoikit's frame and order is HO3D's own ground truth
    J = np.stack([to_hoikit(truth[n]["joints_gl"], "hoikit") @ F_GL.T for n in EVAL])
    V = np.stack([truth[n]["verts_gl"] @ F_GL.T for n in EVAL])
    p = ho3d_submission(J, V, tmp_path / "pred.json")
    xyz, verts = json.loads(p.read_text())
    np.testing.assert_allclose(np.array(xyz), np.stack([from_hoikit(truth[n]["joints_gl"], "ho3d") for n in EVAL]), atol=1e-12)
    np.testing.assert_allclose(np.array(verts), np.stack([truth[n]["verts_gl"] for n in EVAL]), atol=1e-12)
    assert np.all(np.array(xyz)[..., 2] < 0)  # pred.py's OpenGL check
    # ground-truth files, when present, fill the evaluation joints
    (root / "evaluation_xyz.json").write_text(json.dumps(xyz))
    try:
        s = open_ho3d(root, "evaluation")[0]
        np.testing.assert_allclose(s.joints_3d, J[0], atol=1e-6)
    finally:
        (root / "evaluation_xyz.json").unlink()


def test_versions_and_errors(ho3d, tmp_path, mano_dir):
    root, _ = ho3d
    with pytest.raises(DatasetFormatError, match="version mismatch.*v3"):
        open_ho3d(root, "train", version="v2")
    v2 = tmp_path / "HO3D_v2"
    v2.mkdir()
    write_ho3d(v2, mano_dir, "v2")
    assert open_ho3d(v2, "evaluation").version == "v2"
    (v2 / "evaluation.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"evaluation\.txt"):
        open_ho3d(v2, "evaluation")
    with pytest.raises(FileNotFoundError, match="HO3D_v2 / HO3D_v3"):
        open_ho3d(tmp_path / "missing", "train")


def test_round_trip_through_store(ho3d, mano_dir, tmp_path):
    root, _ = ho3d
    assert_round_trip("ho3d", root, "train", tmp_path, {"mano": str(mano_dir)})
