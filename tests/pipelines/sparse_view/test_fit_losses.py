"""Losses of the online fitting of Qu et al. (ICCV 2023): analytic values, zeros, gradient directions."""

import math

import pytest
import torch

from hoikit.hand.kinematics import BONE_PARENT_JOINT
from hoikit.pipelines.sparse_view.fit_losses import (
    BONES, contact_loss, interaction_loss, penetration_loss, pose_loss, render_loss, sample_near_surfaces,
    smoothness_loss, stable_contact_loss,
)


def sphere_sdf(x, c, r):
    return (x - c).norm(dim=-1) - r


# ----------------------------------------------------------------------------- render
def test_render_loss_values():
    pred = torch.tensor([[0.2, 0.4, 0.6], [1.0, 0.0, 0.5]])
    obs = torch.tensor([[0.1, 0.4, 0.9], [0.5, 0.5, 0.5]])
    o = torch.tensor([0.8, 0.3])
    m = torch.tensor([1.0, 0.0])
    out = render_loss(pred, o, obs, m, w_color=2.0, w_mask=0.5)
    color = (0.1 + 0.0 + 0.3 + 0.5 + 0.5 + 0.0) / 6
    bce = -(math.log(0.8) + math.log(0.7)) / 2
    assert out.color.item() == pytest.approx(color, rel=1e-6)
    assert out.mask.item() == pytest.approx(bce, rel=1e-6)
    assert out.total.item() == pytest.approx(2 * color + 0.5 * bce, rel=1e-6)
    l1 = render_loss(pred, o, obs, m, mask_loss="l1")
    assert l1.mask.item() == pytest.approx((0.2 + 0.3) / 2, rel=1e-6)


def test_render_loss_zero_at_match_and_gradient_direction():
    rgb = torch.rand(6, 3)
    m = torch.tensor([1.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    out = render_loss(rgb, m.clone(), rgb.clone(), m, mask_loss="l1")
    assert out.total.item() == 0.0
    o = torch.full((6,), 0.5, requires_grad=True)
    render_loss(rgb, o, rgb, m).total.backward()
    # more opacity where the mask is on, less where it is off
    assert (o.grad[m == 1] < 0).all() and (o.grad[m == 0] > 0).all()


def test_render_loss_field_masks_and_weights():
    rgb = torch.rand(4, 3)
    o = torch.tensor([0.9, 0.9, 0.1, 0.1])
    m = torch.tensor([1.0, 1.0, 0.0, 0.0])
    fo = torch.tensor([[0.9, 0.0], [0.0, 0.9], [0.05, 0.05], [0.1, 0.0]])
    fm = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    plain = render_loss(rgb, o, rgb, m, mask_loss="l1").mask
    per = render_loss(rgb, o, rgb, m, mask_loss="l1", pred_field_opacity=fo, obs_field_masks=fm).mask
    f0 = (0.1 + 0.0 + 0.05 + 0.1) / 4
    f1 = (0.0 + 0.1 + 0.05 + 0.0) / 4
    assert per.item() == pytest.approx((plain.item() + f0 + f1) / 3, rel=1e-6)
    w = torch.tensor([1.0, 0.0, 0.0, 0.0])
    obs = rgb.clone()
    obs[1] += 0.3  # only a zero-weight ray differs
    assert render_loss(rgb, o, obs, m, color_weight=w).color.item() == pytest.approx(0.0, abs=1e-7)
    with pytest.raises(ValueError, match="pred_rgb"):
        render_loss(rgb[:, :2], o, rgb, m)
    with pytest.raises(ValueError, match="together"):
        render_loss(rgb, o, rgb, m, pred_field_opacity=fo)


# ----------------------------------------------------------------------------- pose
def test_pose_loss_value_zero_and_gradient():
    J0 = torch.randn(21, 3) * 0.05
    V0 = torch.randn(50, 3) * 0.05
    assert pose_loss(J0, J0, V0, V0).item() == 0.0
    off = torch.tensor([0.01, 0.0, 0.0])
    J = (J0 + off).requires_grad_(True)
    V = V0 + 2 * off
    val = pose_loss(J, J0, V, V0, w_hand=3.0, w_object=0.5)
    assert val.item() == pytest.approx(3.0 * 1e-4 + 0.5 * 4e-4, rel=1e-5)
    val.backward()
    assert (J.grad[:, 0] > 0).all() and torch.allclose(J.grad[:, 1:], torch.zeros(21, 2))  # descent moves J back
    with pytest.raises(ValueError, match="21, 3"):
        pose_loss(J0[:20], J0[:20])


# ----------------------------------------------------------------------------- interaction
def test_contact_loss_gap_between_spheres():
    # two spheres of radius 1 cm whose surfaces are g apart along x; points on the gap's segment
    g = 0.003
    ch = torch.tensor([0.0, 0.0, 0.0], requires_grad=True)
    co = torch.tensor([0.02 + g, 0.0, 0.0])
    x = torch.stack([torch.linspace(0.01, 0.01 + g, 7), torch.zeros(7), torch.zeros(7)], -1)
    loss = contact_loss(sphere_sdf(x, ch, 0.01), sphere_sdf(x, co, 0.01), threshold=0.005)
    assert loss.item() == pytest.approx(g, rel=1e-4)  # |sdf_h| + |sdf_o| = gap on the segment
    loss.backward()
    assert ch.grad[0] < 0  # descent moves the hand sphere towards the object
    touching = contact_loss(sphere_sdf(x[:1], torch.zeros(3), 0.01), sphere_sdf(x[:1], torch.tensor([0.02, 0.0, 0.0]), 0.01))
    assert touching.item() == pytest.approx(0.0, abs=1e-7)
    far = contact_loss(torch.tensor([0.05]), torch.tensor([0.04]), threshold=0.005)
    assert far.item() == 0.0


def test_penetration_loss_values_and_direction():
    sh = torch.tensor([-0.01, 0.02, -0.003, -0.001])
    so = torch.tensor([-0.002, -0.01, -0.004, 0.0])
    assert penetration_loss(sh, so).item() == pytest.approx((0.002 + 0.003) / 4, rel=1e-6)
    # overlapping spheres: descent separates them; disjoint spheres cost nothing
    ch = torch.tensor([0.0, 0.0, 0.0], requires_grad=True)
    co = torch.tensor([0.015, 0.0, 0.0])
    x = torch.rand(4000, 3, generator=torch.Generator().manual_seed(0)) * 0.04 - 0.01
    loss = penetration_loss(sphere_sdf(x, ch, 0.01), sphere_sdf(x, co, 0.01))
    assert loss.item() > 0
    loss.backward()
    assert ch.grad[0] > 0
    apart = penetration_loss(sphere_sdf(x, torch.zeros(3), 0.01), sphere_sdf(x, torch.tensor([0.021, 0.0, 0.0]), 0.01))
    assert apart.item() == 0.0
    both = interaction_loss(sh, so, w_contact=0.0, w_penetration=2.0)
    assert both.item() == pytest.approx(2 * (0.005 / 4), rel=1e-6)


def test_sample_near_surfaces():
    J = torch.randn(21, 3) * 0.03
    P = torch.randn(100, 3) * 0.02 + 0.2
    a = sample_near_surfaces(J, P, 101, sigma=0.0, generator=torch.Generator().manual_seed(3))
    b = sample_near_surfaces(J, P, 101, sigma=0.0, generator=torch.Generator().manual_seed(3))
    assert a.shape == (101, 3) and torch.equal(a, b)
    # with sigma 0 the hand half lies on bones, the object half on the given points
    segs_a = J[[p for p, _ in BONES]]
    segs_b = J[[c for _, c in BONES]]
    ab = segs_b - segs_a
    h = (((a[:50, None] - segs_a) * ab).sum(-1) / (ab * ab).sum(-1)).clamp(0, 1)
    d = (a[:50, None] - segs_a - h[..., None] * ab).norm(dim=-1).amin(1)
    assert d.max() < 1e-6
    assert (a[50:, None] - P).norm(dim=-1).amin(1).max() < 1e-6
    assert BONES == tuple((p, c + 1) for c, p in enumerate(BONE_PARENT_JOINT))


# ----------------------------------------------------------------------------- video
def test_smoothness_loss():
    t = torch.arange(5, dtype=torch.float64)[:, None, None]
    v = torch.tensor([0.01, -0.02, 0.0], dtype=torch.float64)
    J = (torch.randn(21, 3, dtype=torch.float64) + t * v)
    assert smoothness_loss(J, order=2).item() == pytest.approx(0.0, abs=1e-20)
    assert smoothness_loss(J, order=1).item() == pytest.approx(float((v * v).sum()), rel=1e-9)
    V = torch.zeros(5, 10, 3, dtype=torch.float64)
    V[2, :, 0] += 0.01  # a jolt in the middle frame
    assert smoothness_loss(torch.zeros(5, 21, 3, dtype=torch.float64), V, order=1, w_object=2.0).item() == pytest.approx(
        2.0 * 2 * 1e-4 / 4, rel=1e-9)
    Jg = J.clone().requires_grad_(True)
    Jn = torch.cat([Jg[:2], Jg[2:3] + 0.01, Jg[3:]])
    smoothness_loss(Jn, order=2).backward()
    assert (Jg.grad[2] > 0).all()  # the outlier frame sits at +0.01: descent pulls it back
    with pytest.raises(ValueError, match="at least 3"):
        smoothness_loss(J[:2], order=2)


def test_stable_contact_loss():
    s = torch.tensor([[0.0, 0.05, 0.001], [0.0, 0.05, 0.001]])
    assert stable_contact_loss(s).item() == 0.0
    # vertex 0 was in contact and lifts off by 4 mm; vertex 1 stays far away (weight ~0)
    s2 = torch.tensor([[0.0, 0.05], [0.004, 0.06]], requires_grad=True)
    val = stable_contact_loss(s2, tau=0.005)
    w1 = math.exp(-(0.05 / 0.005) ** 2)
    assert val.item() == pytest.approx((1.0 * 0.004 + w1 * 0.01) / (1.0 + w1), rel=1e-6)
    val.backward()
    assert s2.grad[1, 0] > 0 and s2.grad[0, 0] < 0  # pulls the distances together
    assert stable_contact_loss(torch.full((3, 4), 1.0)).item() == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="T >= 2"):
        stable_contact_loss(torch.zeros(1, 4))
