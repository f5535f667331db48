"""Dense and coarse-to-fine marching cubes (hoikit.geometry.isosurface)."""

import numpy as np
import pytest
import torch
from torch import nn

from hoikit.geometry import is_watertight
from hoikit.geometry.isosurface import IsoSurface, grid_points, marching_cubes_coarse_to_fine, marching_cubes_dense
from hoikit.metrics import chamfer_cm2

BOUNDS = [[-0.08, -0.07, -0.09], [0.09, 0.08, 0.07]]
HAND_BOUNDS = [[-0.03, -0.05, -0.03], [0.12, 0.05, 0.035]]
CENTRE = torch.tensor([0.004, -0.003, 0.002])


def sphere(p, r=0.05):
    return (p - CENTRE.to(p)).norm(dim=1) - r


def capsule(p, a, b, r):
    a, b = torch.as_tensor(a, dtype=p.dtype), torch.as_tensor(b, dtype=p.dtype)
    ab = b - a
    t = ((p - a) @ ab / (ab @ ab)).clamp(0, 1)
    return (p - a - t[:, None] * ab).norm(dim=1) - r


def hand_like(p):
    """A palm and five fingers as a union of capsules: a 1-Lipschitz, hand-sized SDF (metres)."""
    parts = [capsule(p, [0.0, -0.02, 0], [0.0, 0.02, 0], 0.02)]
    for y, length in zip((-0.03, -0.015, 0.0, 0.015, 0.03), (0.05, 0.07, 0.08, 0.075, 0.06)):
        parts.append(capsule(p, [0.02, y * 0.8, 0], [0.02 + length, y, 0.005], 0.007))
    return torch.stack(parts, 0).min(0).values


def sorted_vertices(s: IsoSurface) -> np.ndarray:
    v = np.round(s.vertices, 12)
    return v[np.lexsort(v.T[::-1])]


def signed_volume(s: IsoSurface) -> float:
    v, f = s.vertices, s.faces
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def test_grid_points():
    axes, spacing = grid_points(BOUNDS, 18)
    assert axes.shape == (3, 18)
    assert np.allclose(spacing, (np.array(BOUNDS[1]) - BOUNDS[0]) / 17)
    assert np.allclose(axes[:, 0], BOUNDS[0]) and np.array_equal(axes[:, -1], np.array(BOUNDS[1], dtype=float))


def test_dense_sphere_geometry():
    s = marching_cubes_dense(sphere, BOUNDS, resolution=64)
    h = float(np.max((np.array(BOUNDS[1]) - BOUNDS[0]) / 63))
    assert not s.empty and s.n_evaluations == 64**3 and s.resolution == 64
    assert s.vertices.dtype == np.float64 and s.faces.dtype == np.int64
    r = np.linalg.norm(s.vertices - CENTRE.numpy(), axis=1)
    assert np.abs(r - 0.05).max() < 0.1 * h  # linear interpolation error along an edge is O(h^2 / R)
    assert is_watertight(s.faces)
    vol = signed_volume(s)
    assert vol > 0  # outward faces for an SDF negative inside
    assert vol == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.01)
    mid = 0.5 * (s.vertices.min(0) + s.vertices.max(0))
    assert np.allclose(mid, CENTRE.numpy(), atol=1e-5)  # world coordinates


def test_level_offsets_the_surface():
    s = marching_cubes_dense(sphere, BOUNDS, resolution=48, level=0.01)
    r = np.linalg.norm(s.vertices - CENTRE.numpy(), axis=1)
    assert np.abs(r - 0.06).mean() < 2e-4
    c = marching_cubes_coarse_to_fine(sphere, BOUNDS, resolution=48, base=8, level=0.01)
    assert np.array_equal(sorted_vertices(c), sorted_vertices(s))


@pytest.mark.parametrize("fn,resolution,base", [(sphere, 128, 16), (hand_like, 96, 16), (hand_like, 50, 8)])
def test_coarse_to_fine_equals_dense(fn, resolution, base):
    bounds = BOUNDS if fn is sphere else HAND_BOUNDS
    d = marching_cubes_dense(fn, bounds, resolution)
    c = marching_cubes_coarse_to_fine(fn, bounds, resolution, base=base)
    # the same grid values in every cell the surface crosses: the same vertices and triangles
    assert len(c.vertices) == len(d.vertices) and len(c.faces) == len(d.faces)
    assert np.array_equal(sorted_vertices(c), sorted_vertices(d))
    assert chamfer_cm2(c.vertices, d.vertices) < 1e-4  # the vertex sets: no sampling noise
    assert is_watertight(c.faces) and is_watertight(d.faces)
    ratio = d.n_evaluations / c.n_evaluations
    assert ratio > {128: 10, 96: 4, 50: 2}[resolution]


def test_coarse_to_fine_counts_real_evaluations():
    seen = []

    def counted(p):
        seen.append(len(p))
        return hand_like(p)

    c = marching_cubes_coarse_to_fine(counted, BOUNDS, 64, base=8, chunk=5000)
    assert sum(seen) == c.n_evaluations and max(seen) <= 5000
    d = marching_cubes_coarse_to_fine(hand_like, BOUNDS, 64, base=8, chunk=10**7)
    assert np.array_equal(d.vertices, c.vertices) and np.array_equal(d.faces, c.faces)  # deterministic, chunk-free


class _RandomSDF(nn.Module):
    """An SDF MLP with random weights: geometric initialisation (Atzmon & Lipman, SAL, CVPR 2020)
    gives about |x| - 0.5, and the noise on the last layer bends it into a random blob."""

    def __init__(self, hidden=64, layers=3, seed=0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        dims = [3] + [hidden] * layers + [1]
        self.lins = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        with torch.no_grad():
            for i, lin in enumerate(self.lins):
                if i < len(self.lins) - 1:
                    lin.weight.copy_(torch.randn(lin.weight.shape, generator=g) * (2 / dims[i + 1]) ** 0.5)
                    lin.bias.zero_()
                else:
                    mean = (np.pi / dims[i]) ** 0.5
                    lin.weight.copy_(mean + torch.randn(lin.weight.shape, generator=g) * 0.3 / dims[i] ** 0.5)
                    lin.bias.fill_(-0.5)

    def forward(self, x):
        for lin in self.lins[:-1]:
            x = nn.functional.softplus(lin(x), beta=100)
        return self.lins[-1](x).squeeze(-1)


def test_coarse_to_fine_equals_dense_on_random_mlp():
    net = _RandomSDF()
    b = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
    d = marching_cubes_dense(net, b, 64)
    c = marching_cubes_coarse_to_fine(net, b, 64, base=8)
    assert not d.empty and len(d.faces) > 1000
    assert np.array_equal(sorted_vertices(c), sorted_vertices(d))
    assert chamfer_cm2(c.vertices, d.vertices) < 1e-4  # the vertex sets: no sampling noise
    assert d.n_evaluations / c.n_evaluations > 4


def test_coarse_to_fine_prunes_a_truncated_sdf():
    # a decoder trained on clamped SDF values (Eq. 12 of the Sensors 2026 RGB-D paper) reads about
    # delta off the surface; cells up to 2 * delta wide must still be pruned (the half-diagonal
    # test), which the largest-corner test alone cannot do: it evaluated 5.7x fewer points than
    # dense here
    delta = 0.005
    trunc = lambda p: sphere(p).clamp(-delta, delta)  # noqa: E731
    d = marching_cubes_dense(trunc, BOUNDS, 128)
    c = marching_cubes_coarse_to_fine(trunc, BOUNDS, 128, base=16)
    assert np.array_equal(c.vertices, d.vertices) and np.array_equal(c.faces, d.faces)
    assert d.n_evaluations / c.n_evaluations > 10


def test_coarse_to_fine_keeps_a_blob_half_a_diagonal_from_the_corners():
    # a tiny sphere near a coarse cell's centre: every corner reads a little under half the
    # diagonal, so the cell must be refined (a rule pruning at a quarter diagonal would lose it).
    # With band = 0.5 (claiming f is flatter than it is) the guarantee is void and it is lost.
    axes_n = 33  # stride-1 grid; the base-4 level has cells of 8 spacings
    b = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]
    h = 1.0 / (axes_n - 1)
    centre = torch.tensor([4 * h, 4 * h, 4 * h], dtype=torch.float64) + 0.3 * h  # inside the first coarse cell
    blob = lambda p: (p.double() - centre).norm(dim=1) - 0.6 * h  # noqa: E731
    d = marching_cubes_dense(blob, b, axes_n)
    assert not d.empty
    c = marching_cubes_coarse_to_fine(blob, b, axes_n, base=4)
    assert np.array_equal(c.vertices, d.vertices) and np.array_equal(c.faces, d.faces)
    lost = marching_cubes_coarse_to_fine(blob, b, axes_n, base=4, band=0.5)
    assert lost.empty


def test_band_covers_a_steeper_function():
    # a 10-Lipschitz function (10x an SDF) with band=10 still gives the dense result
    steep = lambda p: 10.0 * hand_like(p)  # noqa: E731
    d = marching_cubes_dense(steep, BOUNDS, 64)
    c = marching_cubes_coarse_to_fine(steep, BOUNDS, 64, base=8, band=10.0)
    assert np.array_equal(sorted_vertices(c), sorted_vertices(d))
    # and band scales the work: a wider band evaluates more points
    c1 = marching_cubes_coarse_to_fine(hand_like, BOUNDS, 64, base=8, band=1.0)
    c3 = marching_cubes_coarse_to_fine(hand_like, BOUNDS, 64, base=8, band=3.0)
    assert c3.n_evaluations > c1.n_evaluations
    assert np.array_equal(sorted_vertices(c1), sorted_vertices(c3))


@pytest.mark.parametrize("extract", [marching_cubes_dense, marching_cubes_coarse_to_fine])
def test_no_surface_is_flagged_empty(extract):
    s = extract(lambda p: p.norm(dim=1) + 1.0, BOUNDS, 32)
    assert s.empty and s.vertices.shape == (0, 3) and s.faces.shape == (0, 3)
    s = extract(lambda p: -p.norm(dim=1) - 1.0, BOUNDS, 32)  # all inside
    assert s.empty


def test_float64_points_and_numpy_output():
    seen = {}

    def fn(p):
        seen["dtype"] = p.dtype
        return sphere(p).numpy()

    s = marching_cubes_dense(fn, BOUNDS, 24, dtype=torch.float64)
    assert seen["dtype"] == torch.float64 and not s.empty


@pytest.mark.parametrize("extract", [marching_cubes_dense, marching_cubes_coarse_to_fine])
def test_validation(extract):
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        extract(sphere, [[0, 0], [1, 1]], 16)
    with pytest.raises(ValueError, match="max > min"):
        extract(sphere, [[0, 0, 0], [1, 0, 1]], 16)
    with pytest.raises(ValueError, match="resolution"):
        extract(sphere, BOUNDS, 2.5)
    with pytest.raises(ValueError, match="NaN"):
        extract(lambda p: torch.full((len(p),), float("nan")), BOUNDS, 16)
    with pytest.raises(ValueError, match="shape"):
        extract(lambda p: p[:, :2], BOUNDS, 16)
    with pytest.raises(ValueError, match="callable"):
        extract("sdf", BOUNDS, 16)


def test_coarse_to_fine_validation():
    with pytest.raises(ValueError, match="base"):
        marching_cubes_coarse_to_fine(sphere, BOUNDS, 32, base=0)
    with pytest.raises(ValueError, match="band"):
        marching_cubes_coarse_to_fine(sphere, BOUNDS, 32, band=-1.0)
