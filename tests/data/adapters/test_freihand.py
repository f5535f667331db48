"""FreiHAND adapter on a fixture in the FreiHAND_pub_v2 layout (JSON annotations, 4 sample versions)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hoikit.data.adapters import DatasetFormatError, open_freihand
from hoikit.data.adapters.freihand import FREIHAND_TIP_VERTEX_IDS

from .conftest import assert_round_trip, mano_forward, mano_model, project, read_image, save_image, smooth_image

N, N_EVAL = 3, 2


def write_freihand(root, mano_dir, eval_gt=False):
    """training/{rgb,mask}, evaluation/rgb and the *_K / *_xyz / *_mano / *_verts / *_scale JSON files.
    Annotations come from MANO with flat_hand_mean=False and FreiHAND's fingertip vertices, the
    hand placed by its middle MCP (the toolbox's ``pose_by_root(root_id=9)``)."""
    rng = np.random.default_rng(5)
    model = mano_model(mano_dir, "right", flat_hand_mean=False, tip_vertex_ids=FREIHAND_TIP_VERTEX_IDS)
    for split, n in (("training", N), ("evaluation", N_EVAL)):
        Ks, manos, xyzs, vertss, scales = [], [], [], [], []
        for i in range(n):
            K = np.array([[500.0 + 10 * i, 0.0, 112.0], [0.0, 500.0 + 10 * i, 112.0 + i], [0.0, 0.0, 1.0]])
            pose, shape = rng.normal(0, 0.3, 48), rng.normal(0, 0.5, 10)
            v, j = mano_forward(model, pose, shape, None)
            root_xyz = np.array([0.01 * i, -0.02, 0.7])
            t = root_xyz - j[9]
            xyz, verts = j + t, v + t
            focal = 0.5 * (K[0, 0] + K[1, 1])
            uv_root, scale = project(root_xyz[None], K)[0], focal / root_xyz[2]
            Ks.append(K.tolist())
            manos.append([list(pose) + list(shape) + list(uv_root) + [scale]])
            xyzs.append(xyz.tolist())
            vertss.append(verts.tolist())
            scales.append(0.09)
        (root / split).mkdir(parents=True, exist_ok=True)
        for name, data in (("K", Ks), ("scale", scales)):
            (root / f"{split}_{name}.json").write_text(json.dumps(data))
        if split == "training" or eval_gt:
            for name, data in (("mano", manos), ("xyz", xyzs), ("verts", vertss)):
                (root / f"{split}_{name}.json").write_text(json.dumps(data))
        versions = 4 if split == "training" else 1
        for k in range(versions * n):
            save_image(root / split / "rgb" / f"{k:08d}.jpg", smooth_image(224, 224, k))
        if split == "training":
            for i in range(n):
                m = np.zeros((224, 224), np.uint8)
                m[40 + 10 * i:150, 60:170] = 255
                save_image(root / "training" / "mask" / f"{i:08d}.jpg", m)


@pytest.fixture(scope="module")
def freihand(tmp_path_factory, mano_dir):
    root = tmp_path_factory.mktemp("FreiHAND_pub_v2")
    write_freihand(root, mano_dir)
    return root


def test_training_values_and_versions(freihand):
    root = freihand
    xyz, K = json.loads((root / "training_xyz.json").read_text()), json.loads((root / "training_K.json").read_text())
    ds = open_freihand(root, "training")
    assert len(ds) == N
    s = ds[1]
    np.testing.assert_allclose(s.joints_3d, np.array(xyz[1]), atol=1e-7)
    np.testing.assert_allclose(s.K, np.array(K[1]), atol=1e-6)
    np.testing.assert_allclose(s.joints_2d, project(np.array(xyz[1]), np.array(K[1])), atol=1e-3)
    np.testing.assert_array_equal(s.rgb, read_image(root / "training" / "rgb" / "00000001.jpg"))
    assert s.mask_hand.dtype == np.uint8 and set(np.unique(s.mask_hand)) == {0, 1}
    assert s.mask_hand[100, 100] == 1 and s.mask_hand[10, 10] == 0
    assert s.hand_side == "right" and s.hand_pose is None and s.hand_shape.shape == (10,)
    every = open_freihand(root, "training", sample_version="all")
    assert len(every) == 4 * N and every[N + 2].sample_id == N + 2  # version 'hom' of sample 2
    np.testing.assert_array_equal(every[N + 2].joints_3d, ds[2].joints_3d)
    np.testing.assert_array_equal(open_freihand(root, "training", sample_version="auto")[0].rgb,
                                  read_image(root / "training" / "rgb" / f"{3 * N:08d}.jpg"))
    assert open_freihand(root, "training", vertices=True)[0].hand_vertices.shape == (778, 3)


def test_mano_parameters(freihand, mano_dir):
    root = freihand
    verts = json.loads((root / "training_verts.json").read_text())
    ds = open_freihand(root, "training", mano=mano_dir)
    for i in range(N):
        s = ds[i]
        flat = mano_model(mano_dir, "right", flat_hand_mean=True)
        v, _ = mano_forward(flat, s.hand_pose, s.hand_shape, s.hand_trans)
        np.testing.assert_allclose(v, np.array(verts[i]), atol=2e-6)
        np.testing.assert_allclose(s.hand_vertices, np.array(verts[i]), atol=2e-6)


def test_evaluation_split_and_errors(freihand, tmp_path, mano_dir):
    root = freihand
    ev = open_freihand(root, "evaluation")
    assert len(ev) == N_EVAL
    s = ev[1]
    assert s.joints_3d is None and s.mask_hand is None and s.K is not None  # v1: no evaluation ground truth
    with pytest.raises(ValueError, match="only the 'gs'"):
        open_freihand(root, "evaluation", sample_version="hom")
    v2 = tmp_path / "v2"
    v2.mkdir()
    write_freihand(v2, mano_dir, eval_gt=True)
    assert open_freihand(v2, "evaluation")[0].joints_3d.shape == (21, 3)
    xyz = json.loads((v2 / "training_xyz.json").read_text())
    (v2 / "training_xyz.json").write_text(json.dumps(xyz[:-1]))
    with pytest.raises(DatasetFormatError, match="size mismatch"):
        open_freihand(v2, "training")
    with pytest.raises(FileNotFoundError, match="FreiHAND_pub_v2"):
        open_freihand(tmp_path / "none", "training")
    # intrinsics for fewer images than the folder holds: an error naming both counts, not fewer samples
    short = tmp_path / "short"
    shutil.copytree(root / "evaluation", short / "evaluation")
    k = json.loads((root / "evaluation_K.json").read_text())
    (short / "evaluation_K.json").write_text(json.dumps(k[:-1]))
    with pytest.raises(DatasetFormatError, match=f"evaluation_K.json holds {N_EVAL - 1} entries but evaluation/rgb "
                                                 f"holds {N_EVAL} images"):
        open_freihand(short, "evaluation")


def test_round_trip_through_store(freihand, mano_dir, tmp_path):
    assert_round_trip("freihand", freihand, "training", tmp_path, {"mano": str(mano_dir)})
