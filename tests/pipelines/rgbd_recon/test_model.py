import math

import pytest
import torch

from hoikit.geometry import axis_angle_to_matrix
from hoikit.hand import HandModel
from hoikit.pipelines.rgbd_recon import (
    PRESETS, NUM_NODES, RGBDReconConfig, RGBDReconNet, box_trilinear, count_macs, count_parameters,
    hand_point_features, soft_argmax, normalize_depth, occlusion_weight, pixel_occlusion_weight, reference_depth,
    sample_at, sparse_edges,
)

S = 64


def _inputs(B=2, S=S, z=0.5):
    torch.manual_seed(3)
    K = torch.tensor([[100.0, 0, (S - 1) / 2], [0, 100.0, (S - 1) / 2], [0, 0, 1]]).expand(B, 3, 3).clone()
    depth = z + 0.05 * torch.rand(B, 1, S, S)
    depth[:, :, :4] = 0.0  # a few missing measurements
    return torch.rand(B, 3, S, S), depth, K


@pytest.mark.parametrize("mode", ["rgb", "depth", "rgbd", "rgbd_aff"])
def test_every_input_mode_shapes(mode):
    net = RGBDReconNet(RGBDReconConfig(input_mode=mode))
    rgb, depth, K = _inputs()
    out = net(rgb if mode != "depth" else None, depth if mode != "rgb" else None, K)
    assert out.uv.shape == out.uv_coarse.shape == (2, NUM_NODES, 2) and out.xyz.shape == (2, 29, 3)
    assert out.joints.shape == (2, 21, 3) and out.corners.shape == (2, 8, 3)
    assert [t.shape[1] for t in out.hand_stages] == [56, 222, 778]
    assert [t.shape[1] for t in out.object_stages] == [56, 223, 1000]
    assert (out.occlusion_logits is not None) == (mode == "rgbd_aff") == (out.rgb_weight is not None)
    assert net.hand_faces.shape == (1552, 3) and int(net.object_faces.max()) == 999
    sd = net.sdf(torch.randn(2, 7, 3) * 0.05 + out.hand_center[:, None], out)
    assert sd.hand.shape == sd.object.shape == (2, 7) and torch.isfinite(sd.hand).all()
    assert torch.isfinite(out.hand_vertices).all() and torch.isfinite(out.object_vertices).all()


def test_module_switches_and_errors():
    rgb, depth, K = _inputs()
    plain = RGBDReconNet(RGBDReconConfig(use_pom=False, use_mam=False, use_scm=False))
    out = plain(rgb, depth, K)
    torch.testing.assert_close(out.uv, out.uv_coarse)  # no POM: the coarse 2D is final
    assert plain.sparse.gcn is None and all(st.mam is None for st in plain.mesh.stages) and plain.scm is None
    with pytest.raises(ValueError, match="no SDF decoders"):
        plain.sdf(torch.zeros(2, 3, 3), out)
    net = RGBDReconNet(RGBDReconConfig())
    with pytest.raises(ValueError, match=r"rgb must be \(B, 3, 64, 64\)"):
        net(rgb[:, :, :32], depth, K)
    with pytest.raises(ValueError, match="depth must be"):
        net(rgb, None, K)
    with pytest.raises(ValueError, match=r"K must be \(B=2, 3, 3\)"):
        net(rgb, depth, K[:1])
    with pytest.raises(ValueError, match="no valid"):
        net(rgb, torch.zeros_like(depth), K)
    with pytest.raises(ValueError, match="points must be"):
        net.sdf(torch.zeros(2, 3, 2), net(rgb, depth, K))
    with pytest.raises(ValueError, match="multiple of 4 \\* 2 \\*\\* hg_depth = 16"):
        RGBDReconConfig(image_size=72)
    with pytest.raises(ValueError, match="input_mode"):
        RGBDReconConfig(input_mode="rgbdd")
    with pytest.raises(ValueError, match="occlusion_mask"):
        RGBDReconConfig(occlusion_mask="joint")


def test_occlusion_weight_eq3():
    """-> 1 with at most five occluded joints, -> 0 with more; the formula itself."""
    p = torch.zeros(6, 21)
    for i, n in enumerate((0, 3, 5, 6, 10, 21)):
        p[i, :n] = 1.0
    w = occlusion_weight(p, 5.5, 3.0)
    torch.testing.assert_close(w, 1 - torch.sigmoid(3.0 * (torch.tensor([0, 3, 5, 6, 10, 21.0]) - 5.5)))
    assert w[0] > 0.9999 and w[1] > 0.999 and w[2] > 0.8 and w[3] < 0.2 and w[4] < 1e-5 and w[5] < 1e-19
    assert (w[1:] < w[:-1]).all()
    with pytest.raises(ValueError, match=r"\(B, J\)"):
        occlusion_weight(torch.zeros(21))


def test_soft_mask_switches_the_rgb_stream_off():
    """With every joint predicted occluded the fused features no longer depend on the RGB image;
    with none occluded they do."""
    net = RGBDReconNet(RGBDReconConfig()).eval()
    rgb, depth, K = _inputs()
    for bias, depends in ((30.0, False), (-30.0, True)):
        with torch.no_grad():
            net.fusion.occlusion[-1].bias.fill_(bias)
            a = net.fusion(rgb, depth, K)
            b = net.fusion(torch.rand_like(rgb), depth, K)
        assert torch.allclose(a.rgb_weight, torch.full((2,), 0.0 if bias > 0 else 1.0), atol=1e-6)
        assert (not torch.allclose(a.fused, b.fused)) == depends


@pytest.mark.parametrize("mask_grad", [False, True])
def test_occlusion_predictor_learns_from_its_labels_only_unless_asked(mask_grad):
    """occlusion_mask_grad=False: a loss on the fused features sends no gradient into the occlusion
    predictor (the soft mask uses a detached estimate), while its own logits still carry one."""
    net = RGBDReconNet(RGBDReconConfig(occlusion_mask_grad=mask_grad))
    rgb, depth, K = _inputs()
    out = net.fusion(rgb, depth, K)
    head = list(net.fusion.occlusion.parameters())
    g = torch.autograd.grad(out.fused.square().sum(), head, allow_unused=True, retain_graph=True)
    moved = any(x is not None and x.abs().sum() > 0 for x in g)
    assert moved == mask_grad
    g2 = torch.autograd.grad(out.occlusion_logits.sum(), head, allow_unused=True)
    assert all(x is not None for x in g2) and g2[-1].abs().sum() > 0  # the BCE still trains it


def test_pixel_mask_shapes_and_formula():
    """occlusion_mask="pixel": a logit per feature pixel, weights 1 - sigmoid, the image mean as
    rgb_weight, and per-joint logits read at the predicted 2D joints."""
    net = RGBDReconNet(RGBDReconConfig(occlusion_mask="pixel"))
    rgb, depth, K = _inputs()
    f = net.fusion(rgb, depth, K)
    assert f.occlusion_logits is None and f.occlusion_map.shape == (2, 1, S // 4, S // 4)
    torch.testing.assert_close(f.rgb_weight_map, 1 - torch.sigmoid(f.occlusion_map))
    torch.testing.assert_close(f.rgb_weight, f.rgb_weight_map.mean((1, 2, 3)))
    assert 0.85 < float(f.rgb_weight.detach().mean()) < 0.91  # initialised near 0.88, as the per-image head
    out = net(rgb, depth, K)
    assert out.occlusion_map.shape == (2, 1, S // 4, S // 4) and out.occlusion_logits.shape == (2, 21)
    torch.testing.assert_close(out.occlusion_logits, sample_at(out.occlusion_map, out.uv[:, :21], 4)[..., 0])
    # the logits read at the predicted joints send no gradient into the 2D pose network
    g = torch.autograd.grad(out.occlusion_logits.sum(), list(net.sparse.parameters()), allow_unused=True)
    assert all(x is None or float(x.abs().sum()) == 0.0 for x in g)
    torch.testing.assert_close(pixel_occlusion_weight(torch.tensor([[[[0.0, 2.0]]]])),
                               torch.tensor([[[[0.5, 1 - 1 / (1 + math.exp(-2.0))]]]]))
    with pytest.raises(ValueError, match=r"\(B, 1, h, w\)"):
        pixel_occlusion_weight(torch.zeros(2, 21))


def test_pixel_mask_hides_rgb_only_where_it_says_occluded():
    """A map that says "occluded" on the left half: there the texture half of the dense fusion's
    input no longer depends on the RGB image (it is 0), on the right half it still does, and the
    depth half is untouched."""
    net = RGBDReconNet(RGBDReconConfig(occlusion_mask="pixel")).eval()
    rgb, depth, K = _inputs()

    def left_occluded(module, args, out):
        m = torch.full_like(out, -30.0)
        m[..., : out.shape[-1] // 2] = 30.0
        return m

    seen = []
    net.fusion.occlusion.register_forward_hook(left_occluded)
    net.fusion.fuse.register_forward_hook(lambda module, args, out: seen.append(args[0]))
    with torch.no_grad():
        a = net.fusion(rgb, depth, K)
        net.fusion(torch.rand_like(rgb), depth, K)
    C, h = net.cfg.hg_channels, S // 8
    ta, tb = seen[0][:, :C], seen[1][:, :C]
    assert float(ta[..., :h].abs().max()) < 1e-9 and float(tb[..., :h].abs().max()) < 1e-9
    assert not torch.allclose(ta[..., h:], tb[..., h:], atol=1e-3)
    torch.testing.assert_close(ta[..., h:], a.texture[..., h:])  # weight 1 - sigmoid(-30) = 1
    torch.testing.assert_close(seen[0][:, C:], seen[1][:, C:])
    assert float(a.rgb_weight.mean()) == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize("mask_grad", [False, True])
def test_pixel_mask_predictor_learns_from_its_labels_only_unless_asked(mask_grad):
    net = RGBDReconNet(RGBDReconConfig(occlusion_mask="pixel", occlusion_mask_grad=mask_grad))
    rgb, depth, K = _inputs()
    out = net.fusion(rgb, depth, K)
    head = list(net.fusion.occlusion.parameters())
    g = torch.autograd.grad(out.fused.square().sum(), head, allow_unused=True, retain_graph=True)
    assert any(x is not None and x.abs().sum() > 0 for x in g) == mask_grad
    g2 = torch.autograd.grad(out.occlusion_map.sum(), head, allow_unused=True)
    assert all(x is not None for x in g2) and g2[-1].abs().sum() > 0


def test_reference_and_normalized_depth():
    d = torch.zeros(1, 1, 8, 8)
    d[0, 0, 2:6, 2:6] = torch.arange(16.0).view(4, 4) * 0.01 + 0.4  # the central half
    d[0, 0, 0, 0] = 2.0  # outside the centre: ignored
    assert float(reference_depth(d)) == pytest.approx(float(d[0, 0, 2:6, 2:6].flatten().median()))
    e = torch.zeros(1, 1, 8, 8)
    e[0, 0, 0, :3] = torch.tensor([0.3, 0.5, 0.7])  # no valid centre pixel: the whole crop
    assert float(reference_depth(e)) == pytest.approx(0.5)
    n = normalize_depth(d, torch.tensor([0.45]), 0.1)
    assert float(n[0, 0, 2, 2]) == pytest.approx(-0.5) and float(n[0, 0, 0, 0]) == 3.0 and float(n[0, 0, 7, 7]) == 3.0


def test_sample_at_is_exact_on_a_linear_map():
    """Cell k at stride s is centred at image coordinate k s + (s - 1) / 2; a map holding that
    coordinate is sampled back to the query's u (and v) exactly inside the map."""
    s, h = 4, 8
    centre = torch.arange(h, dtype=torch.float64) * s + (s - 1) / 2
    maps = torch.stack([centre.expand(h, h), centre[:, None].expand(h, h)])[None]  # (1, 2, h, w): u, v
    uv = torch.tensor([[[3.7, 10.2], [1.5, 1.5], [29.5, 20.0]]], dtype=torch.float64)
    torch.testing.assert_close(sample_at(maps, uv, s), uv)
    torch.testing.assert_close(sample_at(maps, torch.tensor([[[-5.0, 40.0]]], dtype=torch.float64), s),
                               torch.tensor([[[1.5, 29.5]]], dtype=torch.float64))  # border clamp


def test_soft_argmax_reads_cell_centres():
    """A peaked map gives its cell's centre in image pixels (k stride + (stride - 1) / 2); a map
    split evenly between two cells gives their midpoint."""
    logits = torch.full((1, 2, 8, 8), -1e4, dtype=torch.float64)
    logits[0, 0, 5, 3] = 0.0
    logits[0, 1, 2, 1] = logits[0, 1, 2, 6] = 0.0
    uv = soft_argmax(logits, 4)
    torch.testing.assert_close(uv, torch.tensor([[[3 * 4 + 1.5, 5 * 4 + 1.5], [3.5 * 4 + 1.5, 2 * 4 + 1.5]]], dtype=torch.float64))
    flat = soft_argmax(torch.zeros(1, 1, 8, 8), 4)
    torch.testing.assert_close(flat, torch.tensor([[[15.5, 15.5]]]))  # uniform: the centre of a 32-pixel crop


def test_box_trilinear():
    R = axis_angle_to_matrix(torch.tensor([[0.3, -1.2, 0.7]], dtype=torch.float64))
    k = torch.arange(8)
    signs = torch.stack([(k >> 2) & 1, (k >> 1) & 1, k & 1], -1).double() * 2 - 1
    corners = (signs * torch.tensor([0.02, 0.05, 0.01], dtype=torch.float64)) @ R[0].T + torch.tensor([0.1, 0.0, 0.5], dtype=torch.float64)
    torch.testing.assert_close(box_trilinear(signs, corners[None])[0], corners)
    t = torch.randn(20, 3, dtype=torch.float64).clamp(-1, 1)
    affine = (t * torch.tensor([0.02, 0.05, 0.01], dtype=torch.float64)) @ R[0].T + torch.tensor([0.1, 0.0, 0.5], dtype=torch.float64)
    torch.testing.assert_close(box_trilinear(t, corners[None])[0], affine)  # a box is an affine image of the cube
    e = sparse_edges()
    assert e.shape == (32, 2) and torch.bincount(e[e[:, 0] >= 21].flatten() - 21, minlength=8).tolist() == [3] * 8


def test_mesh_stages_place_the_template_exactly():
    """With zero vertex offsets, ground-truth nodes of a rigidly moved flat hand and of a sphere
    (whose box is a cube) give the exact meshes at every stage: the unpooling and template
    placement of mam.py is right."""
    cfg = RGBDReconConfig()
    net = RGBDReconNet(cfg)
    for st in net.mesh.stages:
        for head in (st.head_h, st.head_o):
            torch.nn.init.zeros_(head.weight)
    hm = HandModel()
    pose = torch.zeros(1, 48)
    pose[0, :3] = torch.tensor([0.4, -2.0, 1.1])
    trans = torch.tensor([[0.02, -0.01, 0.45]])
    ho = hm(pose, trans=trans)
    centre, a = torch.tensor([0.05, 0.03, 0.5]), 0.04
    k = torch.arange(8)
    corners = (torch.stack([(k >> 2) & 1, (k >> 1) & 1, k & 1], -1).float() * 2 - 1) * a + centre
    xyz = torch.cat([ho.joints, corners[None]], 1)
    maps = [torch.zeros(1, cfg.sample_channels, 16, 16)] * len(net.map_names)
    K = torch.tensor([[[100.0, 0, 31.5], [0, 100.0, 31.5], [0, 0, 1]]])
    ms = net.mesh(xyz, torch.zeros(1, 29, cfg.sparse_channels), maps, torch.zeros(1, cfg.global_channels), K)
    hh, oh = net.hierarchies
    torch.testing.assert_close(ms.hand[-1], ho.vertices, atol=1e-6, rtol=0)
    for lvl in range(3):
        torch.testing.assert_close(ms.hand[lvl], hh.template[lvl][None] @ ms.hand_rotation.transpose(1, 2) + ho.joints[:, :1],
                                   atol=1e-6, rtol=0)
        sphere = oh.template[lvl] / oh.template[-1].norm(dim=-1).max() * a + centre
        torch.testing.assert_close(ms.object[lvl], sphere[None], atol=1e-6, rtol=0)
    torch.testing.assert_close(ms.hand_rotation, axis_angle_to_matrix(pose[:, :3]), atol=1e-5, rtol=0)
    torch.testing.assert_close(ms.object_center, centre[None])


def test_hand_point_features_are_canonical():
    """Rotating the scene about the wrist changes the first half of the hand point feature but
    not its canonical twin (Sec. 3.3)."""
    p = torch.randn(1, 5, 3, dtype=torch.float64) * 0.1
    c = torch.tensor([[0.0, 0.1, 0.5]], dtype=torch.float64)
    R = axis_angle_to_matrix(torch.tensor([[0.2, 0.5, -0.3]], dtype=torch.float64))
    Q = axis_angle_to_matrix(torch.tensor([[1.0, -0.4, 0.6]], dtype=torch.float64))
    f1 = hand_point_features(p, c, R, 0.1)
    f2 = hand_point_features((p - c[:, None]) @ Q.transpose(1, 2) + c[:, None], c, Q @ R, 0.1)
    torch.testing.assert_close(f1[..., 3:], f2[..., 3:])
    assert not torch.allclose(f1[..., :3], f2[..., :3])


def test_sdf_fn_matches_batched_sdf_and_determinism():
    torch.manual_seed(0)
    a = RGBDReconNet(RGBDReconConfig()).eval()
    torch.manual_seed(0)
    b = RGBDReconNet(RGBDReconConfig()).eval()
    rgb, depth, K = _inputs()
    with torch.no_grad():
        oa, ob = a(rgb, depth, K), b(rgb, depth, K)
    assert torch.equal(oa.hand_vertices, ob.hand_vertices) and torch.equal(oa.xyz, ob.xyz)
    pts = torch.randn(2, 50, 3) * 0.05 + oa.hand_center[:, None]
    with torch.no_grad():
        full = a.sdf(pts, oa)
    fn = a.sdf_fn(oa, index=1, which="object", chunk=16)
    torch.testing.assert_close(fn(pts[1]), full.object[1], atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError, match="which"):
        a.sdf_fn(oa, which="both")


@pytest.mark.parametrize("hidden", [(16, 12, 10), (12,), (8, 8, 8, 8)])
def test_folded_sdf_equals_the_decoders_in_float64(hidden):
    """FoldedSDF (the input stage folded per image) against SurfaceConstraintModule.forward, float64,
    for both decoders, with and without a skip layer."""
    from hoikit.pipelines.rgbd_recon import FoldedSDF

    torch.manual_seed(4)
    net = RGBDReconNet(RGBDReconConfig(sdf_hidden=hidden, sdf_feature_dim=20)).double().eval()
    for p in net.scm.parameters():  # larger biases than the init's zeros, so every constant term counts
        with torch.no_grad():
            p.add_(0.1 * torch.randn_like(p))
    rgb, depth, K = _inputs()
    with torch.no_grad():
        out = net(rgb.double(), depth.double(), K.double())
        pts = torch.randn(2, 40, 3, dtype=torch.float64) * 0.05 + out.hand_center[:, None]
        full = net.sdf(pts, out)
        for which, ref in (("hand", full.hand), ("object", full.object)):
            fn = net.sdf_fn(out, index=1, which=which, chunk=7)
            torch.testing.assert_close(fn(pts[1]), ref[1], atol=1e-12, rtol=1e-10)
            assert ref[1].std() > 2e-4  # not a constant field
    one = type(out.context)(*[getattr(out.context, f) for f in ("maps", "global_feat", "K", "hand_rotation", "hand_center",
                                                                   "object_center")])
    with pytest.raises(ValueError, match="one image"):
        FoldedSDF(net.scm, one, "hand")
    with pytest.raises(ValueError, match="which"):
        FoldedSDF(net.scm, one, "both")


def test_mac_counter_on_known_layers():
    from hoikit.nn.graph import GraphConv

    class Toy(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = torch.nn.Conv2d(3, 4, 3, padding=1)
            self.fc = torch.nn.Linear(4 * 8 * 8, 5)
            A = torch.eye(5)
            A[0, 1] = A[1, 0] = 0.5
            self.gc = GraphConv(2, 3, A, sparse=True)

        def forward(self, x):
            y = self.fc(self.conv(x).flatten(1))
            return self.gc(y[:, :, None].expand(-1, -1, 2))

    rep = count_macs(Toy(), torch.rand(2, 3, 8, 8))
    conv = 2 * 8 * 8 * 4 * 3 * 9
    fc = 2 * 5 * 256
    gc = 2 * 5 * 2 * 3 + 2 * 7 * 3  # transform + 7 non-zeros
    assert rep.by_module == {"conv": conv, "fc": fc, "gc": gc} and rep.macs == conv + fc + gc


def test_paper_mesh_network_size_matches_table1():
    """The paper preset's dense-mesh network has about Table 1's 9.59 M parameters (within 5 %)."""
    net = RGBDReconNet(PRESETS["paper"]["pipeline"].replace())
    n = count_parameters(net.mesh)
    assert abs(n - 9.59e6) / 9.59e6 < 0.05, n
    assert math.isclose(count_parameters(net), sum(p.numel() for p in net.parameters()))
