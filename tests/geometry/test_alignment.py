import numpy as np
import pytest
import scipy.linalg
import torch

from hoikit.geometry import axis_angle_to_matrix, kabsch_umeyama, orthogonal_procrustes


def random_case(B=3, N=21, seed=0, noise=0.0):
    g = torch.Generator().manual_seed(seed)
    src = torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    R = axis_angle_to_matrix(torch.randn(B, 3, generator=g, dtype=torch.float64))
    s = 0.5 + torch.rand(B, generator=g, dtype=torch.float64)
    t = torch.randn(B, 3, generator=g, dtype=torch.float64)
    dst = s[:, None, None] * src @ R.transpose(1, 2) + t[:, None] + noise * torch.randn(B, N, 3, generator=g,
                                                                                         dtype=torch.float64)
    return src, dst, R, s, t


def test_recovers_an_exact_similarity_and_rigid_transform():
    src, dst, R, s, t = random_case()
    a = kabsch_umeyama(src, dst, with_scale=True)
    torch.testing.assert_close(a.rotation, R)
    torch.testing.assert_close(a.scale, s)
    torch.testing.assert_close(a.translation, t)
    torch.testing.assert_close(a.apply(src), dst)
    assert torch.allclose(torch.linalg.det(a.rotation), torch.ones(3, dtype=torch.float64))
    rigid = kabsch_umeyama(src, src @ R.transpose(1, 2) + t[:, None])
    torch.testing.assert_close(rigid.rotation, R)
    assert torch.equal(rigid.scale, torch.ones(3, dtype=torch.float64))


def test_matches_scipy_orthogonal_procrustes_and_the_umeyama_closed_form():
    src, dst, *_ = random_case(noise=0.3, seed=1)
    a = kabsch_umeyama(src, dst, with_scale=True, allow_reflection=True)
    for b in range(3):
        x = (src[b] - src[b].mean(0)).numpy()
        y = (dst[b] - dst[b].mean(0)).numpy()
        Q, tr = scipy.linalg.orthogonal_procrustes(x, y)  # x @ Q ~ y
        np.testing.assert_allclose(a.rotation[b].numpy(), Q.T, atol=1e-10)
        np.testing.assert_allclose(a.scale[b].item(), tr / (x**2).sum(), rtol=1e-10)
    # the optimum: no small perturbation of the fitted transform lowers the residual
    best = (a.apply(src) - dst).pow(2).sum()
    for k in range(5):
        dR = axis_angle_to_matrix(1e-3 * torch.randn(3, 3, generator=torch.Generator().manual_seed(k),
                                                     dtype=torch.float64))
        worse = ((a.scale[:, None, None] * src @ (dR @ a.rotation).transpose(1, 2) + a.translation[:, None]) - dst)
        assert worse.pow(2).sum() > best


def test_reflections_are_refused_unless_allowed():
    src, *_ = random_case(seed=2)
    mirrored = src * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    proper = kabsch_umeyama(src, mirrored)
    assert torch.allclose(torch.linalg.det(proper.rotation), torch.ones(3, dtype=torch.float64))
    improper = kabsch_umeyama(src, mirrored, allow_reflection=True)
    torch.testing.assert_close(improper.apply(src), mirrored)
    R, tr = orthogonal_procrustes(src, mirrored, allow_reflection=True)
    torch.testing.assert_close(tr, src.pow(2).sum((1, 2)))  # exact fit: trace = sum |x|^2


def test_weights_select_the_correspondences():
    src, dst, R, s, t = random_case(seed=3)
    w = torch.ones(3, 21, dtype=torch.float64)
    w[:, 15:] = 0
    corrupted = dst.clone()
    corrupted[:, 15:] += 5.0  # outliers with zero weight change nothing
    a = kabsch_umeyama(src, corrupted, weights=w, with_scale=True)
    torch.testing.assert_close(a.rotation, R)
    torch.testing.assert_close(a.scale, s)
    b = kabsch_umeyama(src[:, :15], dst[:, :15], with_scale=True)
    torch.testing.assert_close(a.translation, b.translation)
    with pytest.raises(ValueError, match="weights"):
        kabsch_umeyama(src, dst, weights=torch.ones(3, 20))
    with pytest.raises(ValueError, match="src and dst"):
        kabsch_umeyama(src, dst[:, :20])


def test_gradcheck_float64():
    src, dst, *_ = random_case(B=2, N=6, seed=4, noise=0.2)
    w = torch.rand(2, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(5)) + 0.5

    def f(x, y, w):
        a = kabsch_umeyama(x, y, weights=w, with_scale=True)
        return a.apply(x), a.rotation, a.scale

    assert torch.autograd.gradcheck(f, (src.requires_grad_(), dst.requires_grad_(), w.requires_grad_()))


def test_half_precision_inputs_and_autocast_solve_in_float32():
    """Under bf16 autocast (a training with --precision bf16) the rotation is the float32 one to the
    bit; bf16 inputs give a float32 rotation of the rounded points (SVD has no bf16 kernel)."""
    src, dst, R, *_ = random_case(seed=2)
    src32, dst32 = src.float(), (src @ R.transpose(1, 2)).float()
    ref, tr = orthogonal_procrustes(src32, dst32)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got, tr_got = orthogonal_procrustes(src32, dst32)
    assert got.dtype == torch.float32 and torch.equal(got, ref) and torch.equal(tr_got, tr)
    half, _ = orthogonal_procrustes(src32.bfloat16(), dst32.bfloat16())
    assert half.dtype == torch.float32
    torch.testing.assert_close(half, R.float(), atol=2e-2, rtol=0)  # bf16 keeps ~3 significant digits
    assert torch.allclose(torch.linalg.det(half), torch.ones(3), atol=1e-5)
