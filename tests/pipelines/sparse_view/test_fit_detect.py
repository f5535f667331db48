"""The hand in every view of a rig (Qu et al., ICCV 2023: the initialisation from detected, triangulated keypoints)."""

import numpy as np
import pytest
import torch
from PIL import Image

from hoikit.data.synth.camera import ring_rig
from hoikit.geometry import project
from hoikit.pipelines.sparse_view.fit_detect import (
    MultiViewDetections, ViewDetection, consistent_views, joint_boxes, region_boxes, rig_centre, rotate_points,
)
from hoikit.pipelines.sparse_view.fit_detect_figure import draw_detections
from hoikit.pipelines.sparse_view.fit_eval import hand_mpjpe_mm
from hoikit.pipelines.sparse_view.fit_init import bone_lengths, detect_init, triangulate

from . import fit_helpers as H


def _uv(J, K, R, t):
    return project(J.double()[None] @ R.double().transpose(1, 2) + t.double()[:, None], K.double())


def _inside(box, uv) -> bool:
    x, y, w, h = box
    u, v = uv[:, 0] + 0.5, uv[:, 1] + 0.5  # pixel edges, the boxes' convention
    return bool((u >= x).all() and (u <= x + w).all() and (v >= y).all() and (v <= y + h).all())


@pytest.fixture(scope="module")
def frame():
    hp, op = H.hand_pose(), H.object_pose()
    K, R, t = H.rig(6, 96, focal=1.0)  # a wide view: the hand about 25 px
    views = H.observe(H.scene(), hp, op, K, R, t, 8)  # the cameras matter here, not the pixels
    return hp.joints(), op, views


def test_rig_centre_is_where_a_ring_looks():
    target = np.array([0.05, -0.02, 0.3])
    R, t = ring_rig(8, target, 0.5, up=np.array([0.0, -1.0, 0.0]), phase=0.2)
    c = rig_centre(torch.tensor(R, dtype=torch.float64), torch.tensor(t, dtype=torch.float64))
    assert torch.allclose(c, torch.tensor(target), atol=1e-9)
    with pytest.raises(ValueError, match="V >= 2"):
        rig_centre(torch.eye(3)[None], torch.zeros(1, 3))


def test_region_boxes_hold_the_projected_hand(frame):
    J, op, views = frame
    for centre in (op.T, rig_centre(views.cam_R, views.cam_t)):  # the object's position, or where the rig looks
        assert float((J - centre).norm(dim=-1).max()) < 0.12  # the hand is within the cube
        boxes = region_boxes(views, centre, 0.12)
        uv = _uv(J, views.K, views.cam_R, views.cam_t)
        assert len(boxes) == views.num_views
        for v, b in enumerate(boxes):
            assert b is not None and _inside(b, uv[v]), (v, b)
            assert b[2] < 96 and b[3] < 96  # a box, not the whole view
    small = region_boxes(views, op.T, 0.01)  # a cube smaller than the hand cannot hold it
    assert not all(_inside(b, _uv(J, views.K, views.cam_R, views.cam_t)[v]) for v, b in enumerate(small))
    with pytest.raises(ValueError, match="radius"):
        region_boxes(views, op.T, 0.0)


def test_boxes_from_other_views_are_exact_without_noise(frame):
    J, _, views = frame
    uv = _uv(J, views.K, views.cam_R, views.cam_t)
    seen = [0, 2, 3]  # the hand found in three views; its box wanted in the others
    X = triangulate(uv[seen], views.K[seen].double(), views.cam_R[seen].double(), views.cam_t[seen].double())
    assert float((X - J.double()).norm(dim=-1).max()) < 1e-6
    boxes = joint_boxes(X, views)
    for v in (1, 4, 5):
        lo, hi = uv[v].min(0).values + 0.5, uv[v].max(0).values + 0.5
        assert np.allclose(boxes[v], [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])], atol=1e-4)


def test_consistent_views_drops_the_views_that_disagree(frame):
    J, op, views = frame
    uv = _uv(J, views.K, views.cam_R, views.cam_t).float()
    g = torch.Generator().manual_seed(0)
    noisy = uv + torch.randn(uv.shape, generator=g) * 0.5  # half a pixel of detector noise
    bad = noisy.clone()
    bad[1] += torch.tensor([25.0, -10.0])  # a detection of something else, 25 px off
    bad[4] = bad[4].flip(0)  # keypoints in the wrong order
    args = (views.K, views.cam_R, views.cam_t)
    assert consistent_views(noisy, *args) == [0, 1, 2, 3, 4, 5]
    assert consistent_views(bad, *args) == [0, 2, 3, 5]
    # a pair far from the object, or of another hand size, is no candidate
    size = float(bone_lengths(J).sum())
    assert consistent_views(noisy, *args, centre=op.T, max_distance=0.12, hand_size=size) == [0, 1, 2, 3, 4, 5]
    assert consistent_views(noisy, *args, centre=op.T + torch.tensor([0.5, 0.0, 0.0]), max_distance=0.12) == []
    assert consistent_views(noisy, *args, hand_size=3 * size) == []
    assert consistent_views(noisy[:2], *(a[:2] for a in args)) == [0, 1]


def test_rotate_points_maps_a_rotated_view_back():
    img = np.zeros((64, 64, 3), np.uint8)
    img[20, 41] = 255  # a dot at u = 41, v = 20
    box = (24.0, 16.0, 30.0, 30.0)
    ce = (box[0] + box[2] / 2, box[1] + box[3] / 2)
    for angle in (90, 180, 270, 30):
        rot = np.asarray(Image.fromarray(img).rotate(angle, resample=Image.BILINEAR, center=ce))[..., 0].astype(float)
        ys, xs = np.nonzero(rot > 0)
        w = rot[ys, xs]
        p = torch.tensor([[float((xs * w).sum() / w.sum()), float((ys * w).sum() / w.sum())]])
        back = rotate_points(p, (ce[0] - 0.5, ce[1] - 0.5), angle)
        assert torch.allclose(back, torch.tensor([[41.0, 20.0]]), atol=0.6), (angle, back)


def test_draw_detections_strip(frame):
    J, _, views = frame
    uv = _uv(J, views.K, views.cam_R, views.cam_t).float()

    class Det:
        def __init__(self, kp):
            self.keypoints_2d, self.side = kp, "right"

    recs = [ViewDetection(view=v, tried=[("full", None), ("rig", (1.0, 1.0, 5.0, 5.0))]) for v in range(views.num_views)]
    recs[0].detection, recs[0].used = Det(uv[0]), True
    img = draw_detections(views, MultiViewDetections(recs, J, "right"), reference=J, scale=2)
    assert img.shape == (16, 16 * views.num_views, 3) and img.dtype == np.uint8
    assert (img[-1, 16:32] == 128).all()  # no detection: a grey bar


@pytest.fixture(scope="module")
def seq_frame(tmp_path_factory):
    """Frame 3 of ``hoikit data generate --preset sequence --num 4 --seed 0 --set image_size=192``
    (8 ring views; the hand 30-50 px high)."""
    from hoikit.data.synth.generate import generate
    from hoikit.pipelines.sparse_view.views import load_frame

    out = tmp_path_factory.mktemp("seq_detect")
    generate(out, 4, preset="sequence", seed=0, progress=False, image_size=192)
    return load_frame(out, 3)


def test_detect_init_finds_the_small_hand_in_several_views(seq_frame):
    pytest.importorskip("mediapipe")
    from hoikit.pipelines.sparse_view.fit_detect import detect_views

    fr = seq_frame
    views, gt = fr.views, fr.gt
    d = detect_views(views, gt.hand_side, gt.object_t, float(bone_lengths(gt.joints).sum()))
    whole = [r.view for r in d.views if r.source == "full@0"]  # MediaPipe on the whole view
    assert all(r.tried[0] == ("full", None) for r in d.views)
    assert len(d.detected) >= 4 > len(whole)  # the boxes find the hand where the whole view does not
    assert len(d.used) >= 2 and set(d.used) <= set(d.detected)
    for v in d.used:  # the triangulated keypoints lie on the hand
        err = (d.views[v].detection.keypoints_2d.double() - _uv(gt.joints, views.K, views.cam_R, views.cam_t)[v]).norm(dim=-1)
        assert float(err.median()) < 15.0, (v, err.median())
    h = detect_init(views, side=gt.hand_side, detections=d)
    assert hand_mpjpe_mm(h.joints(), gt.joints) < 40.0
    L = bone_lengths(gt.joints)
    assert torch.equal(detect_init(views, L, detections=d).L, L)  # the hand's own bone lengths, when given
    s = d.summary(views.view_ids)
    assert s["detected"] == d.detected and len(s["per_view"]) == views.num_views


def test_detect_init_says_which_views_and_boxes_were_tried(seq_frame):
    pytest.importorskip("mediapipe")
    views = seq_frame.views.select([0, 1])
    blank = views.rgb.clone()
    blank[:] = 0.5  # nothing to detect
    from dataclasses import replace

    empty = replace(views, rgb=blank)
    with pytest.raises(ValueError, match="no view yields a hand") as e:
        detect_init(empty, centre=seq_frame.gt.object_t)
    msg = str(e.value)
    assert "2 views" in msg and "view 0: no hand; tried full, rig box (" in msg and "view 1: no hand" in msg
    assert "--init noisy" in msg
