"""Trivial hand controls (pipelines/rgbd_recon/controls.py): the mean articulation, posed on a palm."""

import math

import numpy as np
import pytest
import torch

from hoikit.geometry.rotations import axis_angle_to_matrix
from hoikit.hand import HandModel
from hoikit.pipelines.rgbd_recon import (
    Reconstruction, evaluate_reconstructions, mean_articulation_control, mean_hand, palm_rotation_error_deg,
    pose_on_palm,
)


def _hand(pose_seed: int, R=None, t=(0.0, 0.0, 0.5)):
    m = HandModel(dtype=torch.float64)
    g = torch.Generator().manual_seed(pose_seed)
    pose = torch.zeros(1, 48, dtype=torch.float64)
    pose[:, 3:] = 0.3 * torch.randn(1, 45, generator=g, dtype=torch.float64)
    out = m(pose)
    v, j = out.vertices[0].numpy(), out.joints[0].numpy()
    R = np.eye(3) if R is None else R
    v, j = v @ R.T + np.asarray(t), j @ R.T + np.asarray(t)
    tet = np.array([[0.0, 0, 0], [0.03, 0, 0], [0, 0.03, 0], [0, 0, 0.03]]) + np.array([0.08, 0.0, 0.5])
    return Reconstruction(v, m.faces.numpy(), tet, np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]), j)


def _rot(deg, axis=(0.2, 1.0, -0.3)):
    a = torch.tensor(axis, dtype=torch.float64)
    return axis_angle_to_matrix((a / a.norm() * math.radians(deg))[None])[0].numpy()


def test_the_mean_of_one_hand_placed_anywhere_is_that_hand_on_its_palm():
    h = _hand(0)
    moved = [_hand(0, _rot(d), (0.01 * d / 40, 0.0, 0.45)) for d in (0, 40, 80)]
    mean = mean_hand(moved)
    assert mean.count == 3
    v, j = pose_on_palm(mean, h.joints)
    np.testing.assert_allclose(v, h.hand_vertices, atol=1e-9)
    np.testing.assert_allclose(j, h.joints, atol=1e-9)


def test_palm_rotation_error_is_the_angle_of_the_turn_whatever_the_fingers():
    a = _hand(0)
    b = _hand(0, _rot(30.0), (0.1, 0.0, 0.6))
    assert palm_rotation_error_deg(b.joints, a.joints) == pytest.approx(30.0, abs=1e-6)
    # different fingers, same palm: the palm joints move rigidly with the wrist (MANO's tree)
    assert palm_rotation_error_deg(_hand(1).joints, a.joints) < 1e-6
    with pytest.raises(ValueError, match=r"\(21, 3\)"):
        palm_rotation_error_deg(a.joints[:5], a.joints)


def test_the_control_on_the_true_palm_scores_only_the_articulation():
    hands = [_hand(s, _rot(20.0 * s)) for s in range(4)]
    mean = mean_hand(hands)
    ctrl = mean_articulation_control(mean, hands)
    m = evaluate_reconstructions(ctrl, hands, n_samples=2000, contact=False)
    # the palm is placed exactly: the wrist error is 0, and the joint error is the fingers' spread about their mean
    assert all(np.allclose(c.joints[0], g.joints[0], atol=1e-9) for c, g in zip(ctrl, hands))
    spread = np.mean([np.linalg.norm(pose_on_palm(mean, g.joints)[1] - g.joints, axis=1).mean() for g in hands])
    assert m.hand_joint_error_cm == pytest.approx(100 * spread, rel=1e-6) and m.hand_joint_error_cm > 0.3
    # posed on palms turned by 30 degrees it is worse
    turned = [g.joints @ _rot(30.0).T for g in hands]
    worse = evaluate_reconstructions(mean_articulation_control(mean, hands, turned), hands, n_samples=2000, contact=False)
    assert worse.hand_joint_error_cm > m.hand_joint_error_cm + 1.0 and worse.cd_hand_cm2 > m.cd_hand_cm2
    with pytest.raises(ValueError, match="one palm per frame"):
        mean_articulation_control(mean, hands, turned[:2])
    with pytest.raises(ValueError, match="no hands"):
        mean_hand([])
