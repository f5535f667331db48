"""Fitting the HandModel to keypoints + world landmarks (no MediaPipe needed)."""

import numpy as np
import pytest
import torch

from hoikit.detect import HandDetection
from hoikit.detect.reconstruct import (
    DEFAULT_FOV_DEG, ReconstructConfig, _joints_model, _ray_rotation, default_intrinsics, fit_hands, hand_model,
    reconstruct_hand,
)
from hoikit.geometry import project
from hoikit.hand import HandModel

K1 = torch.tensor([[[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]]])


def natural_hands(hand: HandModel, n: int, seed: int, shape_std: float = 0.0):
    """Poses from the model's PCA pose space (0.7 std), inside the joint limits, in front of K1."""
    g = torch.Generator().manual_seed(seed)
    c = 0.7 * torch.randn(n, 45, generator=g)
    pose = torch.cat([0.8 * torch.randn(n, 3, generator=g), hand.hands_mean + c @ hand.hands_components], 1)
    pose = hand.clamp_to_limits(pose)
    shape = shape_std * torch.randn(n, hand.num_betas, generator=g)
    trans = torch.tensor([0.0, 0.0, 0.5]) + 0.08 * torch.randn(n, 3, generator=g)
    return pose, shape, trans


def as_detected(joints: torch.Tensor, K: torch.Tensor):
    """What the detector would report for these camera-frame joints: pixels, and root-relative
    world landmarks as the landmark network sees them, along the hand's viewing ray."""
    uv = project(joints, K.expand(len(joints), 3, 3))
    R = _ray_rotation(uv.double().mean(1), K.double().expand(len(joints), 3, 3)).float()
    return uv, (joints - joints[:, :1]) @ R


@pytest.mark.parametrize("side", ["right", "left"])
def test_fit_recovers_a_known_hand_from_its_own_projection(side):
    hand = HandModel(side=side)
    pose, shape, trans = natural_hands(hand, 6, seed=0)
    gt = hand(pose, shape, trans)
    uv, world = as_detected(gt.joints, K1)
    fit = fit_hands(hand, uv, world, K1)
    assert fit.reprojection_px.max() < 0.1  # pixels, noise-free
    err = (fit.joints - gt.joints).norm(dim=-1)
    assert err.mean() < 1e-3 and err.max() < 5e-3  # metres: 3D, depth included
    assert (fit.trans[:, 2] - trans[:, 2]).abs().max() < 3e-3
    assert (fit.vertices - gt.vertices).norm(dim=-1).mean() < 2e-3
    assert fit.history[-1] <= fit.history[0]


def test_metric_depth_follows_the_hand_size():
    hand = hand_model("right")
    pose, _, trans = natural_hands(hand, 4, seed=1)
    shape = torch.zeros(4, 10)
    shape[:, 0] = torch.tensor([-1.5, -0.5, 0.5, 1.5])  # beta_0 is the hand's size (6 % per unit)
    gt = hand(pose, shape, trans)
    uv, world = as_detected(gt.joints, K1)
    # Trusting the world landmarks' size, the fitted hand has it and sits at the true depth.
    fit = fit_hands(hand, uv, world, K1, ReconstructConfig(w_size=1000.0, w_shape_prior=0.05))
    assert ((fit.trans[:, 2] - trans[:, 2]).abs() / trans[:, 2]).max() < 0.02
    # A hand twice the distance, half the pixels: the fit puts it twice as far.
    far = gt.joints + torch.tensor([0.0, 0.0, 0.5])
    uv_far, world_far = as_detected(far, K1)
    fit_far = fit_hands(hand, uv_far, world_far, K1, ReconstructConfig(w_size=1000.0, w_shape_prior=0.05))
    assert ((fit_far.joints[:, :, 2].mean(1) - far[:, :, 2].mean(1)).abs() / far[:, :, 2].mean(1)).max() < 0.03


def test_left_hands_are_fitted_with_the_mirrored_model():
    right, left = hand_model("right"), hand_model("left")
    pose, shape, trans = natural_hands(right, 4, seed=2)
    gt = right(pose, shape, trans)
    # Mirror the scene through the camera's x = 0 plane: a left hand, its image mirrored about cx.
    M = torch.tensor([-1.0, 1.0, 1.0])
    K0 = K1.clone()
    K0[0, 0, 2] = 0.0
    mirrored = gt.joints * M
    uv, world = as_detected(mirrored, K0)
    fit_l = fit_hands(left, uv, world, K0)
    assert fit_l.reprojection_px.max() < 0.2
    assert (fit_l.joints - mirrored).norm(dim=-1).mean() < 2e-3
    assert torch.allclose(fit_l.joints * M, gt.joints, atol=6e-3)  # the same hand, mirrored back
    # The right model cannot take the left hand's 3D shape: worse on the 3D world landmarks.
    fit_r = fit_hands(right, uv, world, K0)
    err_l = (fit_l.joints - mirrored).norm(dim=-1).mean()
    err_r = (fit_r.joints - mirrored).norm(dim=-1).mean()
    assert err_r > 3 * err_l
    # Mirrored faces keep outward normals: the left mesh is the mirrored right mesh with flipped faces.
    assert torch.equal(left.faces, right.faces[:, [0, 2, 1]])


def test_fit_without_world_landmarks_still_matches_the_pixels():
    hand = hand_model("right")
    pose, shape, trans = natural_hands(hand, 2, seed=3)
    gt = hand(pose, shape, trans)
    uv, _ = as_detected(gt.joints, K1)
    fit = fit_hands(hand, uv, None, K1)
    assert fit.reprojection_px.mean() < 2.0


def test_reconstruct_hand_from_given_detections_uses_the_default_fov():
    hand = hand_model("left")
    pose, shape, trans = natural_hands(hand, 1, seed=4)
    gt = hand(pose, shape, trans)
    size = (480, 640)
    K = default_intrinsics(size).float()
    uv, world = as_detected(gt.joints, K[None])
    det = HandDetection(keypoints_2d=uv[0], world_landmarks=world[0], side="left", score=0.9, handedness_score=0.95,
                        attempt="full", image_size=size)
    (rec,) = reconstruct_hand(None, detections=[det])
    assert rec.side == "left" and rec.reprojection_px < 0.2
    assert torch.allclose(rec.K.double(), K.double())
    assert abs(float(rec.K[0, 0]) - 0.5 * 640 / np.tan(np.deg2rad(DEFAULT_FOV_DEG / 2))) < 1e-3
    assert rec.vertices.shape == (hand.num_vertices, 3) and rec.faces.shape[1] == 3
    d = rec.to_dict()
    for key in ("joints_2d", "joints_3d", "detected_2d", "pose", "shape", "trans", "K", "side", "detection"):
        assert key in d
    assert np.asarray(d["joints_3d"]).shape == (21, 3) and d["detection"]["attempt"] == "full"
    assert reconstruct_hand(None, detections=[]) == []


def test_ray_rotation_takes_the_optical_axis_onto_the_ray():
    K = K1.double().expand(3, 3, 3)
    uv = torch.tensor([[160.0, 120.0], [600.0, -50.0], [0.0, 400.0]], dtype=torch.float64)
    R = _ray_rotation(uv, K)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(3, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(3, dtype=torch.float64))
    z = R[:, :, 2]  # R e_z
    assert torch.allclose(project(z[:, None], K)[:, 0], uv, atol=1e-9)
    assert torch.allclose(R[0], torch.eye(3, dtype=torch.float64))  # the principal point: no rotation


def test_joints_model_has_the_same_joints():
    hand = hand_model("right")
    pose, shape, trans = natural_hands(hand, 3, seed=5, shape_std=1.0)
    m = _joints_model(hand, torch.float64)
    assert m.num_vertices == 5
    a = hand(pose, shape, trans).joints.double()
    b = m(pose.double(), shape.double(), trans.double()).joints
    assert torch.allclose(a, b, atol=1e-5)


def test_bad_inputs_are_clear_errors():
    hand = hand_model("right")
    uv = torch.zeros(1, 21, 2)
    w = torch.zeros(1, 21, 3)
    with pytest.raises(ValueError, match=r"\(B, 21, 2\)"):
        fit_hands(hand, torch.zeros(21, 2), w, K1)
    with pytest.raises(ValueError, match="world_landmarks"):
        fit_hands(hand, uv, torch.zeros(1, 20, 3), K1)
    with pytest.raises(ValueError, match="K must be"):
        fit_hands(hand, uv, w, torch.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        fit_hands(hand, uv * float("nan"), w, K1)
    with pytest.raises(ValueError, match="positive focal"):
        fit_hands(hand, uv, w, K1 * torch.tensor([-1.0, 1.0, 1.0])[:, None])
    det = HandDetection(uv[0], w[0], "right", 1.0, 1.0, "full", (100, 100))
    with pytest.raises(ValueError, match="fx, fy, cx, cy"):
        reconstruct_hand(None, K=[1.0, 2.0], detections=[det])
    with pytest.raises(ValueError, match="positive focal"):
        reconstruct_hand(None, K=[0.0, 100.0, 50.0, 50.0], detections=[det])
    with pytest.raises(ValueError, match="fov_deg"):
        default_intrinsics((100, 100), 200.0)
    with pytest.raises(ValueError, match="side"):
        hand_model("middle")
