"""hoikit.render.volume: NeuS / NeRF volume rendering of several fields, against analytic scenes."""

import math

import pytest
import torch

from hoikit.geometry import unproject
from hoikit.metrics.image import psnr
from hoikit.render.volume import (
    camera_rays, composite, density_alpha, neus_alpha, ray_aabb, render_density_fields, render_sdf_fields, sample_pdf,
)
from hoikit.render.volume import _union_samples

D = torch.float64
H = W = 24
K = torch.tensor([[45.0, 0.0, 11.5], [0.0, 45.0, 11.5], [0.0, 0.0, 1.0]], dtype=D)


class Sphere:
    """Analytic SDF sphere of one colour (a parameter-free field; radius may require grad)."""

    def __init__(self, c, r, col):
        self.c = torch.as_tensor(c, dtype=D)
        self.r = torch.as_tensor(r, dtype=D)
        self.col = torch.as_tensor(col, dtype=D)

    def __call__(self, x, d):
        return (x - self.c).norm(dim=-1) - self.r, self.col.expand(x.shape[0], 3)

    def box(self, margin=0.01):
        return torch.stack([self.c - self.r - margin, self.c + self.r + margin])


def sphere_hits(o, d, c, r):
    """Analytic first intersection distance and perpendicular distance of unit rays to a sphere."""
    oc = o - c
    b = (oc * d).sum(-1)
    perp = (oc - b[:, None] * d).norm(dim=-1)
    disc = b * b - (oc * oc).sum(-1) + r * r
    return -b - disc.clamp_min(0).sqrt(), perp


def rays(cam_to_world=None):
    return camera_rays(K, torch.eye(4, dtype=D) if cam_to_world is None else cam_to_world, H, W)


# ----------------------------------------------------------------------------- rays
def test_camera_rays_match_unprojection():
    g = torch.Generator().manual_seed(0)
    A = torch.linalg.qr(torch.randn(3, 3, dtype=D, generator=g))[0]
    A = A * torch.sign(torch.det(A))
    c2w = torch.eye(4, dtype=D)
    c2w[:3, :3], c2w[:3, 3] = A, torch.tensor([0.1, -0.2, 0.3], dtype=D)
    o, d = camera_rays(K, c2w, H, W)
    assert o.shape == d.shape == (H * W, 3)
    torch.testing.assert_close(d.norm(dim=-1), torch.ones(H * W, dtype=D))
    torch.testing.assert_close(o, c2w[:3, 3].expand(H * W, 3))
    v, u = torch.meshgrid(torch.arange(H, dtype=D), torch.arange(W, dtype=D), indexing="ij")
    uv = torch.stack([u, v], -1).reshape(1, -1, 2)
    pc = unproject(uv, torch.full((1, H * W), 0.7, dtype=D), K[None])[0]  # camera-frame points at z = 0.7
    pw = pc @ A.T + c2w[:3, 3]
    t = (pw - o).norm(dim=-1)
    torch.testing.assert_close(o + t[:, None] * d, pw)


def test_ray_aabb_matches_brute_force():
    g = torch.Generator().manual_seed(1)
    n = 300
    o = torch.randn(n, 3, dtype=D, generator=g) * 0.6
    o[:30] *= 0.1  # some rays start inside the box
    d = torch.rand(n, 3, dtype=D, generator=g) * 0.8 - 0.4 - o  # aimed near the box
    d[:20, 0] = 0.0  # axis-parallel rays
    d = d / d.norm(dim=-1, keepdim=True)
    box = torch.tensor([[-0.2, -0.1, -0.3], [0.25, 0.2, 0.1]], dtype=D)
    tn, tf, hit = ray_aabb(o, d, box)
    ts = torch.linspace(0, 3, 10001, dtype=D)
    p = o[:, None] + ts[None, :, None] * d[:, None]
    ins = ((p >= box[0]) & (p <= box[1])).all(-1)
    ref_hit = ins.any(-1)
    assert ref_hit.sum() > 50 and (~ref_hit).sum() > 50
    assert torch.equal(hit, ref_hit)
    first = torch.where(ins, ts, torch.inf).amin(-1)[hit]
    last = torch.where(ins, ts, -torch.inf).amax(-1)[hit]
    step = 3 / 10000
    assert (tn[hit] - first).abs().max() <= step + 1e-9
    assert (tf[hit] - last).abs().max() <= step + 1e-9


def test_union_samples_cover_union_evenly():
    a = torch.tensor([[0.1, 0.5], [0.2, 0.3], [0.4, 0.0]], dtype=D)
    b = torch.tensor([[0.3, 0.9], [0.6, 0.5], [0.8, 9.0]], dtype=D)
    valid = torch.tensor([[True, True], [True, True], [True, False]])
    t = _union_samples(a, b, valid, 6, None)
    # ray 0: [0.1, 0.3] u [0.5, 0.9] (length 0.6); ray 1: [0.2, 0.6]; ray 2: [0.4, 0.8] only
    torch.testing.assert_close(t[0], torch.tensor([0.15, 0.25, 0.55, 0.65, 0.75, 0.85], dtype=D))
    torch.testing.assert_close(t[1], torch.linspace(0.2 + 0.4 / 12, 0.6 - 0.4 / 12, 6, dtype=D))
    torch.testing.assert_close(t[2], torch.linspace(0.4 + 0.4 / 12, 0.8 - 0.4 / 12, 6, dtype=D))
    g = torch.Generator().manual_seed(0)
    tr = _union_samples(a, b, valid, 50, g)
    assert (tr[:, 1:] >= tr[:, :-1]).all()
    in0 = ((tr[0] >= 0.1) & (tr[0] <= 0.3)) | ((tr[0] >= 0.5) & (tr[0] <= 0.9))
    assert in0.all()


def test_sample_pdf_concentrates_on_weight():
    bins = torch.linspace(0, 1, 11, dtype=D)[None]
    w = torch.zeros(1, 10, dtype=D)
    w[0, 3] = 1.0
    s = sample_pdf(bins, w, 16)
    assert ((s >= 0.3) & (s <= 0.4)).float().mean() > 0.95


# ----------------------------------------------------------------------------- analytic renders
@pytest.mark.parametrize("skip", [False, True])
def test_sphere_mask_and_depth(skip):
    sph = Sphere([0.01, -0.02, 0.5], 0.1, [0.2, 0.6, 0.9])
    o, d = rays()
    out = render_sdf_fields(o, d, [sph], 3000.0, near=0.2, far=1.0, n_samples=32, n_importance=32,
                            bounds=[sph.box()] if skip else None)
    t_hit, perp = sphere_hits(o, d, sph.c, sph.r)
    px = 0.1 / 0.5 * 45  # sphere radius in pixels ~9
    inner = perp < sph.r * (1 - 2.0 / px)
    outer = perp > sph.r * (1 + 2.0 / px)
    assert inner.sum() > 100 and outer.sum() > 100
    assert out.opacity[inner].min() > 0.99
    assert out.opacity[outer].max() < 0.01
    assert (out.depth[inner] - t_hit[inner]).abs().max() < 3e-3
    torch.testing.assert_close(out.rgb[inner], sph.col.expand(int(inner.sum()), 3), atol=0.01, rtol=0)
    assert out.weights.shape == out.t.shape == (H * W, 63)
    torch.testing.assert_close(out.field_opacity[:, 0], out.opacity)


@pytest.mark.parametrize("front_first", [True, False])
def test_occlusion_order_of_two_fields(front_first):
    red = Sphere([0.0, 0.0, 0.45], 0.06, [1.0, 0.0, 0.0])
    blue = Sphere([0.03, 0.0, 0.65], 0.15, [0.0, 0.0, 1.0])
    o, d = rays()
    for hand, obj in ((red, blue), (blue, red)):  # the hand field in front, then behind
        fields = [hand, obj] if front_first else [obj, hand]
        out = render_sdf_fields(o, d, fields, 3000.0, near=0.2, far=1.2, n_samples=32, n_importance=32,
                                bounds=[f.box() for f in fields], background=torch.ones(3, dtype=D))
        c = (H // 2) * W + W // 2  # centre pixel sees both spheres; the red one is closer
        torch.testing.assert_close(out.rgb[c], red.col, atol=1e-3, rtol=0)
        i_red = fields.index(red)
        assert out.field_opacity[c, i_red] > 0.999 and out.field_opacity[c, 1 - i_red] < 1e-3
        th, _ = sphere_hits(o[c:c + 1], d[c:c + 1], red.c, red.r)
        assert abs(out.depth[c] - th[0]) < 3e-3
        # a pixel that only sees the big blue sphere
        e = (H // 2) * W + W // 2 + 7
        torch.testing.assert_close(out.rgb[e], blue.col, atol=1e-3, rtol=0)


def test_skipping_matches_dense_and_skips_empty_rays():
    a = Sphere([-0.02, 0.01, 0.45], 0.05, [0.9, 0.5, 0.4])
    b = Sphere([0.05, -0.03, 0.6], 0.08, [0.2, 0.7, 0.3])
    o, d = rays()
    bg = torch.tensor([0.1, 0.1, 0.1], dtype=D)
    kw = dict(near=0.2, far=1.2, background=bg)
    ref = render_sdf_fields(o, d, [a, b], 2000.0, n_samples=256, n_importance=256, up_steps=4, **kw)
    dense = render_sdf_fields(o, d, [a, b], 2000.0, n_samples=64, n_importance=64, **kw)
    skip = render_sdf_fields(o, d, [a, b], 2000.0, n_samples=64, n_importance=64, bounds=[a.box(), b.box()], **kw)
    img = lambda x: x.rgb.T.reshape(1, 3, H, W).clamp(0, 1)
    p_dense = psnr(img(dense), img(ref)).item()
    p_skip = psnr(img(skip), img(ref)).item()
    assert p_skip > 35.0 and p_skip >= p_dense - 0.1
    hit = torch.zeros(H * W, dtype=torch.bool)
    for s in (a, b):
        hit |= ray_aabb(o, d, s.box())[2]
    assert (~hit).sum() > 100
    assert (skip.opacity[~hit] == 0).all() and torch.equal(skip.rgb[~hit], bg.expand(int((~hit).sum()), 3))
    assert skip.num_evaluations < 0.5 * dense.num_evaluations
    miss = render_sdf_fields(o[~hit][:5], d[~hit][:5], [a, b], 2000.0, n_samples=64, n_importance=64,
                             bounds=[a.box(), b.box()], **kw)  # nothing to draw: no field is called
    assert miss.num_evaluations == 0 and miss.weights.shape == (5, 127) and torch.equal(miss.rgb, bg.expand(5, 3))


# ----------------------------------------------------------------------------- gradients
def test_neus_alpha_and_composite_gradcheck():
    g = torch.Generator().manual_seed(0)
    fp = (torch.rand(5, 7, 2, dtype=D, generator=g) - 0.3) * 0.02
    fn = fp - torch.rand(5, 7, 2, dtype=D, generator=g) * 0.01  # decreasing sdf: alpha in (0, 1)
    s = torch.tensor(300.0, dtype=D)
    torch.autograd.gradcheck(lambda a, b, s: neus_alpha(a, b, s), (fp.requires_grad_(), fn.requires_grad_(), s.requires_grad_()))
    alpha = neus_alpha(fp, fn, s).detach().clamp(0.05, 0.95).requires_grad_()
    rgb = torch.rand(5, 7, 2, 3, dtype=D, generator=g).requires_grad_()
    torch.autograd.gradcheck(lambda a, c: composite(a, c), (alpha, rgb))
    sig = torch.rand(4, 6, dtype=D, generator=g).requires_grad_()
    dl = torch.rand(4, 6, dtype=D, generator=g)
    torch.autograd.gradcheck(lambda x: density_alpha(x, x.flip(-1), dl), (sig,))


def test_neus_alpha_values():
    s = 100.0
    a = neus_alpha(torch.tensor([0.01, 0.0, 0.01]), torch.tensor([-0.01, 0.01, 0.01]), s)
    p = 1 / (1 + math.exp(-1.0))
    assert abs(a[0].item() - (p - (1 - p)) / (p + 1e-5)) < 1e-6
    assert a[1] == 0 and a[2] == 0  # increasing / constant sdf: no opacity


def test_render_gradcheck_with_fixed_samples():
    """With no up-sampling the samples do not depend on the field, so the whole render is a smooth
    function of the sphere's radius and of s: float64 gradcheck end to end."""
    o, d = rays()
    sel = torch.tensor([12 * W + 12, 12 * W + 18, 12 * W + 20, 5 * W + 12])
    o, d = o[sel], d[sel]

    def f(r, s):
        sph = Sphere([0.0, 0.0, 0.5], 0.0, [0.3, 0.6, 0.9])
        sph.r = r
        out = render_sdf_fields(o, d, [sph], s, near=0.3, far=0.7, n_samples=48, n_importance=0)
        return out.rgb, out.opacity, out.depth

    r = torch.tensor(0.1, dtype=D, requires_grad=True)
    s = torch.tensor(60.0, dtype=D, requires_grad=True)
    torch.autograd.gradcheck(f, (r, s))
    # a larger sphere covers more of an edge pixel and comes closer
    op = f(r, s)[1]
    (gr,) = torch.autograd.grad(op[1] + op[2], r)
    assert gr > 0
    (gd,) = torch.autograd.grad(f(r, s)[2][0], r)
    assert gd < 0


# ----------------------------------------------------------------------------- density
def test_density_box_opacity_is_beer_lambert():
    box = torch.tensor([[-0.05, -0.05, 0.45], [0.05, 0.05, 0.55]], dtype=D)
    sigma = 20.0

    def field(x, d):
        ins = ((x >= box[0]) & (x <= box[1])).all(-1)
        return ins.to(D) * sigma, torch.full((x.shape[0], 3), 0.5, dtype=D)

    o, d = rays()
    out = render_density_fields(o, d, [field], near=0.3, far=0.7, n_samples=400, n_importance=0, bounds=[box])
    tn, tf, hit = ray_aabb(o, d, box)
    expect = torch.where(hit, 1 - torch.exp(-sigma * (tf - tn)), torch.zeros_like(tn))
    assert (out.opacity - expect).abs().max() < 0.02
    torch.testing.assert_close(out.rgb[hit], 0.5 * expect[hit, None].expand(-1, 3), atol=0.02, rtol=0)


def test_bad_inputs_raise():
    o, d = rays()
    sph = Sphere([0, 0, 0.5], 0.1, [1, 0, 0])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        render_sdf_fields(o[:, :2], d, [sph], 100.0, near=0.2, far=1.0)
    with pytest.raises(ValueError, match="one \\(2, 3\\) box"):
        render_sdf_fields(o, d, [sph], 100.0, near=0.2, far=1.0, bounds=[None, None])
    with pytest.raises(ValueError, match="aabb"):
        ray_aabb(o, d, torch.zeros(3))
    with pytest.raises(ValueError, match="cam_to_world"):
        camera_rays(K, torch.eye(3, dtype=D), 4, 4)


def test_density_slab_in_front_of_an_sdf_sphere_blends_by_its_opacity():
    """A semi-transparent density box in front of an opaque SDF sphere: c = a c_box + (1 - a) c_sphere
    with a = 1 - exp(-sigma L) (both kinds in one render)."""
    box = torch.tensor([[-0.05, -0.05, 0.30], [0.05, 0.05, 0.32]], dtype=D)
    sigma, c_box = 40.0, torch.tensor([0.0, 1.0, 0.0], dtype=D)

    def slab(x, d):
        ins = ((x >= box[0]) & (x <= box[1])).all(-1)
        return ins.to(D) * sigma, c_box.expand(x.shape[0], 3)

    sph = Sphere([0.0, 0.0, 0.5], 0.08, [1.0, 0.0, 0.0])
    o, d = rays()
    c = (H // 2) * W + W // 2
    out = render_sdf_fields(o[c:c + 1], d[c:c + 1], [slab, sph], [0.0, 3000.0], near=0.2, far=0.8, n_samples=256,
                            n_importance=32, bounds=[box, sph.box()], kinds=["density", "sdf"])
    a = 1 - math.exp(-sigma * 0.02)
    torch.testing.assert_close(out.rgb[0], a * c_box + (1 - a) * sph.col, atol=0.01, rtol=0)
    torch.testing.assert_close(out.field_opacity[0], torch.tensor([a, 1 - a], dtype=D), atol=0.01, rtol=0)
    with pytest.raises(ValueError, match="kinds"):
        render_sdf_fields(o, d, [sph], 100.0, near=0.2, far=1.0, kinds=["nerf"])
