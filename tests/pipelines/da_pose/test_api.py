"""The Python entry point of da_pose (pipelines/da_pose/api.py): load, predict a photo."""

import numpy as np
import pytest
import torch

from hoikit.data import HOIDataset
from hoikit.geometry.camera import project
from hoikit.pipelines import da_pose


@pytest.fixture(scope="module")
def model():
    return da_pose.load("shipped")


@pytest.fixture(scope="module")
def sample(synth_dataset):
    s = HOIDataset(synth_dataset("paired", num=2, seed=7, image_size=128))[0]
    return np.asarray(s.rgb), np.asarray(s.K, np.float64)


def test_predict_equals_the_network_on_the_same_crop(model, sample):
    rgb, K = sample  # a 128 px training-framed crop: bbox None and the model's size give the image itself
    p = model.predict(rgb, K=K, refine=False)
    assert p.box == (0.0, 0.0, 128.0) and np.array_equal(p.crop, rgb)
    np.testing.assert_allclose(p.K_crop, K, atol=1e-5)
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255.0
    ref = da_pose.infer(model.net, x, torch.as_tensor(K, dtype=torch.float32)[None], refine=False)
    np.testing.assert_allclose(p.joints_3d, ref.joints[0].double().numpy(), atol=1e-6)
    np.testing.assert_array_equal(p.joints_3d, p.joints_3d_no_refine)  # no refinement ran
    # the 2D joints are the 3D joints seen through the photo's camera
    j2 = project(torch.from_numpy(p.joints_3d)[None], torch.from_numpy(K)[None])[0].numpy()
    np.testing.assert_allclose(p.joints_2d, j2, atol=1e-9)
    assert p.vertices.shape == (778, 3) and p.faces.shape[1] == 3 and p.faces.max() == 777
    assert p.warning is None  # the shipped weights carry the parameter prior: plausible hands


def test_bbox_crops_the_photo_and_maps_back(model, sample):
    rgb, K = sample
    big = np.zeros((256, 384, 3), np.uint8)
    big[64:192, 100:228] = rgb  # the crop pasted into a larger photo; its camera shifts with it
    Kb = K.copy()
    Kb[0, 2] += 100.0
    Kb[1, 2] += 64.0
    p = model.predict(big, K=Kb, bbox=(100, 64, 128, 128), context=1.0, refine=False)
    assert p.box == pytest.approx((100.0, 64.0, 128.0))
    q = model.predict(rgb, K=K, refine=False)
    np.testing.assert_allclose(p.joints_3d, q.joints_3d, atol=1e-5)  # the same pixels, the same hand
    np.testing.assert_allclose(p.joints_2d, q.joints_2d + [100.0, 64.0], atol=1e-3)


def test_refinement_and_default_camera(model, sample):
    rgb, _ = sample
    p = model.predict(rgb)  # no K: a 65 degree pinhole; the refinement on
    f = (128 / 2) / np.tan(np.radians(65.0) / 2)
    assert p.K[0, 0] == pytest.approx(f) and p.K[0, 2] == pytest.approx(63.5)
    e = p.raw.energy[:, 0]
    assert float(e[-1]) < float(e[0])  # the refinement lowers its energy
    assert not np.allclose(p.joints_3d, p.joints_3d_no_refine)


def test_bad_inputs_name_the_problem(model, sample):
    rgb, K = sample
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        model.predict(rgb.astype(np.float32))
    with pytest.raises(ValueError, match="K: expected a finite"):
        model.predict(rgb, K=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="too small"):
        model.predict(rgb, bbox=(0, 0, 4, 4))
    with pytest.raises(ValueError, match="refinement 'newton'"):
        model.set_refinement("newton")
    with pytest.raises(FileNotFoundError):
        da_pose.load("no/such/checkpoint.pt")
    with pytest.raises(ValueError, match="not a device"):
        da_pose.load("shipped", device="bogus")
