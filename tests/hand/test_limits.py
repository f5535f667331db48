import numpy as np
import torch

from hoikit.hand import HandModel, JOINT_LIMITS_DEG, local_to_pose, named_pose, pose_to_local
from hoikit.hand.limits import anatomical_frames, joint_limits


def test_frames_are_rotations_and_flexion_curls_towards_the_palm():
    hand = HandModel()
    A = hand.joint_frames.double()
    assert torch.allclose(A @ A.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(16, 3, 3), atol=1e-6)
    assert torch.allclose(torch.linalg.det(A), torch.ones(16, dtype=torch.float64), atol=1e-6)
    # 60 degrees of index MCP flexion moves the index tip towards the palm side (-Y).
    local = torch.zeros(1, 15, 3)
    local[0, 0, 0] = np.deg2rad(60)
    tip = hand(local_to_pose(local, hand.joint_frames)).joints[0, 8]
    rest = hand(torch.zeros(1, 48)).joints[0, 8]
    assert tip[1] < rest[1] - 0.03
    # Positive index MCP abduction moves the tip radially (towards the thumb, -Z).
    local = torch.zeros(1, 15, 3)
    local[0, 0, 1] = np.deg2rad(15)
    tip = hand(local_to_pose(local, hand.joint_frames)).joints[0, 8]
    assert tip[2] < rest[2] - 0.01


def test_local_round_trip():
    A = HandModel().joint_frames
    pose = torch.randn(4, 48)
    back = local_to_pose(pose_to_local(pose, A), A, pose[:, :3])
    assert torch.allclose(back, pose, atol=1e-6)


def test_clamp_and_penalty():
    hand = HandModel()
    lim = joint_limits()
    pose = 2.0 * torch.randn(16, 48)
    c = hand.clamp_to_limits(pose)
    loc = pose_to_local(c, hand.joint_frames)
    assert (loc >= lim[..., 0] - 1e-6).all() and (loc <= lim[..., 1] + 1e-6).all()
    assert torch.allclose(hand.clamp_to_limits(c), c, atol=1e-6)  # idempotent
    assert torch.allclose(c[:, :3], pose[:, :3])  # the global rotation is untouched
    assert torch.allclose(hand.limit_penalty(c), torch.zeros(16), atol=1e-10)
    # Analytic value: 0.1 rad beyond one upper limit gives 0.01.
    local = (lim[..., 0] + lim[..., 1])[None] / 2
    local = local.clone()
    local[0, 4, 0] = lim[4, 0, 1] + 0.1
    p = local_to_pose(local, hand.joint_frames).requires_grad_(True)
    pen = hand.limit_penalty(p)
    assert torch.isclose(pen[0], torch.tensor(0.01), atol=1e-6)
    pen.sum().backward()
    assert p.grad.abs().sum() > 0
    # Named poses lie inside the limits.
    for name in ("flat", "spread", "fist", "pinch", "relaxed", "point"):
        assert hand.limit_penalty(named_pose(name, hand.joint_frames)).item() < 1e-10


def test_limits_table_is_sane():
    lim = np.asarray(JOINT_LIMITS_DEG)
    assert lim.shape == (15, 3, 2)
    assert (lim[..., 0] < lim[..., 1]).all()
    assert (lim[..., 0] <= 0).all() and (lim[..., 1] >= 0).all()  # the flat hand is allowed


def test_left_frames_are_the_mirror_composition():
    d = HandModel("right")
    J = d.J_template.double().numpy()
    tips = d.v_template[d.tip_vertex_ids].double().numpy()
    M = np.diag([1.0, 1.0, -1.0])
    Ar = anatomical_frames(J, tips, right=True)
    Al = anatomical_frames(J @ M, tips @ M, right=False)
    assert np.allclose(Al[1:], -M @ Ar[1:])  # finger joints (the wrist frame is the identity)
