from types import SimpleNamespace

import pytest
import torch
from torch.nn import functional as F

from hoikit.geometry.camera import project
from hoikit.pipelines.rgbd_recon import (
    LOSS_WEIGHTS, RGBDBatch, RGBDReconConfig, RGBDReconNet, clamped_sdf_l1, contact_loss, dense_losses,
    edge_length_loss, interpenetration, masked_mean, normal_loss, sparse_losses, surface_losses, total_loss, vertex_l1,
)
from hoikit.pipelines.rgbd_recon.graphs import hand_hierarchy, object_hierarchy


def test_clamped_sdf_l1_eq12():
    pred = torch.tensor([[0.005, 0.03, -0.02, 0.002]])
    gt = torch.tensor([[0.0, 0.01, -0.05, -0.004]])
    # |0.005 - 0| + |0.01 - 0.01| + |-0.01 + 0.01| + |0.002 + 0.004|, over 4 points
    torch.testing.assert_close(clamped_sdf_l1(pred, gt, 0.01), torch.tensor([0.011 / 4]))
    torch.testing.assert_close(clamped_sdf_l1(gt, gt, 0.01), torch.zeros(1))
    # gradients: the clamp's inside the band and where the prediction sits at the target's bound;
    # straight through where it sits at the other bound (a plain clamp would leave it stuck there)
    p = torch.tensor([[0.005, 0.03, 0.03, -0.02]], requires_grad=True)
    g = torch.tensor([[0.0, 0.02, -0.005, 0.01]])
    loss = clamped_sdf_l1(p, g, 0.01)
    torch.testing.assert_close(loss, torch.tensor([(0.005 + 0.0 + 0.015 + 0.02) / 4]))
    loss.sum().backward()
    torch.testing.assert_close(p.grad, torch.tensor([[0.25, 0.0, 0.25, -0.25]]))


def test_interpenetration_and_contact_eq12():
    fh = torch.tensor([[-1.0, -1.0, 1.0, 0.1, 0.3, -0.2]])
    fo = torch.tensor([[-2.0, 2.0, 1.0, 0.2, 0.3, 0.1]])
    torch.testing.assert_close(interpenetration(fh, fo), torch.tensor([3.0 / 6]))  # only the point inside both
    # |f_h| + |f_o| < 0.5: points 4 (0.3) and 6 (0.3); point 5 (0.6) is not a contact point
    torch.testing.assert_close(contact_loss(fh, fo, 0.5), torch.tensor([0.6 / 6]))
    fh.requires_grad_(True)
    interpenetration(fh, fo).sum().backward()
    torch.testing.assert_close(fh.grad, torch.tensor([[-1 / 6, 0, 0, 0, 0, 0]]))  # pushes the point out


def test_mesh_terms_analytic():
    tri = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    faces = torch.tensor([[0, 1, 2]])
    edges = torch.tensor([[0, 1], [1, 2], [0, 2]])
    assert float(normal_loss(tri, tri, faces)) == pytest.approx(0.0, abs=1e-7)
    # rotate the prediction 90 degrees about x: edge directions (1,0,0), (-1,0,1)/sqrt2, (0,0,-1) against n = z
    rot = tri[..., [0, 2, 1]] * torch.tensor([1.0, -1.0, 1.0])
    expect = (0 + 2 ** -0.5 + 1) / 3
    assert float(normal_loss(rot, tri, faces)) == pytest.approx(expect, rel=1e-6)
    mean_len = (1 + 2 ** 0.5 + 1) / 3
    assert float(edge_length_loss(2 * tri, tri, edges)) == pytest.approx(mean_len, rel=1e-6)
    assert float(edge_length_loss(tri + 5.0, tri, edges)) == pytest.approx(0.0, abs=1e-6)  # translation-free
    assert float(vertex_l1(tri + torch.tensor([0.1, -0.2, 0.0]), tri)) == pytest.approx(0.3)
    torch.testing.assert_close(masked_mean(torch.tensor([1.0, 3.0, 5.0]), torch.tensor([True, False, True])), torch.tensor(3.0))
    assert float(masked_mean(torch.tensor([1.0]), torch.tensor([False]))) == 0.0


def _gt_batch(B=2, S=64):
    torch.manual_seed(0)
    K = torch.tensor([[90.0, 0, 31.5], [0, 90.0, 31.5], [0, 0, 1]]).expand(B, 3, 3).clone()
    hh, oh = hand_hierarchy(), object_hierarchy()
    hand = hh.template[-1][None] + torch.tensor([0.0, 0.0, 0.5]) + 0.01 * torch.randn(B, 1, 3)
    obj = oh.template[-1][None] * 0.8 + torch.tensor([0.05, 0.0, 0.5])
    j3 = torch.randn(B, 21, 3) * 0.03 + torch.tensor([0.0, 0.0, 0.5])
    c3 = torch.randn(B, 8, 3) * 0.03 + torch.tensor([0.05, 0.0, 0.5])
    t = lambda *s: torch.ones(*s, dtype=torch.bool)  # noqa: E731
    vis = t(B, 21)
    vis[:, :4] = False
    return RGBDBatch(rgb=torch.rand(B, 3, S, S), depth=torch.rand(B, 1, S, S), K=K, joints_2d=project(j3, K), joints_3d=j3,
                     joint_visible=vis, has_visibility=t(B), corners_3d=c3, hand_vertices=hand.expand(B, -1, -1).clone(),
                     has_hand_mesh=t(B), object_vertices=obj.expand(B, -1, -1).clone(), has_object_mesh=t(B),
                     sdf_points=None, sdf_hand=None, sdf_object=None, has_sdf=torch.zeros(B, dtype=torch.bool)), (hh, oh)


def _perfect_output(b, hier):
    uv = torch.cat([b.joints_2d, project(b.corners_3d, b.K)], 1)
    hh, oh = hier
    return SimpleNamespace(uv=uv, uv_coarse=uv.clone(), xyz=b.nodes_3d, xyz_coarse=b.nodes_3d.clone(),
                           occlusion_logits=None,
                           hand_stages=[hh.downsample(b.hand_vertices, lvl) for lvl in range(3)],
                           object_stages=[oh.downsample(b.object_vertices, lvl) for lvl in range(3)])


def test_sparse_and_dense_losses_vanish_at_ground_truth_and_have_units():
    b, hier = _gt_batch()
    out = _perfect_output(b, hier)
    cfg = RGBDReconConfig(occlusion_label="any")  # the data's visibility; "object" below
    terms = {**sparse_losses(out, b, cfg), **dense_losses(out, b, hier, hier[0].faces[-1], hier[1].faces[-1])}
    assert set(terms) == {"pose2d", "pose2d_coarse", "pose3d", "pose3d_coarse", "vertex", "vertex_coarse", "normal", "edge"}
    for k, v in terms.items():
        assert float(v) == pytest.approx(0.0, abs=1e-5), k
    # 1 cm along x on every node: L1 = 1 cm; 0.64 px (1 % of a 64-pixel crop) along u: 1 %
    out.xyz = b.nodes_3d + torch.tensor([0.01, 0.0, 0.0])
    out.uv = out.uv + torch.tensor([0.0, 0.64])
    out.hand_stages[-1] = out.hand_stages[-1] + torch.tensor([0.0, 0.0, -0.02])
    t = {**sparse_losses(out, b, cfg), **dense_losses(out, b, hier, hier[0].faces[-1], hier[1].faces[-1])}
    assert float(t["pose3d"]) == pytest.approx(1.0, rel=1e-4) and float(t["pose2d"]) == pytest.approx(1.0, rel=1e-4)
    assert float(t["vertex"]) == pytest.approx(2.0, rel=1e-4)  # 2 cm on the hand, 0 on the object
    assert float(t["edge"]) == pytest.approx(0.0, abs=1e-4) and float(t["normal"]) == pytest.approx(0.0, abs=1e-5)
    # the occlusion term: BCE against "not visible"
    out.occlusion_logits = torch.where(b.joint_visible, -50.0, 50.0)
    assert float(sparse_losses(out, b, cfg)["occlusion"]) == pytest.approx(0.0, abs=1e-6)
    out.occlusion_logits = torch.zeros(2, 21)
    assert float(sparse_losses(out, b, cfg)["occlusion"]) == pytest.approx(0.6931, abs=1e-4)
    # the per-pixel mask: its map is read at the labelled joints (a map linear in u is read exactly)
    S = cfg.image_size
    cu = torch.arange(S // 4) * 4 + 1.5  # feature cell centres, image pixels
    a, u0 = 0.2, S / 2
    out.occlusion_map = (a * (cu - u0)).expand(2, 1, S // 4, S // 4).clone()
    out.occlusion_logits = None
    u = b.joints_2d[..., 0]
    assert float(u.min()) > 1.5 and float(u.max()) < float(cu[-1])  # inside the cell centres
    ref = F.binary_cross_entropy_with_logits(a * (u - u0), (~b.joint_visible).float(), reduction="none").mean(-1).mean()
    assert float(sparse_losses(out, b, cfg)["occlusion"]) == pytest.approx(float(ref), rel=1e-5)
    out.occlusion_map = None
    # occlusion_label="object": the target is the object-occluded joints, on samples that have them
    cfg_o = RGBDReconConfig(occlusion_label="object")
    b.joint_visible = (torch.arange(21) < 5) | (torch.arange(21) > 15)
    b.joint_visible = b.joint_visible.expand(2, 21).clone()
    b.joint_obj_occluded = ~b.joint_visible & (torch.arange(21) < 10)
    b.has_object_occlusion = torch.tensor([True, False])
    out.occlusion_logits = torch.where(b.joint_obj_occluded, 50.0, -50.0)
    assert float(sparse_losses(out, b, cfg_o)["occlusion"]) == pytest.approx(0.0, abs=1e-6)
    assert float(sparse_losses(out, b, cfg)["occlusion"]) > 1.0  # the "any" target differs
    out.occlusion_logits[1] = 50.0  # the unlabelled sample does not count
    assert float(sparse_losses(out, b, cfg_o)["occlusion"]) == pytest.approx(0.0, abs=1e-6)
    # samples without a mesh label do not count
    b.has_hand_mesh[:] = False
    b.has_object_mesh[:] = False
    assert float(dense_losses(out, b, hier, hier[0].faces[-1], hier[1].faces[-1])["vertex"]) == 0.0


def test_surface_losses_and_frozen_decoders():
    cfg = RGBDReconConfig()
    net = RGBDReconNet(cfg)
    b, _ = _gt_batch()
    out = net(b.rgb, b.depth + 0.3, b.K)
    pts = torch.randn(2, 30, 3) * 0.05 + torch.tensor([0.0, 0.0, 0.5])
    f = net.sdf(pts, out)
    b.sdf_points, b.has_sdf = pts, torch.tensor([True, False])
    b.sdf_hand, b.sdf_object = f.hand.detach() + 0.001, f.object.detach()
    t = surface_losses(net, out, b, cfg)
    assert set(t) == {"sdf", "penetration", "contact", "mesh_penetration"}
    # predictions 1 mm from the targets (inside the clamp) on the one labelled sample: 0.1 cm
    expect = float((f.hand[0].detach().clamp(-0.01, 0.01) * 100 - (f.hand[0].detach() + 0.001).clamp(-0.01, 0.01) * 100).abs().mean())
    assert float(t["sdf"].detach()) == pytest.approx(expect, rel=1e-4) and expect == pytest.approx(0.1, abs=0.05)
    # frozen decoding: gradients reach the query points, not the decoders
    net.zero_grad()
    v = out.hand_vertices.detach().requires_grad_(True)
    net.sdf(v, out, frozen=True).object.sum().backward(retain_graph=True)
    assert v.grad.abs().sum() > 0 and all(p.grad is None for p in net.scm.parameters())
    net.sdf(v, out).object.sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.scm.parameters())


def test_one_decoder_is_the_same_to_the_bit_as_both():
    """``which="hand"|"object"`` runs one decoder; its values and the gradients they send are
    those of the full call, exactly, so the training losses are unchanged by it."""
    torch.manual_seed(0)
    net = RGBDReconNet(RGBDReconConfig())
    b, _ = _gt_batch()
    out = net(b.rgb, b.depth + 0.3, b.K)
    for which, pts in (("object", out.hand_vertices), ("hand", out.object_vertices)):
        for frozen in (True, False):
            grads = []
            for w in ("both", which):
                net.zero_grad()
                v = pts.detach().requires_grad_(True)
                f = net.sdf(v, out, frozen=frozen, which=w)
                val = getattr(f, which)
                assert (f.hand is None) == (w == "object") and (f.object is None) == (w == "hand")
                val.pow(2).sum().backward(retain_graph=True)
                grads.append((val.detach(), v.grad.clone(), [None if p.grad is None else p.grad.clone() for p in net.parameters()]))
            (va, ga, pa), (vb, gb, pb) = grads
            assert torch.equal(va, vb) and torch.equal(ga, gb) and ga.abs().sum() > 0
            assert all((x is None and y is None) or torch.equal(x, y) for x, y in zip(pa, pb))
            assert any(x is not None for x in pa)  # the feature maps (and, unfrozen, the decoder) get gradients
    with pytest.raises(ValueError, match="which must be 'both', 'hand' or 'object'"):
        net.sdf(out.hand_vertices, out, which="left")


def test_total_loss_weights():
    cfg = RGBDReconConfig(w_3d=2.0, w_vertex=0.5)
    L = total_loss({"pose3d": torch.tensor(3.0), "vertex": torch.tensor(4.0), "sdf": torch.tensor(1.0)}, cfg)
    assert float(L.total) == pytest.approx(2 * 3 + 0.5 * 4 + 1)
    with pytest.raises(ValueError, match="unknown loss terms"):
        total_loss({"chamfer": torch.tensor(1.0)}, cfg)
    assert all(hasattr(cfg, w) for w in LOSS_WEIGHTS.values())
