"""Observed views of multiview / sequence datasets for the online fitting."""

import itertools

import numpy as np
import pytest
import torch

from hoikit.data.synth.camera import ring_rig
from hoikit.geometry.camera import project
from hoikit.pipelines.sparse_view.views import (
    choose_fit_views, load_frame, load_sequence, sample_rays, sequence_ids, split_views,
)


@pytest.fixture(scope="module")
def frame(synth_dataset):
    return load_frame(synth_dataset("multiview"), 0)


def test_load_frame_fields(frame):
    v, gt = frame.views, frame.gt
    assert v.num_views == 3 and v.image_size == (64, 64)
    assert v.rgb.shape == (3, 3, 64, 64) and 0.0 <= float(v.rgb.min()) and float(v.rgb.max()) <= 1.0
    assert v.mask_hand.shape == (3, 1, 64, 64) and set(v.mask.unique().tolist()) <= {0.0, 1.0}
    assert gt.joints.shape == (21, 3) and gt.object_faces.dtype == torch.int64
    # object vertices in the object frame map back to the world ones
    assert torch.allclose(gt.object_vertices_local @ gt.object_R.T + gt.object_t, gt.object_vertices, atol=1e-5)
    c2w = v.cam_to_world()
    w2c = torch.eye(4).repeat(3, 1, 1)
    w2c[:, :3, :3], w2c[:, :3, 3] = v.cam_R, v.cam_t
    assert torch.allclose(c2w @ w2c, torch.eye(4).expand(3, 4, 4), atol=1e-5)


def test_rays_pass_through_the_joints(frame):
    """The ray of the pixel a joint projects to passes within a pixel's footprint of the joint."""
    v, J = frame.views, frame.gt.joints
    H, W = v.image_size
    for i in range(v.num_views):
        uv = project((J @ v.cam_R[i].T + v.cam_t[i])[None], v.K[i][None])[0]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        px = uv.round().long()
        o, d = v.rays(i)
        flat = px[:, 1] * W + px[:, 0]
        for j in torch.nonzero(inside)[:, 0].tolist():
            oo, dd = o[flat[j]], d[flat[j]]
            p = J[j] - oo
            dist = (p - (p @ dd) * dd).norm()
            depth = float(p @ dd)
            assert float(dist) < 0.75 * depth / float(v.K[i, 0, 0])  # under ~0.7 pixel at the joint's depth
            assert abs(float(dd.norm()) - 1.0) < 1e-5


def test_choose_fit_views_spreads_cameras():
    R, t = ring_rig(8, np.zeros(3), 0.5)
    R, t = torch.tensor(R), torch.tensor(t)
    ids = choose_fit_views(R, t, 3)
    c = -(R.transpose(1, 2) @ t[..., None])[..., 0]

    def spread(s):
        return min(float((c[a] - c[b]).norm()) for a, b in itertools.combinations(s, 2))

    best = max(spread(s) for s in itertools.combinations(range(8), 3))
    assert len(set(ids)) == 3 and ids == sorted(ids) and ids[0] == 0
    assert spread(ids) >= 0.8 * best
    with pytest.raises(ValueError, match="n must be"):
        choose_fit_views(R, t, 9)


def test_split_views(frame):
    fit, held = split_views(frame.views, 2)
    assert fit.num_views == 2 and held.num_views == 1
    assert sorted(fit.view_ids + held.view_ids) == [0, 1, 2]
    assert torch.equal(held.rgb[0], frame.views.rgb[held.view_ids[0]])
    fit3, none = split_views(frame.views, fit_ids=[2, 0, 1])
    assert none is None and fit3.view_ids == (0, 1, 2)


def test_sample_rays(frame):
    v = frame.views
    a = sample_rays(v, 100, torch.Generator().manual_seed(0), fg_fraction=0.5)
    b = sample_rays(v, 100, torch.Generator().manual_seed(0), fg_fraction=0.5)
    assert torch.equal(a.rays_d, b.rays_d) and torch.equal(a.pixel, b.pixel)
    assert [int((a.view == i).sum()) for i in range(3)] == [34, 33, 33]
    for k in (0, 50, 99):
        i, (x, y) = int(a.view[k]), a.pixel[k].tolist()
        assert torch.equal(a.rgb[k], v.rgb[i, :, y, x])
        assert a.mask[k] == v.mask[i, 0, y, x] and a.mask_object[k] == v.mask_object[i, 0, y, x]
        o, d = v.rays(i)
        assert torch.allclose(a.rays_d[k], d[y * 64 + x])
    # all rays inside the grown foreground box: far more foreground than a uniform draw
    fg = sample_rays(v, 300, torch.Generator().manual_seed(1), fg_fraction=1.0).mask.mean()
    uni = sample_rays(v, 300, torch.Generator().manual_seed(1), fg_fraction=0.0).mask.mean()
    assert float(fg) > 1.5 * float(uni) and float(uni) == pytest.approx(float(v.mask.mean()), abs=0.08)
    with pytest.raises(ValueError, match="at least the number of views"):
        sample_rays(v, 2)


def test_load_sequence(synth_dataset):
    root = synth_dataset("sequence")
    ids = sequence_ids(root)
    assert ids == [0, 1]
    seq = load_sequence(root, 1)
    assert [f.frame_index for f in seq] == [0, 1, 2, 3] and all(f.sequence_id == 1 for f in seq)
    assert seq[0].views.num_views == 3
    # the rig is fixed within a sequence
    assert torch.equal(seq[0].views.cam_t, seq[3].views.cam_t)
    with pytest.raises(ValueError, match="no frames of sequence 7"):
        load_sequence(root, 7)


def test_errors(synth_dataset, tmp_path):
    with pytest.raises(ValueError, match="single-view"):
        load_frame(synth_dataset("hoi"), 0)
    with pytest.raises(ValueError, match="no sequences"):
        sequence_ids(synth_dataset("multiview"))
    with pytest.raises(FileNotFoundError):
        load_frame(tmp_path / "missing", 0)
    mv = synth_dataset("multiview")
    assert load_frame(mv, -1).index == 1  # from the end, as Python indexes
    with pytest.raises(ValueError, match=r"--index 2: out of range, .* has 2 sample\(s\)"):
        load_frame(mv, 2)
