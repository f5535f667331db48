import math

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from hoikit.geometry import (
    EULER_ORDERS, euler_to_matrix, matrix_to_euler,
    axis_angle_to_matrix, axis_angle_to_quaternion, cube_rotations, matrix_to_axis_angle, matrix_to_quaternion,
    matrix_to_rotation_6d, quaternion_to_axis_angle, quaternion_to_matrix, rotation_6d_to_matrix, skew,
)


def random_aa(n, max_angle=math.pi * 0.999, dtype=torch.float64):
    axis = torch.nn.functional.normalize(torch.randn(n, 3, dtype=dtype), dim=-1)
    return axis * torch.rand(n, 1, dtype=dtype) * max_angle


def test_quarter_turn_about_z_maps_x_to_y():
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0], dtype=torch.float64), torch.tensor([0.0, 1, 0], dtype=torch.float64), atol=1e-12)


def test_identity_everywhere():
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.equal(axis_angle_to_matrix(torch.zeros(3, dtype=torch.float64)), eye)
    assert torch.allclose(matrix_to_quaternion(eye), torch.tensor([1.0, 0, 0, 0], dtype=torch.float64))
    assert torch.allclose(matrix_to_axis_angle(eye), torch.zeros(3, dtype=torch.float64))
    assert torch.allclose(rotation_6d_to_matrix(matrix_to_rotation_6d(eye)), eye)


def test_rodrigues_matches_matrix_exponential():
    aa = random_aa(64)
    R = axis_angle_to_matrix(aa)
    ref = torch.linalg.matrix_exp(skew(aa))
    assert torch.allclose(R, ref, atol=1e-12)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(64, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(64, dtype=torch.float64), atol=1e-12)


@pytest.mark.parametrize("scale", [1e-9, 1e-4, 1.0, 3.1])
def test_round_trips(scale):
    aa = torch.nn.functional.normalize(torch.randn(50, 3, dtype=torch.float64), dim=-1) * scale
    R = axis_angle_to_matrix(aa)
    assert torch.allclose(matrix_to_axis_angle(R), aa, atol=1e-9)
    q = axis_angle_to_quaternion(aa)
    assert torch.allclose(quaternion_to_matrix(q), R, atol=1e-12)
    assert torch.allclose(quaternion_to_axis_angle(q), aa, atol=1e-10)
    qR = matrix_to_quaternion(R)
    assert torch.allclose(qR, q * torch.sign(q[:, :1]), atol=1e-9)
    assert torch.allclose(rotation_6d_to_matrix(matrix_to_rotation_6d(R)), R, atol=1e-12)


def test_matrix_to_quaternion_near_pi_is_stable():
    # 180-degree rotations: the trace branch is singular, Shepperd's method is not.
    for axis in torch.eye(3, dtype=torch.float64):
        R = axis_angle_to_matrix(axis * math.pi)
        q = matrix_to_quaternion(R)
        assert torch.allclose(quaternion_to_matrix(q), R, atol=1e-12)
        assert abs(q[0]) < 1e-6


def test_6d_gram_schmidt_of_non_orthogonal_input():
    d6 = torch.tensor([2.0, 0.0, 0.0, 1.0, 3.0, 0.0], dtype=torch.float64)
    R = rotation_6d_to_matrix(d6)
    assert torch.allclose(R, torch.eye(3, dtype=torch.float64), atol=1e-12)


def test_gradchecks_float64():
    aa = random_aa(4).requires_grad_(True)
    assert gradcheck(axis_angle_to_matrix, (aa,))
    tiny = (torch.randn(3, 3, dtype=torch.float64) * 1e-5).requires_grad_(True)
    assert gradcheck(axis_angle_to_matrix, (tiny,))
    zero = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    assert gradcheck(axis_angle_to_matrix, (zero,))
    q = torch.randn(4, 4, dtype=torch.float64, requires_grad=True)
    assert gradcheck(quaternion_to_matrix, (q,))
    d6 = torch.randn(4, 6, dtype=torch.float64, requires_grad=True)
    assert gradcheck(rotation_6d_to_matrix, (d6,))
    R = axis_angle_to_matrix(random_aa(4, max_angle=2.5)).detach().requires_grad_(True)
    assert gradcheck(matrix_to_axis_angle, (R,))


def test_gradient_of_rodrigues_at_zero_is_the_generator():
    # d(R v)/d(aa) at aa = 0 is -[v]_x.
    v = torch.tensor([0.3, -0.2, 0.9], dtype=torch.float64)
    J = torch.autograd.functional.jacobian(lambda a: axis_angle_to_matrix(a) @ v, torch.zeros(3, dtype=torch.float64))
    assert torch.allclose(J, -skew(v), atol=1e-12)


def test_dtype_device_and_batch_shapes_preserved():
    aa = torch.randn(2, 5, 3)
    R = axis_angle_to_matrix(aa)
    assert R.shape == (2, 5, 3, 3) and R.dtype == torch.float32
    assert matrix_to_quaternion(R).shape == (2, 5, 4)
    assert matrix_to_rotation_6d(R).shape == (2, 5, 6)


def test_bad_shapes_raise_clear_errors():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        axis_angle_to_matrix(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="6"):
        rotation_6d_to_matrix(torch.zeros(4, 5))
    with pytest.raises(TypeError):
        axis_angle_to_matrix(np.zeros(3))


def test_cube_rotations_are_the_24_element_group_sorted_by_angle():
    Q = cube_rotations(torch.float64)
    assert Q.shape == (24, 3, 3)
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(Q @ Q.transpose(1, 2), eye.expand(24, 3, 3), atol=0) and (torch.det(Q) > 0).all()
    flat = {tuple(M.flatten().tolist()) for M in Q}
    assert len(flat) == 24
    # closed under products and inverses: a group (the rotation group of the cube)
    assert all(tuple((A @ B).flatten().tolist()) in flat for A in Q for B in Q)
    angles = torch.rad2deg(matrix_to_axis_angle(Q).norm(dim=-1))
    counts = [int(((angles - a).abs() < 1e-6).sum()) for a in (0.0, 90.0, 120.0, 180.0)]
    assert counts == [1, 6, 8, 9] and torch.equal(Q[0], eye)
    assert (angles[1:] - angles[:-1] >= -1e-6).all()
    assert torch.equal(cube_rotations(torch.float64), Q) and cube_rotations().dtype == torch.float32


# ----------------------------------------------------------------------------- Euler angles
def random_euler(n, dtype=torch.float64):
    g = torch.Generator().manual_seed(n)
    ang = (torch.rand(n, 3, generator=g, dtype=dtype) - 0.5) * 2 * math.pi
    ang[:, 1] /= 2
    return ang


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_is_the_product_of_axis_rotations(order):
    ang = random_euler(20)
    axes = torch.eye(3, dtype=torch.float64)[["XYZ".index(c) for c in order]]
    ref = axis_angle_to_matrix(axes[0] * ang[:, :1]) @ axis_angle_to_matrix(axes[1] * ang[:, 1:2]) @ axis_angle_to_matrix(axes[2] * ang[:, 2:])
    assert torch.allclose(euler_to_matrix(ang, order), ref, atol=1e-14)


def test_euler_quarter_turn_bvh_channel_order():
    # "Zrotation Xrotation Yrotation" = 90 deg about Z only: x -> y.
    R = euler_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64), "ZXY")
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0], dtype=torch.float64), torch.tensor([0.0, 1, 0], dtype=torch.float64), atol=1e-15)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_round_trip_and_gimbal_lock(order):
    ang = random_euler(500)
    assert torch.allclose(matrix_to_euler(euler_to_matrix(ang, order), order), ang, atol=1e-12)
    for b in (math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-9, -math.pi / 2 + 1e-7, math.pi / 2 - 1e-4):
        locked = ang.clone()
        locked[:, 1] = b
        R = euler_to_matrix(locked, order)
        e = matrix_to_euler(R, order)
        assert torch.isfinite(e).all()
        assert (euler_to_matrix(e, order) - R).abs().max() < 1e-8
    # Random matrices (not built from angles) are reproduced too, float32 included.
    R = axis_angle_to_matrix(random_aa(200))
    assert (euler_to_matrix(matrix_to_euler(R, order), order) - R).abs().max() < 1e-12
    R32 = R.float()
    assert (euler_to_matrix(matrix_to_euler(R32, order), order) - R32).abs().max() < 1e-5


def test_euler_gradchecks_float64():
    ang = random_euler(4).requires_grad_()
    assert gradcheck(lambda a: euler_to_matrix(a, "ZXY"), (ang,))
    R = euler_to_matrix(random_euler(4)).detach().requires_grad_()  # away from gimbal lock
    assert gradcheck(lambda r: matrix_to_euler(r, "XZY"), (R,))


def test_euler_bad_order_and_shape():
    with pytest.raises(ValueError, match=r"order must be one of .*got 'XXY'"):
        euler_to_matrix(torch.zeros(3), "XXY")
    with pytest.raises(ValueError, match=r"angles must have shape \(\.\.\., 3\)"):
        euler_to_matrix(torch.zeros(4))
