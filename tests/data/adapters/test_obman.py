"""ObMan adapter on a fixture written in ObMan's published format (obman_render's writer)."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from hoikit.data.adapters import DatasetFormatError, open_obman
from hoikit.data.adapters.obman import OBMAN_K

from .conftest import F_GL, assert_round_trip, hand_joints, project, read_image, save_image, smooth_image

CLASS, MODEL = "02876657", "1ae823260851f7d9ea600d1a6d9f6e07"
NAMES = ("00000003", "00000007", "00000010")
H = W = 256


def _obj_text(lo, hi) -> str:
    """A box as Wavefront OBJ (the ShapeNet model stand-in)."""
    import itertools

    v = list(itertools.product(*zip(lo, hi)))
    f = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2), (3, 4, 8), (3, 8, 7), (1, 3, 7), (1, 7, 5),
         (2, 6, 8), (2, 8, 4)]
    return "".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in f)


def _encode_depth(d: np.ndarray):
    """obman_render's depthutils.convert_depth + the writer's swapped (min, max) unpacking."""
    valid = d > 0
    near, far = float(d[valid].min()), float(d[valid].max())
    v = np.where(valid, np.rint(254 * (d - near) / (far - near) + 1), 0).astype(np.uint8)
    return v, far, near  # meta 'depth_min' holds the far value, 'depth_max' the near one


def write_obman(root, split="test", names=NAMES, seed=0):
    """Write ObMan samples: rgb/, rgb_hand/, depth/, segm/, meta/ + gSDF's filtered split list and a
    ShapeNet stand-in. Returns the ground truth per name (OpenCV frame)."""
    rng = np.random.default_rng(seed)
    d = root / split
    truth = {}
    for k, name in enumerate(names):
        j_cv = hand_joints(rng, (0.02, -0.01, 0.5))
        v_cv = j_cv.mean(0) + rng.normal(0, 0.03, (778, 3))
        coords_3d = (j_cv @ F_GL.T).astype(np.float32)  # Blender camera frame
        cam_extr = np.concatenate([F_GL, np.zeros((3, 1))], 1)
        hom = np.concatenate([coords_3d, np.ones((21, 1))], 1).T
        c2 = OBMAN_K @ (cam_extr @ hom)
        coords_2d = (c2[:2] / c2[2]).T.astype(np.float32)  # the writer's get_coords_2d(...).transpose()
        ang = rng.normal(0, 1.0, 3)
        from hoikit.data.adapters._common import rodrigues

        R, s = rodrigues(ang), 0.12
        A = np.eye(4, dtype=np.float32)
        A[:3, :3], A[:3, 3] = s * R, (j_cv.mean(0) @ F_GL.T) + [0.01, 0.0, 0.0]
        # depth: scene / hand only / object only, metres (0 = background)
        yy, xx = np.mgrid[0:H, 0:W]
        scene = np.where((xx - 128) ** 2 + (yy - 128) ** 2 < 60**2, 0.45 + 0.001 * xx, 0.0)
        hand = np.where((xx - 110) ** 2 + (yy - 120) ** 2 < 40**2, 0.47 + 0.0005 * yy, 0.0)
        obj = np.where(np.abs(xx - 150) + np.abs(yy - 140) < 50, 0.5 + 0.0002 * xx, 0.0)
        ds, dmin, dmax = _encode_depth(scene)
        dh, hmin, hmax = _encode_depth(hand)
        do, omin, omax = _encode_depth(obj)
        save_image(d / "depth" / f"{name}.png", np.stack([do, dh, ds], -1))  # BGR on disk = (scene, hand, obj)
        seg_scene = np.zeros((H, W), np.uint8)
        seg_scene[(xx < 100)] = 22
        seg_scene[(xx >= 100) & (xx < 110)] = 24
        seg_scene[(xx >= 200)] = 100
        seg_scene[(yy < 10)] = 23  # a left-hand label: not the (right) hand's
        seg_hand = np.where(xx < 120, 22, 0).astype(np.uint8)
        seg_obj = np.where(xx >= 180, 100, 0).astype(np.uint8)
        save_image(d / "segm" / f"{name}.png", np.stack([seg_obj, seg_hand, seg_scene], -1))
        save_image(d / "rgb" / f"{name}.jpg", smooth_image(H, W, seed + k))
        save_image(d / "rgb_hand" / f"{name}.jpg", smooth_image(H, W, seed + 50 + k))
        meta = {
            "side": "right", "coords_2d": coords_2d, "coords_3d": coords_3d, "verts_3d": (v_cv @ F_GL.T).astype(np.float32),
            "affine_transform": A, "obj_path": f"/sequoia/data2/dataset/shapenet/ShapeNetCore.v2/{CLASS}/{MODEL}/models/model_normalized.pkl",
            "obj_scale": s, "obj_texture": "/some/texture.jpg", "sample_id": MODEL, "class_id": CLASS,
            "pca_pose": rng.normal(0, 1, 45).astype(np.float32), "grasp_quality": 0.1, "grasp_epsilon": 0.05,
            "grasp_volume": 0.3, "hand_trans": np.zeros(3), "hand_global_rot": np.zeros(3), "hand_pose": np.zeros(45),
            "depth_min": dmin, "depth_max": dmax, "hand_depth_min": hmin, "hand_depth_max": hmax,
            "obj_depth_min": omin, "obj_depth_max": omax, "bg_path": "/bg.jpg", "sh_coeffs": np.zeros(9), "body_tex": "/t.jpg",
            "obj_visibility_ratio": 0.8, "z": 0.6, "trans": np.zeros(3), "pose": np.zeros(156), "shape": np.zeros(10),
        }
        (d / "meta").mkdir(parents=True, exist_ok=True)
        with open(d / "meta" / f"{name}.pkl", "wb") as fh:
            pickle.dump(meta, fh, protocol=2)
        truth[name] = dict(j=j_cv, v=v_cv, c2=coords_2d, A=A, R=R, s=s, scene=scene, hand=hand,
                           seg_scene=seg_scene, seg_hand=seg_hand)
    (root / "splits").mkdir(exist_ok=True)
    (root / "splits" / "test_6k.json").write_text(json.dumps([names[0], names[2]], indent=2))
    for sp in ("train", "val"):
        for sub in ("rgb", "depth", "segm", "meta"):
            (root / sp / sub).mkdir(parents=True, exist_ok=True)
    mesh = root / "ShapeNetCore.v2" / CLASS / MODEL / "models" / "model_normalized.obj"
    mesh.parent.mkdir(parents=True)
    mesh.write_text(_obj_text((-0.3, -0.2, -0.1), (0.3, 0.25, 0.1)))
    return truth


@pytest.fixture(scope="module")
def obman(tmp_path_factory):
    root = tmp_path_factory.mktemp("obman")
    return root, write_obman(root)


def test_filtered_test_split_reads_exact_values(obman):
    root, truth = obman
    ds = open_obman(root, "test")
    assert len(ds) == 2 and ds.options["filtered"]  # gSDF's list picks 2 of the 3 samples
    s = ds[1]
    t = truth["00000010"]
    assert s.sample_id == 10 and s.source == "obman:test" and s.hand_side == "right"
    np.testing.assert_array_equal(s.K, OBMAN_K.astype(np.float32))
    np.testing.assert_allclose(s.joints_3d, t["j"], atol=1e-6)  # Blender -> OpenCV
    np.testing.assert_allclose(s.hand_vertices, t["v"], atol=1e-6)
    # joints in the right order and frame: projecting them with K gives ObMan's own 2D labels
    np.testing.assert_allclose(project(s.joints_3d, s.K), t["c2"], atol=1e-3)
    np.testing.assert_array_equal(s.joints_2d, t["c2"])
    np.testing.assert_array_equal(s.rgb, read_image(root / "test" / "rgb" / "00000010.jpg"))
    np.testing.assert_array_equal(s.rgb_hand_only, read_image(root / "test" / "rgb_hand" / "00000010.jpg"))
    # depth: background 0, else within one of 254 levels
    scene = t["scene"]
    assert np.all((s.depth == 0) == (scene == 0))
    step = (scene[scene > 0].max() - scene[scene > 0].min()) / 254
    assert np.abs(s.depth - scene)[scene > 0].max() <= 0.5 * step + 1e-6
    assert np.abs(s.depth_hand_only - t["hand"])[t["hand"] > 0].max() < 1e-3
    np.testing.assert_array_equal(s.mask_hand, np.isin(t["seg_scene"], (22, 24)).astype(np.uint8))
    np.testing.assert_array_equal(s.mask_object, (t["seg_scene"] == 100).astype(np.uint8))
    np.testing.assert_array_equal(s.mask_hand_full, (t["seg_hand"] == 22).astype(np.uint8))
    assert s.object_id == int(CLASS) and s.object_family == "bottle"
    np.testing.assert_allclose(s.object_R, F_GL @ t["R"], atol=1e-5)  # the rotation part, in OpenCV
    np.testing.assert_allclose(s.object_t, F_GL @ t["A"][:3, 3], atol=1e-6)
    assert s.object_mesh_path is None  # no ShapeNet folder given


def test_object_mesh_from_shapenet(obman):
    root, truth = obman
    ds = open_obman(root, "test", shapenet_root=root / "ShapeNetCore.v2", object_mesh=True)
    s = ds[0]
    t = truth["00000003"]
    lo, hi = np.array([-0.3, -0.2, -0.1]), np.array([0.3, 0.25, 0.1])
    from hoikit.data.synth.objects import box_corners

    want = (box_corners(lo, hi) @ t["A"][:3, :3].T.astype(np.float64) + t["A"][:3, 3]) @ F_GL.T
    np.testing.assert_allclose(s.object_corners, want, atol=1e-6)
    # documented relation: the mesh scaled by obj_scale, then object_R, object_t
    import trimesh

    v = np.asarray(trimesh.load(s.object_mesh_path, process=False).vertices)
    np.testing.assert_allclose(s.object_vertices, (t["s"] * v) @ s.object_R.T.astype(np.float64) + s.object_t, atol=1e-5)
    assert s.object_faces.dtype == np.int64 and s.object_faces.shape == (12, 3)


def test_unfiltered_split_and_errors(obman, tmp_path):
    root, _ = obman
    assert [s.sample_id for s in open_obman(root, "test", filtered=False)] == [3, 7, 10]
    with pytest.raises(DatasetFormatError, match="no meta"):
        open_obman(root, "val")  # val is never filtered; this copy's val folder is empty
    with pytest.raises(FileNotFoundError, match="holds train/, val/ and test/"):
        open_obman(tmp_path / "nope", "test")
    with pytest.raises(FileNotFoundError, match=r"train_87k\.json"):
        open_obman(root, "train")  # no filtered train list next to this copy
    with pytest.raises(ValueError, match="unknown split"):
        open_obman(root, "dev")
    bad = tmp_path / "split.json"
    bad.write_text(json.dumps(["00000099"]))
    with pytest.raises(DatasetFormatError, match="00000099.pkl"):
        open_obman(root, "test", split_file=bad)


def test_round_trip_through_store(obman, tmp_path):
    root, _ = obman
    assert_round_trip("obman", root, "test", tmp_path, shard_size=1)
