import torch

from hoikit.geometry import project
from hoikit.hand import HandModel
from hoikit.hand.fitting import KeypointFitConfig, fit_to_keypoints
from hoikit.hand.limits import joint_limits, local_to_pose

import pytest


def random_hands(hand, n, seed):
    g = torch.Generator().manual_seed(seed)
    lim = joint_limits()
    u = 0.1 + 0.8 * torch.rand(n, 15, 3, generator=g)
    pose = local_to_pose(lim[..., 0] + u * (lim[..., 1] - lim[..., 0]), hand.joint_frames, torch.randn(n, 3, generator=g))
    shape = 0.5 * torch.randn(n, 10, generator=g)
    trans = torch.tensor([0.0, 0.0, 0.5]) + 0.05 * torch.randn(n, 3, generator=g)
    return pose, shape, trans


def test_recovers_random_hands_from_3d_joints():
    hand = HandModel()
    gt = hand(*random_hands(hand, 12, seed=0))
    fit = fit_to_keypoints(hand, keypoints_3d=gt.joints)
    assert fit.joint_error.mean() < 2e-3  # metres
    assert torch.allclose(fit.joints, gt.joints, atol=1e-2)
    assert fit.history[-1] <= fit.history[0]
    # Root-relative targets: the translation is not fitted and the shape of the hand still comes back.
    rel = gt.joints - gt.joints[:, :1]
    fit_rel = fit_to_keypoints(hand, keypoints_3d=rel, config=KeypointFitConfig(root_relative=True))
    assert fit_rel.joint_error.mean() < 2e-3


def test_recovers_random_hands_from_2d_joints_within_a_pixel():
    hand = HandModel()
    gt = hand(*random_hands(hand, 6, seed=1))
    K = torch.tensor([[[600.0, 0.0, 128.0], [0.0, 600.0, 128.0], [0.0, 0.0, 1.0]]]).expand(6, 3, 3)
    uv = project(gt.joints, K)
    fit = fit_to_keypoints(hand, keypoints_2d=uv, K=K)
    assert fit.joint_error.mean() < 1.0  # pixels, noise-free
    assert fit.joint_error.median() < 0.5
    assert torch.allclose(project(fit.joints, K), uv, atol=6.0)


def test_seed000_test_time_refinement_improves_a_perturbed_estimate():
    hand = HandModel()
    pose, shape, trans = random_hands(hand, 4, seed=2)
    gt = hand(pose, shape, trans)
    K = torch.tensor([[[300.0, 0.0, 128.0], [0.0, 300.0, 128.0], [0.0, 0.0, 1.0]]]).expand(4, 3, 3)
    uv = project(gt.joints, K)
    g = torch.Generator().manual_seed(3)
    init = {"pose": pose + 0.05 * torch.randn(pose.shape, generator=g), "shape": shape, "trans": trans}
    before = (project(hand(init["pose"], shape, trans).joints, K) - uv).norm(dim=-1).mean()
    cfg = KeypointFitConfig.baek2020_refinement()
    assert (cfg.steps, cfg.lr, cfg.optimizer) == (50, 0.01, "gd")
    fit = fit_to_keypoints(hand, keypoints_2d=uv, K=K, init=init, config=cfg)
    assert fit.iterations == 50 and len(fit.history) == 50
    assert fit.joint_error.mean() < 0.97 * before  # the paper reports 4-7 % from its 50 steps
    assert fit.history[-1] < 0.9 * fit.history[0]  # the energy of Eq. 6 went down


def test_weights_ignore_joints_and_bad_input_is_named():
    hand = HandModel()
    gt = hand(*random_hands(hand, 2, seed=4))
    target = gt.joints.clone()
    target[:, 8] += 0.05  # a wrong index tip ...
    w = torch.ones(2, 21)
    w[:, 8] = 0.0  # ... that the weights switch off
    fit = fit_to_keypoints(hand, keypoints_3d=target, weights=w)
    assert fit.joint_error[:, [j for j in range(21) if j != 8]].mean() < 3e-3
    with pytest.raises(ValueError, match="exactly one"):
        fit_to_keypoints(hand)
    with pytest.raises(ValueError, match=r"\(B, 21, 3\)"):
        fit_to_keypoints(hand, keypoints_3d=torch.zeros(2, 20, 3))
    with pytest.raises(ValueError, match="intrinsics"):
        fit_to_keypoints(hand, keypoints_2d=torch.zeros(2, 21, 2))
    bad = target.clone()
    bad[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        fit_to_keypoints(hand, keypoints_3d=bad)
