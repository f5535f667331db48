"""Online fitting (Qu et al., ICCV 2023, A.6, A.7) against a known analytic scene: frames, videos, initialisation."""

import pytest
import torch

from hoikit.pipelines.sparse_view.fit import FitConfig, FitScene, fit_frame
from hoikit.pipelines.sparse_view.fit_eval import hand_mpjpe_mm, jitter_mm
from hoikit.pipelines.sparse_view.fit_init import bone_lengths, keypoint_init, noisy_init, triangulate
from hoikit.pipelines.sparse_view.fit_losses import penetration_loss, sample_near_surfaces
from hoikit.pipelines.sparse_view.scene import ObjectPose
from hoikit.pipelines.sparse_view.video import fit_video, window_starts

from . import fit_helpers as H


@pytest.fixture(scope="module")
def truth():
    sc = H.scene()
    hp, op = H.hand_pose(), H.object_pose()
    K, R, t = H.rig(4, 64)
    return sc, hp, op, H.observe(sc, hp, op, K, R, t, 64)


def test_analytic_scene_gives_what_the_fit_needs(truth):
    sc, hp, op, obs = truth
    assert isinstance(sc, FitScene)
    J = hp.joints()
    assert J.shape == (21, 3) and (sc.hand_sdf(J, hp) < 0).all()  # every joint inside the capsule hand
    away = J.mean(0, keepdim=True) + torch.tensor([[1.0, 0.0, 0.0]])
    assert 0.85 < sc.hand_sdf(away, hp).item() < 1.0  # a metre off, less the hand's reach
    assert sc.object_sdf(op.T[None], op).item() < -0.005  # the box's centre, over 5 mm inside
    assert sc.object_sdf(op.T[None] + torch.tensor([[0.0, 0.0, 0.5]]), op).item() > 0.45
    # every observed view sees both the hand and the object
    assert (obs.mask_hand.flatten(1).sum(1) > 0).all() and (obs.mask_object.flatten(1).sum(1) > 0).all()


def test_fit_frame_recovers_pose_from_noisy_init(truth):
    sc, hp, op, obs = truth
    h0, o0 = noisy_init((hp.joints(), op.R, op.T), 6.0, 10.0, 8.0, seed=1)
    before = hand_mpjpe_mm(h0.joints(), hp.joints())
    r = fit_frame(sc, obs, h0, o0, FitConfig(iterations=60, rays_per_step=160))
    after = hand_mpjpe_mm(r.joints, hp.joints())
    assert before > 8.0
    assert after < 0.75 * before, (before, after)
    assert H.rotation_deg(o0, op) == pytest.approx(10.0, abs=1e-3)
    assert H.rotation_deg(r.object_pose, op) < 3.0
    assert float((r.object_t - op.T).norm()) * 1000 < 2.5
    assert torch.equal(r.L, h0.L)  # bone lengths stay fixed
    assert r.theta.shape == (36,) and r.object.shape == (9,) and len(r.history) == 60
    assert r.history[-1]["mask"] < r.history[0]["mask"]


def test_fit_frame_is_deterministic(truth):
    sc, hp, op, obs = truth
    h0, o0 = noisy_init((hp.joints(), op.R, op.T), 6.0, 10.0, 8.0, seed=2)
    cfg = FitConfig(iterations=4, rays_per_step=64, seed=5)
    a, b = fit_frame(sc, obs, h0, o0, cfg), fit_frame(sc, obs, h0, o0, cfg)
    assert torch.equal(a.theta, b.theta) and torch.equal(a.object, b.object)
    c = fit_frame(sc, obs, h0, o0, FitConfig(iterations=4, rays_per_step=64, seed=6))
    assert not torch.equal(a.theta, c.theta)
    z = fit_frame(sc, obs, h0, o0, FitConfig(iterations=0))
    assert torch.equal(z.theta, h0.theta) and z.history == []
    # the progress callback sees every step, and watching does not change the result
    calls = []
    d = fit_frame(sc, obs, h0, o0, cfg, on_step=lambda done, total, terms: calls.append((done, total, terms["total"])))
    assert torch.equal(d.theta, a.theta) and [c[:2] for c in calls] == [(k, 4) for k in range(1, 5)]
    assert [c[2] for c in calls] == [h["total"] for h in d.history]


def test_interaction_loss_pushes_the_hand_out(truth):
    """With only the interaction loss, a hand pushed into the object comes out."""
    sc, hp, op, obs = truth
    inside = ObjectPose(op.rot6d, op.T + torch.tensor([0.0, 0.0, 0.012]))  # 12 mm into the palm
    q = sample_near_surfaces(hp.joints(), sc.object_points @ inside.R.T + inside.T, 4000, 0.012,
                             torch.Generator().manual_seed(0))

    def pen(o):
        with torch.no_grad():
            return float(penetration_loss(sc.hand_sdf(q, hp), sc.object_sdf(q, o)))

    cfg = FitConfig(iterations=25, w_color=0.0, w_mask=0.0, w_pose_hand=0.0, w_pose_object=0.0, rays_per_step=4,
                    w_limits=0.0, fit_hand=False, lr_translation=0.001)
    r = fit_frame(sc, obs, hp, inside, cfg)
    assert pen(inside) > 1e-5
    assert pen(r.object_pose) < 0.2 * pen(inside)


def test_fit_video_smoothness_reduces_jitter():
    sc = H.scene()
    T, S = 5, 32
    K, R, t = H.rig(2, S)
    gts = [(H.hand_pose(frame=k), H.object_pose(frame=k)) for k in range(T)]
    frames = [H.observe(sc, h, o, K, R, t, S) for h, o in gts]
    inits = [noisy_init((h.joints(), o.R, o.T), 5.0, 6.0, 6.0, seed=10 + k) for k, (h, o) in enumerate(gts)]
    base = dict(rays_per_step=96, sweeps=2, window_repeats=1, window_steps=3, interaction_points=128)
    calls = []
    per_frame = fit_video(sc, frames, inits, FitConfig(w_smooth=0.0, w_stable=0.0, **base),
                          on_step=lambda done, total, terms: calls.append((done, total)))
    assert calls == [(k, 12) for k in range(1, 13)]  # 2 sweeps x 2 windows x 1 repeat x 3 steps
    video = fit_video(sc, frames, inits, FitConfig(**base))
    gt_jitter = jitter_mm(torch.stack([h.joints() for h, _ in gts]))
    j_frame, j_video = jitter_mm(per_frame.joints), jitter_mm(video.joints)
    assert gt_jitter < 1.0
    assert j_video < 0.6 * j_frame, (j_frame, j_video)
    assert video.theta.shape == (T, 36) and video.object.shape == (T, 9) and video.joints.shape == (T, 21, 3)
    # 2 sweeps x 2 windows x 1 repeat x 3 steps
    assert len(video.history) == 12 and {h["start"] for h in video.history} == {0, 1}
    assert video.history[0]["smooth"] > 0 and per_frame.history[0]["smooth"] == 0


def test_window_starts():
    assert window_starts(16, 4, 4) == [0, 4, 8, 12]
    assert window_starts(10, 4, 4) == [0, 4, 6]
    assert window_starts(3, 4, 4) == [0]
    assert window_starts(6, 4, 1) == [0, 1, 2]
    with pytest.raises(ValueError):
        window_starts(0, 4, 4)


def test_fit_config_checks():
    with pytest.raises(ValueError, match="background"):
        FitConfig(background="white")
    with pytest.raises(ValueError, match="rays_per_step"):
        FitConfig(rays_per_step=0)


# ----------------------------------------------------------------------------- initialisation
def test_noisy_init_statistics():
    hp, op = H.hand_pose(), H.object_pose()
    J = hp.joints()
    h, o = noisy_init((J, op.R, op.T), 0.0, 0.0, 0.0, seed=0)
    assert hand_mpjpe_mm(h.joints(), J) < 1e-3 and H.rotation_deg(o, op) < 1e-3
    errs = []
    for seed in range(6):
        h, o = noisy_init((J, op.R, op.T), 5.0, 7.0, 4.0, seed=seed)
        assert torch.allclose(h.L, bone_lengths(J))  # the hand's own bone lengths are kept
        assert H.rotation_deg(o, op) == pytest.approx(7.0, abs=1e-3)
        assert float((o.T - op.T).norm()) * 1000 == pytest.approx(4.0, rel=1e-4)
        errs.append(hand_mpjpe_mm(h.joints(), J))
    # i.i.d. noise of 5 mm per coordinate: |noise| averages 5 * 2 sqrt(2 / pi) = 8 mm per joint
    assert 5.0 < sum(errs) / len(errs) < 14.0
    a, b = noisy_init((J, op.R, op.T), 5.0, 7.0, 4.0, seed=3), noisy_init((J, op.R, op.T), 5.0, 7.0, 4.0, seed=3)
    assert torch.equal(a[0].theta, b[0].theta) and torch.equal(a[1].T, b[1].T)


def test_triangulate_exact_and_keypoint_init():
    hp = H.hand_pose()
    J = hp.joints()
    K, R, t = H.rig(3, 64)
    uv = torch.stack([((J @ R[v].T + t[v]) @ K[v].T)[:, :2] / ((J @ R[v].T + t[v]) @ K[v].T)[:, 2:] for v in range(3)])
    X = triangulate(uv.double(), K, R, t)
    assert (X.float() - J).norm(dim=-1).max() < 1e-5

    class Det:
        def __init__(self, kp):
            self.keypoints_2d = kp

    class Rec:
        def __init__(self, v):
            self.detection = Det(uv[v])
            self.joints_3d = J @ R[v].T + t[v]

    views = H.observe(H.scene(), hp, H.object_pose(), K, R, t, 16)
    h = keypoint_init([Rec(0), None, Rec(2)], views)
    assert hand_mpjpe_mm(h.joints(), J) < 0.01
    h1 = keypoint_init([None, Rec(1), None], views, L=hp.L)  # one view: its monocular 3D in world
    assert hand_mpjpe_mm(h1.joints(), J) < 0.01 and torch.equal(h1.L, hp.L)
    with pytest.raises(ValueError, match="no view"):
        keypoint_init([None, None, None], views)
    with pytest.raises(ValueError, match="one reconstruction"):
        keypoint_init([Rec(0)], views)
