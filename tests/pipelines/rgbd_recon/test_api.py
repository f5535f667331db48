"""The Python entry point of rgbd_recon (pipelines/rgbd_recon/api.py): load, predict one RGB-D frame."""

import numpy as np
import pytest
import torch

from hoikit.data import HOIDataset
from hoikit.pipelines import rgbd_recon
from hoikit.pipelines.rgbd_recon.evaluate import ground_truth_from_sample, reconstructions_from_output


@pytest.fixture(scope="module")
def model():
    return rgbd_recon.load("shipped")


@pytest.fixture(scope="module")
def frame(synth_dataset):
    s = HOIDataset(synth_dataset("rgbd", num=6))[1]
    return np.asarray(s.rgb), np.asarray(s.depth, np.float32), np.asarray(s.K, np.float64), s


def test_predict_equals_the_network_path_and_reconstructs_the_frame(model, frame):
    rgb, depth, K, s = frame
    rec = model.predict(rgb, depth, K, resolution=24)
    x, d, Kc = rgbd_recon.prepare_inputs(rgb, depth, K, model.cfg.image_size)
    with torch.no_grad():
        out = model.net(x, d, Kc)
    (gcn,) = reconstructions_from_output(model.net, out, "gcn")
    np.testing.assert_allclose(rec.gcn.joints, gcn.joints, atol=1e-6)
    np.testing.assert_allclose(rec.gcn.hand_vertices, gcn.hand_vertices, atol=1e-6)
    assert rec.sdf is not None and len(rec.sdf.hand_faces) > 0 and rec.seconds_meshing > 0
    # the shipped model puts the hand where it is: joints within a few cm, the wrist's depth within 2 cm
    gt = ground_truth_from_sample(s)
    err = np.linalg.norm(rec.gcn.joints - gt.joints, axis=1).mean()
    assert err < 0.05 and abs(rec.gcn.joints[0, 2] - gt.joints[0, 2]) < 0.02
    no_sdf = model.predict(rgb, depth, K, sdf=False)
    assert no_sdf.sdf is None and no_sdf.seconds_meshing == 0.0
    np.testing.assert_allclose(no_sdf.gcn.joints, rec.gcn.joints, atol=1e-6)


def test_bad_frames_name_the_problem(model, frame):
    rgb, depth, K, _ = frame
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        model.predict(rgb.astype(np.float32), depth, K)
    with pytest.raises(ValueError, match="--depth: expected an"):
        model.predict(rgb, None, K)
    with pytest.raises(ValueError, match="registered"):
        model.predict(rgb, depth[:-2], K)
    with pytest.raises(ValueError, match="--K"):
        model.predict(rgb, depth, np.eye(2))
    with pytest.raises(ValueError, match="resolution"):
        model.predict(rgb, depth, K, resolution=100000)
