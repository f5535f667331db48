import torch

from hoikit.geometry import levenberg_marquardt


def test_solves_many_linear_least_squares_at_once():
    g = torch.Generator().manual_seed(0)
    A = torch.randn(5, 8, 3, generator=g, dtype=torch.float64)
    b = torch.randn(5, 8, generator=g, dtype=torch.float64)

    def res(x):  # rows of x belong to problem i // (N // 5)
        n = x.shape[0] // 5
        return (A.repeat_interleave(n, 0) @ x[..., None])[..., 0] - b.repeat_interleave(n, 0)

    hist = []
    x = levenberg_marquardt(res, torch.zeros(5, 3, dtype=torch.float64), 20, history=hist)
    ref = torch.linalg.lstsq(A, b[..., None]).solution[..., 0]
    assert torch.allclose(x, ref, atol=1e-6)
    assert all(b_ <= a + 1e-12 for a, b_ in zip(hist, hist[1:]))  # accepted steps only lower the cost


def test_rosenbrock_and_frozen_parameters():
    def res(x):
        return torch.stack([10 * (x[:, 1] - x[:, 0] ** 2), 1 - x[:, 0], x[:, 2] - 5.0], -1)

    x0 = torch.tensor([[-1.2, 1.0, 0.0]], dtype=torch.float64)
    x = levenberg_marquardt(res, x0, 100, free=torch.tensor([1.0, 1.0, 0.0]))
    assert torch.allclose(x[0, :2], torch.ones(2, dtype=torch.float64), atol=1e-5)
    assert x[0, 2] == 0.0  # frozen
