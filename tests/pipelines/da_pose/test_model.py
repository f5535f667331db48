import pytest
import torch

from hoikit.geometry import intrinsics_from_fov, project
from hoikit.pipelines.da_pose import PRESETS, DAPoseConfig, DAPoseNet, DAPosePipeline, ParamLayout, build_discriminators
from hoikit.pipelines.da_pose.model import ANCHOR_JOINT

from .helpers import ctx


def _K(B, S):
    return intrinsics_from_fov(40.0, (S, S)).repeat(B, 1, 1)


def test_param_layout_61_and_pca():
    cfg = DAPoseConfig()
    net = DAPoseNet(cfg)
    assert net.hme.layout == ParamLayout(45, 10) and net.hme.layout.dim == 61
    pca = DAPoseNet(cfg.replace(articulation="pca", pca_comps=12))
    assert pca.hme.layout.dim == 3 + 12 + 10 + 3
    rot, art, beta, cam = pca.hme.layout.split(torch.zeros(2, 28))
    assert (rot.shape, art.shape, beta.shape, cam.shape) == ((2, 3), (2, 12), (2, 10), (2, 3))
    with pytest.raises(ValueError, match="rotation 3 \\+ articulation 12"):
        pca.hme.layout.split(torch.zeros(2, 61))


def test_decode_zero_params_is_centred_in_front_of_camera():
    cfg = DAPoseConfig()
    hme = DAPoseNet(cfg).hme
    K = _K(2, 64)
    m = hme.decode(torch.zeros(2, 61), K, 64)
    assert m.vertices.shape == (2, 778, 3) and m.joints.shape == (2, 21, 3)
    uv = project(m.joints, K)
    assert torch.allclose(uv[:, ANCHOR_JOINT], torch.full((2, 2), 31.5), atol=1e-3)
    z_ref = K[0, 0, 0] * cfg.hand_extent_m / (cfg.crop_fill * 64)
    assert torch.allclose(m.joints[:, ANCHOR_JOINT, 2], z_ref.expand(2), rtol=1e-5)
    assert (m.vertices[..., 2] > 0.05).all() and (uv > 0).all() and (uv < 64).all()
    with pytest.raises(ValueError, match="K must be"):
        hme.decode(torch.zeros(2, 61), K[:1], 64)


@pytest.mark.parametrize("name", ["cpu-tiny", "cpu"])
def test_full_pass_shapes(name):
    cfg = PRESETS[name]["pipeline"].replace()
    S, s = cfg.image_size, cfg.image_size // (8 if cfg.fpe_backbone == "cpm" else 4)
    net = DAPoseNet(cfg)
    with torch.no_grad():
        out = net(torch.rand(2, 3, S, S), _K(2, S))
    assert out.fpe.features.shape == (2, cfg.feature_channels, s, s) and out.fpe.heatmaps.shape == (2, 21, s, s)
    assert out.colors.shape == (2, 1552, 3)
    for img in (out.x_prime, out.x_dprime):
        assert img.shape == (2, 3, S, S) and img.min() >= 0 and img.max() <= 1
    assert out.fpe_prime.heatmaps.shape == out.fpe_dprime.heatmaps.shape == (2, 21, s, s)
    assert out.mesh_prime.joints.shape == (2, 21, 3)
    d1, _ = build_discriminators(cfg)
    assert d1.score(out.x_dprime).shape == (2,)


def test_paper_preset_maps_at_256():
    cfg = PRESETS["paper"]["pipeline"].replace()
    assert (cfg.image_size, cfg.feature_channels, cfg.cpm_stages, cfg.cpm_kernel, cfg.map_size) == (256, 128, 3, 7, 32)
    net = DAPoseNet(cfg)
    with torch.no_grad():
        f = net.fpe(torch.rand(1, 3, 256, 256))
    assert f.features.shape == (1, 128, 32, 32) and f.heatmaps.shape == (1, 21, 32, 32)


def test_input_checks():
    net = DAPoseNet(DAPoseConfig())
    with pytest.raises(ValueError, match=r"x must be \(B, 3, 64, 64\)"):
        net(torch.rand(1, 3, 32, 32), _K(1, 32))
    with pytest.raises(ValueError, match="K must be"):
        net(torch.rand(2, 3, 64, 64), _K(1, 64))
    with pytest.raises(ValueError, match="multiple of"):
        DAPoseConfig(image_size=60)
    with pytest.raises(ValueError, match="articulation"):
        DAPoseConfig(articulation="6d")


def test_gradient_reaches_every_generator_parameter(tiny_cfg, tiny_batch):
    """The joint-phase generator objective (Eq. 5 minus L_d) trains every parameter of g_FPE, g_HME,
    g_Tex and g_GAN; the discriminators are frozen during that step."""
    pl = DAPosePipeline(tiny_cfg)
    losses = pl.training_step(tiny_batch, ctx())
    total = sum(losses[k] for k in ("heat", "pos", "img_adv", "img_l1"))
    total.backward()
    missing = [n for n, p in pl.net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0]
    assert not missing, missing
    assert all(p.grad is None for p in list(pl.d1.parameters()) + list(pl.d2.parameters()))
    assert all(p.requires_grad for p in pl.d1.parameters())  # unfrozen again


def test_decode_gradcheck_float64():
    hme = DAPoseNet(DAPoseConfig()).hme.double()
    K = _K(1, 64).double()
    g = torch.Generator().manual_seed(0)
    p = (0.2 * torch.randn(1, 61, generator=g, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda q: project(hme.decode(q, K, 64).joints, K), (p,), eps=1e-6, atol=1e-5)


def test_bf16_autocast_keeps_mesh_in_float32(tiny_cfg, tiny_batch):
    pl = DAPosePipeline(tiny_cfg)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = pl.net(tiny_batch["rgb"][:2], tiny_batch["K"][:2])
    assert out.mesh.vertices.dtype == torch.float32 and out.render.rgb.dtype == torch.float32
    assert torch.isfinite(out.x_dprime.float()).all()


@pytest.mark.parametrize("geometry_grad", [True, False])
def test_render_geometry_grad_decides_whether_x_prime_bends_the_mesh(tiny_batch, geometry_grad):
    """The L1 of x' reaches g_HME only with render_geometry_grad; the texture learns from it either way."""
    torch.manual_seed(0)
    net = DAPoseNet(DAPoseConfig(render_geometry_grad=geometry_grad))
    out = net(tiny_batch["rgb"], tiny_batch["K"], full=True)
    out.x_prime.abs().mean().backward()
    hme = sum(p.grad.abs().sum() for p in net.hme.parameters() if p.grad is not None)
    tex = sum(p.grad.abs().sum() for p in net.tex.parameters() if p.grad is not None)
    assert tex > 0
    assert (hme > 0) if geometry_grad else (hme == 0)


def test_silhouette_term_bends_the_mesh_even_without_render_geometry_grad(tiny_batch):
    """w_silhouette > 0: the pass carries m's silhouette with its geometry attached, at 1/2 the crop;
    it matches the full-resolution silhouette area-averaged, and its loss reaches g_HME although
    x' is rendered from detached vertices."""
    torch.manual_seed(0)
    net = DAPoseNet(DAPoseConfig(render_geometry_grad=False, w_silhouette=1.0))
    out = net(tiny_batch["rgb"], tiny_batch["K"], full=True)
    assert out.silhouette.shape == (6, 1, 32, 32)
    full = net.nr.silhouette(out.mesh.vertices.detach(), tiny_batch["K"], 1)
    pooled = torch.nn.functional.avg_pool2d(full, 2)
    assert (out.silhouette.detach() - pooled).abs().sum() / pooled.sum() < 0.06  # measured 0.039
    def centroid(a):
        g = torch.arange(a.shape[-1], dtype=a.dtype)
        m = a[:, 0].sum((1, 2))
        return torch.stack([(a[:, 0].sum(1) * g).sum(-1) / m, (a[:, 0].sum(2) * g).sum(-1) / m], -1)
    # pixel centres at integers: u_half = (u_full + 0.5) / 2 - 0.5
    assert torch.allclose(centroid(out.silhouette.detach()), (centroid(full) + 0.5) / 2 - 0.5, atol=0.05)
    out.silhouette.mean().backward()
    assert sum(p.grad.abs().sum() for p in net.hme.parameters() if p.grad is not None) > 0
    assert DAPoseNet(DAPoseConfig())(tiny_batch["rgb"], tiny_batch["K"], full=True).silhouette is None
    with pytest.raises(ValueError, match="silhouette_downsample"):
        DAPoseConfig(silhouette_downsample=3)


def test_6d_rotation_layout_matches_axis_angle_and_gradchecks():
    """rotation=6d: p has 64 entries, p = 0 is the mean orientation, and a 6D residual made from a
    rotation's columns gives the same mesh as that rotation's axis-angle residual."""
    from hoikit.geometry.rotations import axis_angle_to_matrix, matrix_to_rotation_6d

    aa_net, d6_net = DAPoseNet(DAPoseConfig()), DAPoseNet(DAPoseConfig(rotation="6d"))
    assert d6_net.hme.layout == ParamLayout(45, 10, 6) and d6_net.hme.layout.dim == 64
    K = _K(2, 64)
    g = torch.Generator().manual_seed(1)
    p_aa = 0.3 * torch.randn(2, 61, generator=g)
    p_aa[:, :3] = torch.tensor([[2.8, 0.4, -0.9], [0.1, -1.5, 2.2]])  # large angles, near pi for the first
    d6 = matrix_to_rotation_6d(axis_angle_to_matrix(p_aa[:, :3])) - torch.tensor([1.0, 0, 0, 0, 1.0, 0])
    p_d6 = torch.cat([d6, p_aa[:, 3:]], 1)
    a, b = aa_net.hme.decode(p_aa, K, 64), d6_net.hme.decode(p_d6, K, 64)
    assert torch.allclose(a.vertices, b.vertices, atol=1e-5)
    zero_aa, zero_d6 = aa_net.hme.decode(torch.zeros(1, 61), K[:1], 64), d6_net.hme.decode(torch.zeros(1, 64), K[:1], 64)
    assert torch.allclose(zero_aa.joints, zero_d6.joints, atol=1e-6)
    with pytest.raises(ValueError, match="rotation must be"):
        DAPoseConfig(rotation="quat")
    hme = d6_net.hme.double()
    q = (0.2 * torch.randn(1, 64, generator=g, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: project(hme.decode(x, K[:1].double(), 64).joints, K[:1].double()), (q,),
                                    eps=1e-6, atol=1e-5)


def test_6d_rotation_runs_sec_3_5_inference_with_refinement(tiny_batch):
    from hoikit.pipelines.da_pose import infer

    torch.manual_seed(0)
    net = DAPoseNet(DAPoseConfig(rotation="6d", refine_steps=5)).eval()
    pred = infer(net, tiny_batch["rgb"], tiny_batch["K"], refine=True)
    assert pred.params.shape == (6, 64) and torch.isfinite(pred.joints).all()
    assert (pred.energy[-1] <= pred.energy[0] + 1e-9).all()  # Eq. 6 descends


def test_hourglass_backbone_maps_at_stride_4_and_trains_every_parameter(tiny_batch):
    """g_FPE as a stacked hourglass: f and h at a quarter of the crop, one L_Heat stage per stack,
    the GAN decoding 1/4 maps back to the crop, and the joint objective reaching every parameter."""
    cfg = DAPoseConfig(fpe_backbone="hourglass", hg_channels=16, hg_stacks=2, hg_depth=2)
    assert (cfg.downsample, cfg.map_size) == (4, 16)
    net = DAPoseNet(cfg)
    with torch.no_grad():
        out = net(torch.rand(2, 3, 64, 64), _K(2, 64))
    assert out.fpe.features.shape == (2, cfg.feature_channels, 16, 16) and out.fpe.heatmaps.shape == (2, 21, 16, 16)
    assert len(out.fpe.stages) == 2 and out.fpe.stages[-1] is out.fpe.heatmaps
    assert out.x_dprime.shape == (2, 3, 64, 64) and out.fpe_dprime.heatmaps.shape == (2, 21, 16, 16)
    pl = DAPosePipeline(cfg)
    losses = pl.training_step(tiny_batch, ctx())
    sum(losses[k] for k in ("heat", "pos", "img_adv", "img_l1")).backward()
    missing = [n for n, p in pl.net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0]
    assert not missing, missing


def test_hourglass_backbone_checks_its_sizes():
    with pytest.raises(ValueError, match="fpe_backbone must be one of"):
        DAPoseConfig(fpe_backbone="resnet")
    with pytest.raises(ValueError, match=r"multiple of 4 \* 2 \*\* hg_depth = 32"):
        DAPoseConfig(fpe_backbone="hourglass", hg_depth=3, image_size=48)
    with pytest.raises(ValueError, match="hg_channels >= 8"):
        DAPoseConfig(fpe_backbone="hourglass", hg_channels=4)
    # the CPM's own constraint is not applied to the hourglass, and the other way round
    assert DAPoseConfig(fpe_backbone="hourglass", hg_depth=2, image_size=80, fpe_widths=(8, 8, 8, 8, 8)).map_size == 20
