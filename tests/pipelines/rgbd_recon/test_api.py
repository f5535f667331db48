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


def test_predict_with_the_depth_refinement_fits_the_measured_hand(model, frame):
    """``refine="depth"`` (the default): the refined hand (the hand model's mesh) lies closer to the depth of the true
    hand pixels than the network's GCN hand, which is kept as it was."""
    from hoikit.hand import HandModel

    rgb, depth, K, s = frame
    base = model.predict(rgb, depth, K, sdf=False, refine=None)
    rec = model.predict(rgb, depth, K, sdf=False)
    assert base.refined is None and base.seconds_refine == 0.0
    assert rec.refined is not None and rec.seconds_refine > 0 and rec.refinement.hand_points > 30
    np.testing.assert_array_equal(rec.gcn.hand_vertices, base.gcn.hand_vertices)
    np.testing.assert_array_equal(rec.refined.hand_faces, HandModel().faces.numpy())
    vv, uu = np.nonzero((np.asarray(s.mask_hand) > 0) & (depth > 0))
    z = depth[vv, uu].astype(np.float64)
    pts = np.stack([(uu - K[0, 2]) * z / K[0, 0], (vv - K[1, 2]) * z / K[1, 1], z], 1)

    def gap(v):  # mean distance of the hand's depth points to the closest vertex, metres
        return float(torch.cdist(torch.tensor(pts), torch.tensor(v)).min(1).values.mean())

    assert gap(rec.refined.hand_vertices) < 0.8 * gap(rec.gcn.hand_vertices)
    with pytest.raises(ValueError, match="expected none"):
        model.predict(rgb, depth, K, sdf=False, refine="icp")
