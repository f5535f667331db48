"""Bone-relative embedding of Qu et al. (ICCV 2023), A.2."""

import math

import pytest
import torch

from hoikit.geometry.rotations import matrix_to_rotation_6d, rotation_6d_to_matrix
from hoikit.hand.kinematics import BONE_PARENT_JOINT, SPARSE_VIEW_CUTOFF, canonical_params
from hoikit.pipelines.sparse_view import bone_embedding, embedding_dim, posed_kinematics, soft_cutoff

D = torch.float64


def pose(seed=0, dtype=D):
    g = torch.Generator().manual_seed(seed)
    th = canonical_params(1, dtype)[0]
    th[9:] += 0.3 * torch.rand(27, dtype=dtype, generator=g)
    R = torch.linalg.qr(torch.randn(3, 3, dtype=dtype, generator=g))[0]
    R = R * torch.det(R).sign()
    th[:6] = matrix_to_rotation_6d(R[None])[0]
    th[6:9] = torch.tensor([0.05, -0.02, 0.5], dtype=dtype)
    L = torch.tensor([0.04, 0.035, 0.03, 0.025] * 5, dtype=dtype)
    L[::4] = torch.tensor([0.04, 0.09, 0.09, 0.085, 0.08], dtype=dtype)
    return th, L


def test_cutoff_values():
    c = torch.tensor(SPARSE_VIEW_CUTOFF, dtype=D)
    torch.testing.assert_close(soft_cutoff(c, c), torch.full((21,), 0.5, dtype=D))
    h = soft_cutoff(c + 0.02, c)  # k = 200: 1 - sigmoid(4)
    torch.testing.assert_close(h, torch.full((21,), 1 - 1 / (1 + math.exp(-4.0)), dtype=D))
    assert soft_cutoff(torch.zeros(21, dtype=D), c)[0] > 1 - 1e-6  # the wrist: 1 - sigmoid(-16)
    assert embedding_dim() == 21 * (21 + 45) == 1386 and embedding_dim(4, 2) == 21 * (9 + 15)


def test_local_coordinates_at_the_joints():
    """Joint j sits at the origin of its own local coordinates; its parent lies one bone length away."""
    th, L = pose()
    J = posed_kinematics(th, L).joints[0]
    e = bone_embedding(J, th, L)
    assert e.features.shape == (21, 1386) and e.v.shape == (21, 21) and e.r.shape == (21, 21, 3)
    torch.testing.assert_close(torch.diagonal(e.v), torch.zeros(21, dtype=D), atol=1e-9, rtol=0)
    par = list(BONE_PARENT_JOINT)
    ep = bone_embedding(J[par], th, L)
    torch.testing.assert_close(ep.v[torch.arange(20), torch.arange(1, 21)], L)
    torch.testing.assert_close(e.r.norm(dim=-1)[e.v > 1e-6], torch.ones(int((e.v > 1e-6).sum()), dtype=D))
    # features vanish far from every joint (all cut off)
    far = bone_embedding(J.mean(0, keepdim=True) + torch.tensor([[0.5, 0.0, 0.0]], dtype=D), th, L)
    assert far.h.max() < 1e-20 and far.features.abs().max() < 1e-18


def test_frame_invariance_under_rigid_motion():
    th, L = pose(1)
    g = torch.Generator().manual_seed(3)
    x = posed_kinematics(th, L).joints[0].mean(0) + 0.06 * torch.randn(50, 3, dtype=D, generator=g)
    A = torch.linalg.qr(torch.randn(3, 3, dtype=D, generator=g))[0]
    A = A * torch.det(A).sign()
    t = torch.tensor([0.1, 0.2, -0.3], dtype=D)
    th2 = th.clone()
    th2[:6] = matrix_to_rotation_6d((A @ rotation_6d_to_matrix(th[None, :6])[0])[None])[0]
    th2[6:9] = th[6:9] @ A.T + t
    e1 = bone_embedding(x, th, L)
    e2 = bone_embedding(x @ A.T + t, th2, L)
    torch.testing.assert_close(e2.local, e1.local, atol=1e-12, rtol=0)
    torch.testing.assert_close(e2.features, e1.features, atol=1e-10, rtol=0)
    # and it is not trivially constant: another pose changes it
    th3 = th.clone()
    th3[26] += 0.5
    assert (bone_embedding(x, th3, L).features - e1.features).abs().max() > 1e-3


def test_gradcheck_in_points_and_pose():
    th, L = pose(2)
    J = posed_kinematics(th, L).joints[0]
    x = (J[[2, 7]] + 0.01).clone().requires_grad_(True)
    sub = torch.tensor([0, 7, 8, 17, 27])  # palm rotation, translation, palm arch, index MCP, index DIP

    proj = torch.randn(21 * 14, 6, dtype=D, generator=torch.Generator().manual_seed(0))

    def f(a, b):  # a random projection of the features keeps the Jacobian small
        t = th.index_put((sub,), b)
        return bone_embedding(a, t, L, n_freq_v=2, n_freq_r=1).features @ proj

    torch.autograd.gradcheck(f, (x, th[sub].clone().requires_grad_(True)))


def test_bad_shapes():
    th, L = pose()
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        bone_embedding(torch.zeros(4, 2, dtype=D), th, L)
    with pytest.raises(ValueError, match="one hand"):
        posed_kinematics(th[None].expand(2, 36), L)
    with pytest.raises(ValueError, match="21"):
        bone_embedding(torch.zeros(4, 3, dtype=D), th, L, cutoff=(0.1,) * 20)
