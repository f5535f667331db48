"""Baselines of the pose fitting of Qu et al. (ICCV 2023): HandModel mesh + silhouettes, and fitting with any scene."""

import pytest
import torch

from hoikit.hand import HandModel
from hoikit.pipelines.sparse_view.baselines import (
    MeshFitConfig, fit_mesh_silhouette, fit_scene_baseline, hand_model_from_joints, render_mesh_masks,
)
from hoikit.pipelines.sparse_view.fields import DensityHandField, ObjectField
from hoikit.pipelines.sparse_view.fit import FitConfig, fit_frame, object_points_of
from hoikit.pipelines.sparse_view.fit_eval import hand_mpjpe_mm, object_pose_error
from hoikit.pipelines.sparse_view.fit_init import noisy_init
from hoikit.pipelines.sparse_view.scene import HOIScene, ObjectPose
from hoikit.pipelines.sparse_view.views import load_frame

from . import fit_helpers as H


@pytest.fixture(scope="module")
def frame(synth_dataset):
    return load_frame(synth_dataset("multiview"), 0)


def iou(a, b):
    a, b = a > 0.5, b > 0.5
    return float((a & b).sum() / (a | b).sum())


def test_mesh_masks_match_the_observed_ones(frame):
    """The soft rasteriser draws the ground-truth meshes where the data engine's OpenGL renders put them."""
    gt, v = frame.gt, frame.views
    ph, po = render_mesh_masks(gt.hand_vertices, HandModel().faces, gt.object_vertices, gt.object_faces, v, sigma=0.01)
    for i in range(v.num_views):
        assert iou(ph[i], v.mask_hand[i, 0]) > 0.85
        if v.mask_object[i].sum() > 20:
            assert iou(po[i], v.mask_object[i, 0]) > 0.85
    assert float(ph.max()) <= 1.0 + 1e-6 and float(ph.min()) >= 0.0


def test_hand_model_from_joints(frame):
    m = HandModel()
    init = hand_model_from_joints(m, frame.gt.joints)
    J = m(init["pose"], init["shape"], init["trans"]).joints[0]
    assert hand_mpjpe_mm(J, frame.gt.joints) < 3.0


def test_fit_mesh_silhouette_improves_masks_and_object(frame):
    gt = frame.gt
    h0, o0 = noisy_init(gt, 6.0, 8.0, 10.0, seed=0)
    cfg = MeshFitConfig(iterations=30)
    r = fit_mesh_silhouette(frame.views, h0.joints(), o0, gt.object_vertices_local, gt.object_faces, cfg)
    h = r.history
    assert h[-1]["hand_mask"] < 0.8 * h[0]["hand_mask"]
    assert h[-1]["object_mask"] < 0.8 * h[0]["object_mask"]
    before = object_pose_error(o0.R, o0.T, gt.object_R, gt.object_t, gt.object_vertices_local)["translation_mm"]
    after = object_pose_error(r.object_R, r.object_t, gt.object_R, gt.object_t, gt.object_vertices_local)["translation_mm"]
    assert after < 0.7 * before
    assert r.joints.shape == (21, 3) and r.vertices.shape == (778, 3) and r.pose.shape == (48,)
    assert hand_mpjpe_mm(r.init_joints, h0.joints()) < 4.0  # starts from the same skeleton as the SDF fitting
    with pytest.raises(ValueError, match="init_joints"):
        fit_mesh_silhouette(frame.views, h0.joints()[:5], o0, gt.object_vertices_local, gt.object_faces, cfg)


def test_fit_scene_baseline_with_a_density_hand():
    """The A-NeRF-style baseline: a density hand has no SDF, so it is fitted without the interaction loss."""
    torch.manual_seed(0)
    scene = HOIScene(DensityHandField(width=16, depth=2, colour_width=16, colour_depth=2, feature_dim=8, n_freq_v=2, n_freq_r=2),
                     ObjectField(width=16, depth=2, colour_width=16, colour_depth=2, feature_dim=8, n_freq_x=2, radius=0.04))
    hp, op = H.hand_pose(), H.object_pose()
    K, R, t = H.rig(2, 16)
    obs = H.observe(H.scene(), hp, op, K, R, t, 16)
    h0, o0 = noisy_init((hp.joints(), op.R, op.T), 4.0, 5.0, 5.0, seed=0)
    cfg = FitConfig(iterations=2, rays_per_step=32, interaction_points=16)
    r = fit_scene_baseline(scene, obs, h0, o0, cfg)
    assert all(s["interact"] == 0.0 for s in r.history) and len(r.history) == 2
    assert not torch.equal(r.theta, h0.theta)  # the render loss moved the hand
    # a neural scene's object points (V_o) come from its SDF's zero level set
    pts = object_points_of(scene)
    ident = ObjectPose(rot6d=torch.tensor([1.0, 0, 0, 0, 1, 0]), T=torch.zeros(3))
    with torch.no_grad():
        assert pts.shape[1] == 3 and len(pts) > 10 and scene.object_sdf(pts, ident).abs().max() < 2e-3
    # with an SDF scene the baseline is the plain online fitting
    sc = H.scene()
    a, b = fit_scene_baseline(sc, obs, h0, o0, cfg), fit_frame(sc, obs, h0, o0, cfg)
    assert torch.equal(a.theta, b.theta) and a.history[0]["interact"] == b.history[0]["interact"]
