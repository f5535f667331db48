import math

import pytest
import torch
from torch.autograd import gradcheck

from hoikit.geometry import (
    axis_angle_to_matrix, compose_transforms, crop_intrinsics, intrinsics_from_fov, invert_transform,
    make_transform, project, transform_points, unproject,
)


def rand_T(n):
    R = axis_angle_to_matrix(torch.randn(n, 3, dtype=torch.float64))
    return make_transform(R, torch.randn(n, 3, dtype=torch.float64))


def test_transform_convention_is_x_RT_plus_t():
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    T = make_transform(R, torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))
    p = transform_points(torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64), T)
    assert torch.allclose(p, torch.tensor([[1.0, 1.0, 0.0]], dtype=torch.float64), atol=1e-12)


def test_inverse_and_composition():
    T = rand_T(8)
    eye = torch.eye(4, dtype=torch.float64).expand(8, 4, 4)
    assert torch.allclose(compose_transforms(T, invert_transform(T)), eye, atol=1e-12)
    assert torch.allclose(invert_transform(T), torch.linalg.inv(T), atol=1e-12)
    A, B = rand_T(8), rand_T(8)
    x = torch.randn(8, 5, 3, dtype=torch.float64)
    assert torch.allclose(transform_points(x, compose_transforms(A, B)), transform_points(transform_points(x, B), A), atol=1e-12)


def test_projection_analytic_and_round_trip():
    K = torch.tensor([[[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    p = torch.tensor([[[0.1, -0.2, 2.0]]], dtype=torch.float64)
    uv = project(p, K)
    assert torch.allclose(uv, torch.tensor([[[320.0 + 25.0, 240.0 - 40.0]]], dtype=torch.float64))
    pts = torch.randn(3, 100, 3, dtype=torch.float64)
    pts[..., 2] = pts[..., 2].abs() + 0.5
    Ks = K.expand(3, 3, 3)
    back = unproject(project(pts, Ks), pts[..., 2], Ks)
    assert torch.allclose(back, pts, atol=1e-10)


def test_projection_gradcheck():
    K = torch.tensor([[[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    p = torch.randn(1, 6, 3, dtype=torch.float64)
    p[..., 2] += 3.0
    assert gradcheck(lambda x: project(x, K), (p.requires_grad_(True),))


def test_crop_intrinsics_moves_pixels_like_the_crop():
    K = torch.tensor([[[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    box = torch.tensor([[100.0, 50.0, 200.0, 100.0]], dtype=torch.float64)
    Kc = crop_intrinsics(K, box, (128, 256))
    p = torch.tensor([[[0.05, 0.02, 1.0]]], dtype=torch.float64)
    uv, uvc = project(p, K), project(p, Kc)
    assert torch.allclose(uvc[..., 0], (uv[..., 0] - 100.0 + 0.5) * 256 / 200 - 0.5, atol=1e-10)
    assert torch.allclose(uvc[..., 1], (uv[..., 1] - 50.0 + 0.5) * 128 / 100 - 0.5, atol=1e-10)
    # pixel centres map to pixel centres: a 2x down-sampling puts crop pixel 0 between source 100 and 101,
    # and the crop's edges on the source region's edges
    K2 = crop_intrinsics(K, torch.tensor([[100.0, 50.0, 200.0, 100.0]], dtype=torch.float64), (50, 100))
    S = K2[0] @ torch.linalg.inv(K[0])
    edge = S @ torch.tensor([99.5, 49.5, 1.0], dtype=torch.float64)
    assert torch.allclose(edge[:2], torch.tensor([-0.5, -0.5], dtype=torch.float64), atol=1e-12)
    centre = S @ torch.tensor([100.5, 50.5, 1.0], dtype=torch.float64)
    assert torch.allclose(centre[:2], torch.tensor([0.0, 0.0], dtype=torch.float64), atol=1e-12)
    # no resampling: a pure shift
    K3 = crop_intrinsics(K, torch.tensor([[10.0, 20.0, 64.0, 64.0]], dtype=torch.float64), (64, 64))
    assert torch.allclose(K3[0, :2, 2], K[0, :2, 2] - torch.tensor([10.0, 20.0], dtype=torch.float64))


def test_intrinsics_from_fov():
    K = intrinsics_from_fov(90.0, (200, 400), dtype=torch.float64)
    assert torch.allclose(K[0, 0, 0], torch.tensor(200.0, dtype=torch.float64))
    assert K[0, 0, 2] == 199.5 and K[0, 1, 2] == 99.5  # the image centre; pixel centres at integers


def test_errors_name_the_expected_shape():
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        project(torch.zeros(5, 3), torch.eye(3)[None])
    with pytest.raises(ValueError, match=r"\(B, 3, 3\)"):
        project(torch.zeros(2, 5, 3), torch.eye(3)[None].expand(3, 3, 3))
    with pytest.raises(ValueError, match="4, 4"):
        invert_transform(torch.eye(3))
