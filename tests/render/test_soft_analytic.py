"""The soft rasteriser's analytic-gradient path (hoikit.render._soft_grad) against the autograd path
(SoftRasterSettings(analytic_backward=False), the previous implementation) and finite differences."""

import math
from dataclasses import replace

import pytest
import torch
import trimesh

from hoikit.geometry import project
from hoikit.render import Lights, SoftRasterSettings, soft_render
from hoikit.render import _soft_grad
from hoikit.render.soft import _pair_geometry, _pairs

D = torch.float64
LIGHTS = Lights(ambient=0.3, directions=((0.2, -0.4, -1.0), (-1.0, 0.3, -0.5)), intensities=(0.6, 0.5))


def two_meshes(dtype=D, degenerate=False):
    """A sphere and a box partly in front of it (camera frame), per-vertex colours. No face lies in
    a plane through the camera centre (those project to slivers whose gradients are ill-conditioned
    on both paths)."""
    s = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    V1 = torch.tensor(s.vertices, dtype=dtype) + torch.tensor([0.01, -0.005, 0.3], dtype=dtype)
    F1 = torch.tensor(s.faces, dtype=torch.int64)
    box = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    V2 = torch.tensor(box.vertices, dtype=dtype) + torch.tensor([0.023, 0.011, 0.25], dtype=dtype)
    F2 = torch.tensor(box.faces, dtype=torch.int64)
    if degenerate:  # a zero-area face (two equal vertices) still covers its edge's neighbourhood
        F2 = torch.cat([F2, torch.tensor([[0, 0, 1]])])
    g = torch.Generator().manual_seed(0)
    C1 = torch.rand(len(V1), 3, dtype=dtype, generator=g)
    C2 = torch.rand(len(V2), 3, dtype=dtype, generator=g)
    return (V1, F1, C1), (V2, F2, C2)


K32 = torch.tensor([[70.0, 0.0, 15.3], [0.0, 72.0, 14.6], [0.0, 0.0, 1.0]], dtype=D)


def render_and_grads(meshes, K, size, st, lights, per_face=False, batch=1, fast=True):
    """Render with gradients to every vertex, colour and K; returns the images and the grads."""
    leaves, inputs = [], []
    g = torch.Generator().manual_seed(1)
    for k, (V, F, C) in enumerate(meshes):
        if batch > 1:
            V = torch.stack([V + 0.003 * i for i in range(batch)])
        if per_face:
            C = torch.rand(len(F), 3, dtype=V.dtype, generator=g)
        V, C = V.clone().requires_grad_(True), C.clone().requires_grad_(True)
        leaves += [V, C]
        inputs.append((V, F, C, k + 1))
    Kg = K.to(meshes[0][0].dtype).clone().requires_grad_(True)
    r = soft_render(inputs, Kg, size, replace(st, analytic_backward=fast), lights=lights)
    H, W = size
    w = torch.rand(5, H, W, dtype=Kg.dtype, generator=torch.Generator().manual_seed(2))
    loss = (r.silhouette[:, 0] * w[0]).sum() + (r.rgb * w[1:4]).sum() + (r.depth[:, 0] * w[4]).sum()
    loss.backward()
    return (r.silhouette, r.rgb, r.depth), [x.grad for x in leaves] + [Kg.grad]


@pytest.mark.parametrize("lights", [LIGHTS, None], ids=["shaded", "albedo"])
@pytest.mark.parametrize("per_face", [False, True], ids=["vertex-colours", "face-colours"])
def test_analytic_backward_matches_autograd_float64(lights, per_face):
    meshes = two_meshes(degenerate=True)
    st = SoftRasterSettings(sigma=0.5, gamma=1e-3)
    for batch in (1, 2):
        img_a, grad_a = render_and_grads(meshes, K32, (29, 35), st, lights, per_face, batch, fast=True)
        img_b, grad_b = render_and_grads(meshes, K32, (29, 35), st, lights, per_face, batch, fast=False)
        for a, b in zip(img_a, img_b):
            assert torch.allclose(a, b, rtol=0, atol=1e-12)
        for a, b in zip(grad_a, grad_b):
            assert a is not None and b is not None
            assert torch.allclose(a, b, rtol=1e-9, atol=1e-10 * b.abs().max().item()), (a - b).abs().max()
        assert grad_a[0].abs().sum() > 0 and grad_a[-1].abs().sum() > 0


def test_analytic_backward_matches_autograd_float32_default_settings():
    # Default sigma / gamma (gamma = 1e-4 amplifies float32 rounding of depth ~1e4x in the weights):
    # the images agree to the last bits and the gradients to ~1e-6 of their scale.
    meshes = two_meshes(torch.float32)
    st = SoftRasterSettings()
    img_a, grad_a = render_and_grads(meshes, K32, (32, 32), st, LIGHTS)
    img_b, grad_b = render_and_grads(meshes, K32, (32, 32), st, LIGHTS, fast=False)
    for a, b in zip(img_a, img_b):
        assert (a - b).abs().max() < 1e-6
    for a, b in zip(grad_a, grad_b):
        assert (a - b).abs().max() <= 2e-5 * b.abs().max()


def test_analytic_backward_gradcheck():
    # Finite differences of the whole renderer through the hand-written backward (float64).
    s = trimesh.creation.icosphere(subdivisions=0, radius=0.05)
    V = torch.tensor(s.vertices, dtype=D) + torch.tensor([0.004, -0.003, 0.3], dtype=D)
    F = torch.tensor(s.faces, dtype=torch.int64)
    Kt = torch.tensor([[30.0, 0.0, 5.6], [0.0, 31.0, 5.3], [0.0, 0.0, 1.0]], dtype=D)
    g = torch.Generator().manual_seed(3)
    col = torch.rand(len(V), 3, dtype=D, generator=g)
    fcol = torch.rand(len(F), 3, dtype=D, generator=g)
    st = SoftRasterSettings(sigma=2.0, gamma=0.05)
    proj = torch.randn(6, 5 * 12 * 12, dtype=D, generator=g)  # 6 random views of all the pixels

    def views(r):
        return proj @ torch.cat([r.silhouette.reshape(-1), r.rgb.reshape(-1), r.depth.reshape(-1)])

    def fn_vertex(v, c, k):
        return views(soft_render([(v, F, c)], k, (12, 12), st, lights=LIGHTS))

    def fn_face(v):  # per-face colours, unshaded: the geometry path without colour interpolation
        return views(soft_render([(v, F, fcol)], Kt, (12, 12), st, lights=None))

    args = (V.clone().requires_grad_(True), col.clone().requires_grad_(True), Kt.clone().requires_grad_(True))
    assert torch.autograd.gradcheck(fn_vertex, args, eps=1e-6, atol=1e-5, rtol=1e-4)
    assert torch.autograd.gradcheck(fn_face, (V.clone().requires_grad_(True),), eps=1e-6, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("size", [(32, 32), (29, 37)])
def test_live_elements_are_exactly_those_above_the_cutoff(size):
    # The edge-line screen of pass 1 must never drop an element the exhaustive evaluation of every
    # (face, tile) pair's pixels keeps (coverage > cutoff), nor keep one it drops.
    meshes = two_meshes(torch.float32, degenerate=True)
    V = torch.cat([meshes[0][0], meshes[1][0]])[None]
    Fc = torch.cat([meshes[0][1], meshes[1][1] + len(meshes[0][0])])
    H, W = size
    st = SoftRasterSettings()
    margin = math.sqrt(st.sigma * math.log(1.0 / st.cutoff))
    p2 = project(V, K32.float()[None])[:, Fc]
    zf = V[..., 2][:, Fc]
    b, f, tx, ty = _pairs(p2, zf, H, W, margin, st.znear)
    pix, valid, inside, d2, _, _ = _pair_geometry(p2, zf, b, f, tx, ty, H, W)
    D_ = torch.sigmoid(torch.where(inside, d2, -d2) / st.sigma) * valid
    ref = {(int(fl), int(p)) for fl, p in zip((b * len(Fc) + f)[:, None].expand_as(pix)[D_ > st.cutoff], pix[D_ > st.cutoff])}
    F_ = len(Fc)
    fc = _soft_grad.face_constants(p2.reshape(-1, 6).T.contiguous(), zf.reshape(-1, 3).T.contiguous())
    for chunk in (len(b), 97):  # one chunk and many
        zmax = torch.full((H * W,), st.eps)
        got = set()
        for s in range(0, len(b), chunk):
            lv = _soft_grad.find_live(fc, (b * F_ + f)[s:s + chunk], tx[s:s + chunk], ty[s:s + chunk], F_, H, W,
                                      st.sigma, st.cutoff, margin, st.zfar, st.znear, zmax)
            got |= {(int(a), int(c)) for a, c in zip(lv.face, lv.pix)}
            assert torch.equal(lv.face, torch.sort(lv.face).values)
        assert got == ref and len(ref) > 200


def test_chunked_batched_render_matches_one_chunk():
    meshes = two_meshes(D)
    st = SoftRasterSettings(sigma=0.5, gamma=1e-3)
    one = render_and_grads(meshes, K32, (32, 32), st, LIGHTS, batch=3)
    many = render_and_grads(meshes, K32, (32, 32), replace(st, chunk_pairs=50), LIGHTS, batch=3)
    for a, b in zip(one[0] + tuple(one[1]), many[0] + tuple(many[1])):
        assert torch.allclose(a, b, rtol=1e-10, atol=1e-12)


def test_no_grad_and_empty_scenes():
    (V, F, C), _ = two_meshes(torch.float32)
    with torch.no_grad():
        a = soft_render([(V, F, C)], K32.float(), (24, 24))
    b = soft_render([(V, F, C)], K32.float(), (24, 24), SoftRasterSettings(analytic_backward=False))
    assert torch.equal(a.silhouette, b.silhouette.detach())
    # Behind the camera: nothing is drawn, the background shows, gradients are zero (not NaN).
    Vb = (V * torch.tensor([1.0, 1.0, -1.0])).requires_grad_(True)
    r = soft_render([(Vb, F, C)], K32.float(), (24, 24), background=(0.2, 0.3, 0.4))
    assert r.silhouette.abs().max() == 0 and torch.allclose(r.rgb[0, :, 5, 5], torch.tensor([0.2, 0.3, 0.4]))
    (r.silhouette.sum() + r.rgb.sum()).backward()
    assert Vb.grad is not None and Vb.grad.abs().max() == 0


def test_face_sums_segmented_and_fallback(monkeypatch):
    g = torch.Generator().manual_seed(4)
    face = torch.sort(torch.randint(0, 50, (400,), generator=g)).values
    face = face[(face != 7) & (face != 49)]  # empty segments, the last one included
    src = torch.randn(5, len(face), dtype=D, generator=g)
    ref = torch.zeros(5, 50, dtype=D).scatter_add_(1, face[None].expand(5, -1), src)
    assert torch.allclose(_soft_grad._face_sums(src, face, 50), ref, rtol=1e-12, atol=1e-12)
    assert _soft_grad._face_sums(src[:0], face, 50).shape == (0, 50)

    def broken(*a, **k):
        raise RuntimeError("no kernel")

    monkeypatch.setattr(torch, "segment_reduce", broken)
    assert torch.allclose(_soft_grad._face_sums(src, face, 50), ref, rtol=1e-12, atol=1e-12)
