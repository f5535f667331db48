
import numpy as np
import pytest
import torch
import trimesh

from hoikit.geometry import project
from hoikit.render import Lights, SoftRasterSettings, soft_render

D = torch.float64


def reference_raster(V, F, K, H, W):
    """Slow, obviously-correct z-buffer: every pixel centre against every face (barycentrics)."""
    uv = project(V[None], K[None])[0].numpy()
    z = V[:, 2].numpy()
    depth = np.zeros((H, W))
    face = -np.ones((H, W), dtype=np.int64)
    for j in range(H):
        for i in range(W):
            best = np.inf
            for fi, (a, b, c) in enumerate(F.numpy()):
                pa, pb, pc = uv[a], uv[b], uv[c]
                area = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
                if abs(area) < 1e-12:
                    continue
                q = np.array([i, j], float)
                l0 = ((pb[0] - q[0]) * (pc[1] - q[1]) - (pb[1] - q[1]) * (pc[0] - q[0])) / area
                l1 = ((pc[0] - q[0]) * (pa[1] - q[1]) - (pc[1] - q[1]) * (pa[0] - q[0])) / area
                l2 = 1 - l0 - l1
                if min(l0, l1, l2) <= 0:
                    continue
                zz = 1.0 / (l0 / z[a] + l1 / z[b] + l2 / z[c])
                if zz < best:
                    best, depth[j, i], face[j, i] = zz, zz, fi
    return depth, face


def scene(subdiv=1, dtype=D):
    s = trimesh.creation.icosphere(subdivisions=subdiv, radius=0.05)
    V = torch.tensor(s.vertices, dtype=dtype) + torch.tensor([0.01, -0.005, 0.3], dtype=dtype)
    F = torch.tensor(s.faces, dtype=torch.int64)
    return V, F


K24 = torch.tensor([[40.0, 0.0, 11.7], [0.0, 42.0, 12.2], [0.0, 0.0, 1.0]], dtype=D)


def test_hard_mode_matches_the_reference_rasterizer_exactly():
    V, F = scene(1)
    # A second mesh in front, partly covering the first.
    box = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    Vb = torch.tensor(box.vertices, dtype=D) + torch.tensor([0.02, 0.01, 0.22], dtype=D)
    Fb = torch.tensor(box.faces, dtype=torch.int64)
    r = soft_render([(V, F, None, 1), (Vb, Fb, None, 2)], K24, (24, 24), SoftRasterSettings(hard=True), lights=None)
    allV = torch.cat([V, Vb])
    allF = torch.cat([F, Fb + len(V)])
    depth, face = reference_raster(allV, allF, K24, 24, 24)
    assert np.array_equal(r.face_index[0, 0].numpy(), face)
    assert np.allclose(r.depth[0, 0].numpy(), depth, atol=1e-5)
    mask = np.where(face < 0, 0, np.where(face < len(F), 1, 2))
    assert np.array_equal(r.mask[0, 0].numpy(), mask)
    assert (mask == 2).sum() > 10 and (mask == 1).sum() > 10


def test_projected_vertices_land_where_project_puts_them():
    # A tiny triangle around a vertex's projection covers exactly that pixel centre.
    K = torch.tensor([[300.0, 0.0, 31.5], [0.0, 300.0, 30.5], [0.0, 0.0, 1.0]], dtype=D)
    p = torch.tensor([[0.013, -0.007, 0.5]], dtype=D)
    uv = project(p[None], K[None])[0, 0]
    i, j = int(round(uv[0].item())), int(round(uv[1].item()))
    # Triangle in the image plane spanning +-0.3 px around (i, j), lifted to z = 0.5.
    pts = torch.tensor([[i - 0.3, j - 0.3], [i + 0.3, j - 0.3], [i, j + 0.3]], dtype=D)
    z = 0.5
    V = torch.stack([(pts[:, 0] - K[0, 2]) * z / K[0, 0], (pts[:, 1] - K[1, 2]) * z / K[1, 1], torch.full((3,), z, dtype=D)], 1)
    r = soft_render([(V, torch.tensor([[0, 1, 2]]), None)], K, (64, 64), SoftRasterSettings(hard=True), lights=None)
    covered = r.silhouette[0, 0].nonzero().tolist()
    assert covered == [[j, i]]


def test_soft_silhouette_and_colour_finite_differences():
    V, F = scene(0)
    K = torch.tensor([[30.0, 0.0, 7.5], [0.0, 30.0, 7.5], [0.0, 0.0, 1.0]], dtype=D)
    col = torch.rand(len(V), 3, dtype=D, generator=torch.Generator().manual_seed(0))
    st = SoftRasterSettings(sigma=2.0, gamma=0.05)
    w = torch.rand(3, 16, 16, dtype=D, generator=torch.Generator().manual_seed(1))

    def loss(v, c):
        r = soft_render([(v, F, c)], K, (16, 16), st, lights=Lights())
        return (r.silhouette[0, 0] * w[0]).sum() + (r.rgb[0] * w).sum()

    Vg, cg = V.clone().requires_grad_(True), col.clone().requires_grad_(True)
    loss(Vg, cg).backward()
    h = 1e-7
    for k in (0, 5, 9):
        for a in range(3):
            dv = torch.zeros_like(V)
            dv[k, a] = h
            fd = (loss(V + dv, col) - loss(V - dv, col)) / (2 * h)
            assert abs(fd.item() - Vg.grad[k, a].item()) < 1e-4 * max(1.0, abs(fd.item()))
        dc = torch.zeros_like(col)
        dc[k, 1] = h
        fd = (loss(V, col + dc) - loss(V, col - dc)) / (2 * h)
        assert abs(fd.item() - cg.grad[k, 1].item()) < 1e-5 * max(1.0, abs(fd.item()))


def test_fitting_a_sphere_translation_to_a_silhouette_converges():
    V, F = scene(2, dtype=torch.float32)
    K = torch.tensor([[120.0, 0.0, 31.5], [0.0, 120.0, 31.5], [0.0, 0.0, 1.0]])
    st = SoftRasterSettings(sigma=1.0)
    target = soft_render([(V, F, None)], K, (64, 64), st, lights=None).silhouette.detach()
    t = torch.tensor([0.03, -0.02, 0.0], requires_grad=True)
    opt = torch.optim.Adam([t], lr=0.004)
    for _ in range(80):
        opt.zero_grad()
        sil = soft_render([(V + t, F, None)], K, (64, 64), st, lights=None).silhouette
        ((sil - target) ** 2).mean().backward()
        opt.step()
    assert t.detach()[:2].norm() < 2e-3  # 3.6 cm of offset brought to under 2 mm


def test_soft_limits_and_per_face_colours():
    V, F = scene(2)
    K = torch.tensor([[100.0, 0.0, 15.5], [0.0, 100.0, 15.5], [0.0, 0.0, 1.0]], dtype=D)
    hard = soft_render([(V, F, None)], K, (32, 32), SoftRasterSettings(hard=True), lights=None)
    sharp = soft_render([(V, F, None)], K, (32, 32), SoftRasterSettings(sigma=1e-3, gamma=1e-5), lights=None)
    assert (sharp.silhouette - hard.silhouette).abs().mean() < 0.02
    # Interior pixels (the hard mask eroded by one pixel): at the rim soft depth mixes neighbours.
    inside = -torch.nn.functional.max_pool2d(-hard.silhouette, 3, 1, 1)[0, 0] > 0
    assert inside.sum() > 100
    assert torch.allclose(sharp.depth[0, 0][inside], hard.depth[0, 0][inside], atol=1e-3)  # 1 mm: neighbours mix
    fc = torch.rand(len(F), 3, dtype=D, generator=torch.Generator().manual_seed(2))
    r = soft_render([(V, F, fc)], K, (32, 32), SoftRasterSettings(hard=True), lights=None)
    fi = r.face_index[0, 0]
    assert torch.allclose(r.rgb[0].permute(1, 2, 0)[fi >= 0], fc[fi[fi >= 0]])
    # Batched meshes render like single ones.
    Vb = torch.stack([V, V + torch.tensor([0.01, 0.0, 0.0], dtype=D)])
    rb = soft_render([(Vb, F, None)], K, (32, 32), SoftRasterSettings(hard=True), lights=None)
    assert torch.equal(rb.face_index[0], hard.face_index[0])


def test_bad_input():
    V, F = scene(0)
    with pytest.raises(ValueError, match="NaN"):
        soft_render([(V * float("nan"), F, None)], K24, (8, 8))
    with pytest.raises(ValueError, match="face indices"):
        soft_render([(V, F + 100, None)], K24, (8, 8))
    with pytest.raises(ValueError, match="K must be"):
        soft_render([(V, F, None)], torch.eye(4), (8, 8))
    with pytest.raises(ValueError, match="colors"):
        soft_render([(V, F, torch.zeros(5, 3))], K24, (8, 8))
