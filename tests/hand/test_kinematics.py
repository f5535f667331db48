import math

import pytest
import torch
from torch.autograd import gradcheck

from hoikit.hand import HandModel
from hoikit.hand.kinematics import (
    BONE_PARENT_JOINT, CANONICAL_LEVEL0_DEG, PARAM_LIMITS_DEG, PARAM_NAMES, SPARSE_VIEW_CUTOFF,
    canonical_params, forward_kinematics, global_transform, joints_to_params, local_transforms,
    param_limit_penalty, param_limits,
)
from hoikit.hand.limits import joint_limits, local_to_pose

D = torch.float64


def random_params(n, seed=0, margin=0.05):
    """Parameters strictly inside the limits, random palm pose and hand-sized bone lengths."""
    g = torch.Generator().manual_seed(seed)
    lim = param_limits(D)
    u = margin + (1 - 2 * margin) * torch.rand(n, 27, generator=g, dtype=D)
    ang = lim[:, 0] + u * (lim[:, 1] - lim[:, 0])
    rot6 = torch.randn(n, 6, generator=g, dtype=D)
    trans = torch.randn(n, 3, generator=g, dtype=D) * 0.2
    base = torch.tensor([0.03, 0.04, 0.03, 0.025] + [0.09, 0.04, 0.025, 0.02] * 4, dtype=D)
    L = base * (0.8 + 0.4 * torch.rand(n, 20, generator=g, dtype=D))
    return torch.cat([rot6, trans, ang], 1), L


def test_layout_constants():
    assert len(PARAM_NAMES) == 36 and len(PARAM_LIMITS_DEG) == 27
    assert len(SPARSE_VIEW_CUTOFF) == 21 and SPARSE_VIEW_CUTOFF[0] == 0.08
    assert BONE_PARENT_JOINT[:5] == (0, 1, 2, 3, 0)


def test_round_trip_of_representable_skeletons_1000_hands():
    theta, L = random_params(1000)
    J = forward_kinematics(theta, L).joints
    th2, L2 = joints_to_params(J, refine_steps=0)  # the analytic inverse alone is exact
    assert torch.allclose(L2, L, atol=1e-12)
    J2 = forward_kinematics(th2, L2).joints
    assert (J2 - J).norm(dim=-1).max() < 1e-6
    # The angles themselves come back (the 6D rotation up to Gram-Schmidt normalisation).
    assert torch.allclose(th2[:, 6:], theta[:, 6:], atol=1e-8)
    # And the refinement keeps exact skeletons exact.
    J3 = forward_kinematics(*joints_to_params(J)).joints
    assert (J3 - J).norm(dim=-1).max() < 1e-6


def test_bone_lengths_are_pose_invariant():
    theta, L = random_params(20, seed=1)
    theta2, _ = random_params(20, seed=2)
    for th in (theta, theta2):
        J = forward_kinematics(th, L).joints
        assert torch.allclose((J[:, 1:] - J[:, list(BONE_PARENT_JOINT)]).norm(dim=-1), L, atol=1e-12)


def test_bone_transforms_map_the_posed_hand_onto_the_canonical_pose():
    theta, L = random_params(50, seed=3)
    out = forward_kinematics(theta, L)
    Jh = torch.cat([out.joints, torch.ones(50, 21, 1, dtype=D)], -1)
    par = [0] + list(BONE_PARENT_JOINT)
    for j in range(21):
        Bj = out.bone_transforms_inv[:, j]
        assert torch.allclose((Bj @ Jh[:, j, :, None])[:, :3, 0], out.canonical_joints[:, j], atol=1e-10)
        # Both ends of each bone: B_j is rigid on the bone.
        assert torch.allclose((Bj @ Jh[:, par[j], :, None])[:, :3, 0], out.canonical_joints[:, par[j]], atol=1e-10)
        R = Bj[:, :3, :3]
        assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3, dtype=D).expand(50, 3, 3), atol=1e-10)
    # The canonical pose is the FK of the canonical parameters with the same bones, root-aligned.
    can = forward_kinematics(canonical_params(50, D), L).joints
    assert torch.allclose(can, out.canonical_joints, atol=1e-12)
    th_c, _ = joints_to_params(can, refine_steps=0)
    assert torch.allclose(torch.rad2deg(th_c[:, 12:16]), torch.tensor(CANONICAL_LEVEL0_DEG, dtype=D).expand(50, 4), atol=1e-8)


def test_global_transform_aligns_as_the_seed_says():
    theta, L = random_params(10, seed=4)
    J = forward_kinematics(theta, L).joints
    Bg = global_transform(J)
    Ja = (torch.cat([J, torch.ones(10, 21, 1, dtype=D)], -1) @ Bg.transpose(1, 2))[..., :3]
    assert torch.allclose(Ja[:, 0], torch.zeros(10, 3, dtype=D), atol=1e-12)  # root at the origin
    mid = Ja[:, 9] / Ja[:, 9].norm(dim=-1, keepdim=True)
    assert torch.allclose(mid, torch.tensor([0.0, -1.0, 0.0], dtype=D).expand(10, 3), atol=1e-12)  # b3 along -Y
    assert torch.allclose(Ja[:, 5, 2], torch.zeros(10, dtype=D), atol=1e-12) and (Ja[:, 5, 0] > 0).all()  # b2 in XOY
    assert torch.allclose(Bg, forward_kinematics(theta, L).bone_transforms_inv[:, 0], atol=1e-10)
    T = local_transforms(J)
    assert T.shape == (10, 21, 4, 4)
    R = T[:, 1:, :3, :3]
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=D).expand(10, 20, 3, 3), atol=1e-10)
    # Each frame's z axis is its bone.
    bone = Ja[:, 1:] - Ja[:, list(BONE_PARENT_JOINT)]
    assert torch.allclose(R[..., 2], bone / bone.norm(dim=-1, keepdim=True), atol=1e-10)


def test_flexion_sign_curls_towards_the_palm():
    th = canonical_params(1, D)
    L = torch.full((1, 20), 0.03, dtype=D)
    flat = forward_kinematics(th, L).joints
    th2 = th.clone()
    th2[0, 16 + 2 * 1] = math.radians(60)  # index level-1 flexion
    bent = forward_kinematics(th2, L).joints
    # The palm normal of the canonical (flat) palm is -Z (index on +X, middle along -Y): palm side = -Z.
    assert bent[0, 8, 2] < flat[0, 8, 2] - 0.03
    assert torch.allclose(bent[0, :6], flat[0, :6])  # only the index finger moved


def test_handmodel_skeletons_come_back_within_2mm():
    """Any 21-joint skeleton maps to its nearest representable one; for the built-in hand inside its
    joint limits (uniform over the limit box, the hardest case) the mean joint error is ~1.4 mm."""
    hand = HandModel(dtype=D)
    lim = joint_limits(D)
    g = torch.Generator().manual_seed(0)
    u = torch.rand(300, 15, 3, generator=g, dtype=D)
    pose = local_to_pose(lim[..., 0] + u * (lim[..., 1] - lim[..., 0]), hand.joint_frames, torch.randn(300, 3, generator=g, dtype=D))
    J = hand(pose, torch.randn(300, 10, generator=g, dtype=D) * 0.5).joints
    th, L = joints_to_params(J)
    err = (forward_kinematics(th, L).joints - J).norm(dim=-1)
    assert err.mean() < 2e-3
    assert err[:, [0, 1, 5, 9, 13, 17]].max() < 1e-9  # the palm is exact
    # The built-in hand's parameters stay within the parameter limits.
    assert param_limit_penalty(th).max() < 1e-6


def test_left_hands_mirror():
    theta, L = random_params(5, seed=7)
    right = forward_kinematics(theta, L)
    left = forward_kinematics(theta, L, side="left")
    M = torch.tensor([-1.0, 1.0, 1.0], dtype=D)
    assert torch.allclose(left.joints, right.joints * M)
    th, L2 = joints_to_params(left.joints, side="left", refine_steps=0)
    assert (forward_kinematics(th, L2, side="left").joints - left.joints).norm(dim=-1).max() < 1e-6
    Jh = torch.cat([left.joints, torch.ones(5, 21, 1, dtype=D)], -1)
    mapped = (left.bone_transforms_inv @ Jh[..., None])[..., :3, 0]
    assert torch.allclose(mapped, left.canonical_joints, atol=1e-10)


def test_gradcheck_forward_kinematics():
    theta, L = random_params(2, seed=5)
    theta.requires_grad_(True)
    L.requires_grad_(True)
    assert gradcheck(lambda t, l: forward_kinematics(t, l).joints, (theta, L), eps=1e-6, atol=1e-6)
    assert gradcheck(lambda t, l: forward_kinematics(t, l).bone_transforms_inv, (theta, L), eps=1e-6, atol=1e-6)
    J = forward_kinematics(theta, L).joints.detach().requires_grad_(True)
    assert gradcheck(lambda j: joints_to_params(j, refine_steps=0)[0][:, 6:], (J,), eps=1e-7, atol=1e-5)


def test_limit_penalty():
    th = canonical_params(1, D)
    assert param_limit_penalty(th).item() == 0.0
    th2 = th.clone()
    lim = param_limits(D)
    th2[0, 16] = lim[7, 1] + 0.2  # thumb level-1 flexion 0.2 rad past its limit
    assert math.isclose(param_limit_penalty(th2).item(), 0.04, rel_tol=1e-9)


def test_degenerate_inputs_raise():
    theta, L = random_params(2, seed=6)
    J = forward_kinematics(theta, L).joints
    bad = J.clone()
    bad[1, 6] = bad[1, 5]
    with pytest.raises(ValueError, match="coincide"):
        joints_to_params(bad)
    bad = J.clone()
    bad[0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        joints_to_params(bad)
    with pytest.raises(ValueError, match=r"\(B, 21, 3\)"):
        joints_to_params(J[:, :20])
    col = J.clone()
    col[0, 9] = col[0, 0] + 2.0 * (col[0, 5] - col[0, 0])  # middle root on the index bone's line
    with pytest.raises(ValueError, match="collinear"):
        joints_to_params(col)
    with pytest.raises(ValueError, match=r"\(B, 36\)"):
        forward_kinematics(theta[:, :30], L)
    with pytest.raises(ValueError, match="positive"):
        forward_kinematics(theta, -L)
