from types import SimpleNamespace

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from hoikit.pipelines.da_pose import (
    DAPosePipeline, collate, discriminator_losses, generator_adversarial, heatmap_loss, heatmap_targets, masked_mean,
    ParamLayout, aligned_pose_loss, param_prior, prepare_batch, silhouette_terms, twin_loss,
)
from hoikit.geometry.camera import project
from hoikit.pipelines.da_pose.model import DAPoseOutput
from hoikit.pipelines.da_pose.batch import HAND, HOI, PAIRED

from .helpers import JOINT_LOSSES, ctx


def test_masked_mean():
    v = torch.tensor([1.0, 2.0, 30.0])
    assert masked_mean(v, torch.tensor([True, True, False])) == 1.5
    assert masked_mean(v, torch.zeros(3, dtype=torch.bool)) == 0


def test_domain_resolution(tiny_cfg, tiny_batch):
    b = prepare_batch(tiny_batch, 64)
    dom = tiny_batch["domain"]
    assert dom.tolist() == [HAND, HOI, PAIRED, HAND, HOI, PAIRED]
    assert b.pose.tolist() == (dom == HAND).tolist() == b.pose3d.tolist()  # HOI labels unused by default
    assert b.has_target.tolist() == (dom != HOI).tolist() and b.has_hoi.tolist() == (dom != HAND).tolist()
    # hand-only target x * s_Hand; paired target the hand-only twin masked by its silhouette
    assert torch.equal(b.hand_target[0], tiny_batch["rgb"][0] * tiny_batch["mask_hand"][0])
    assert torch.equal(b.hand_target[2], tiny_batch["rgb_hand_only"][2] * tiny_batch["mask_hand_full"][2])
    assert torch.equal(b.hand_target[1], torch.zeros(3, 64, 64))
    plus = prepare_batch(tiny_batch, 64, use_hoi_pose_labels=True)
    assert plus.pose.all()


def test_prepare_batch_errors(tiny_batch):
    with pytest.raises(ValueError, match="lacks 'K'"):
        prepare_batch({k: v for k, v in tiny_batch.items() if k != "K"}, 64)
    with pytest.raises(ValueError, match=r"rgb'\] must have shape \(6, 3, 32, 32\)"):
        prepare_batch(tiny_batch, 32)
    bad = dict(tiny_batch, domain=torch.tensor([0, 1, 2, 3, 0, 0]))
    with pytest.raises(ValueError, match="domain"):
        prepare_batch(bad, 64)
    j = tiny_batch["joints_3d"].clone()
    j[0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match="labelled samples \\[0\\]"):
        prepare_batch(dict(tiny_batch, joints_3d=j), 64)
    j = tiny_batch["joints_3d"].clone()
    j[1] = float("nan")  # an HOI sample: its labels are not used, NaN is fine
    b = prepare_batch(dict(tiny_batch, joints_3d=j), 64)
    assert torch.isfinite(b.joints_3d).all()


def test_heatmap_loss_zero_at_target(tiny_cfg, tiny_batch):
    b = prepare_batch(tiny_batch, 64)
    t = heatmap_targets(b.joints_2d, tiny_cfg)
    assert t.shape == (6, 21, 8, 8)
    assert heatmap_loss([t, t], t, b.pose) == 0
    assert heatmap_loss([t + 0.1], t, b.pose) == pytest.approx(0.01 * 64)


def test_hoi_only_batch_gives_zero_pose_gradient(tiny_cfg, tiny_data):
    """HOI images have no pose labels: L_Heat + L_Pos of an HOI-only batch (whose synthetic labels
    exist and are finite) has exactly zero gradient for every generator parameter."""
    hoi = collate([tiny_data[i] for i in (1, 4, 7)])
    assert (hoi["domain"] == HOI).all() and hoi["has_pose"].all()
    pl = DAPosePipeline(tiny_cfg)
    out = pl.training_step(hoi, ctx())
    assert out["heat"] == 0 and out["pos"] == 0
    (out["heat"] + out["pos"]).backward()
    grads = [p.grad for p in pl.net.parameters() if p.grad is not None]
    assert grads and all(torch.count_nonzero(g) == 0 for g in grads)
    # ... while the same images labelled as hand-only do supervise the pose
    pl.net.zero_grad()
    hand = dict(hoi, domain=torch.zeros(3, dtype=torch.long))
    out = pl.training_step(hand, ctx())
    assert out["heat"] > 0 and out["pos"] > 0


def test_generator_adversarial_modes():
    logits = torch.tensor([-2.0, 0.0, 3.0]).view(3, 1, 1, 1)
    ns = generator_adversarial(logits, "nonsaturating")
    mm = generator_adversarial(logits, "minimax")
    s = torch.sigmoid(logits.view(3))
    assert torch.allclose(ns, -torch.log(s)) and torch.allclose(mm, torch.log(1 - s), atol=1e-6)
    with pytest.raises(ValueError):
        generator_adversarial(logits, "wgan")


def test_discriminator_loss_decreases_on_fixed_problem(tiny_cfg, tiny_batch):
    """L_d (Eq. 3) on a fixed batch and fixed fakes x'' falls within a few Adam steps."""
    torch.manual_seed(0)
    pl = DAPosePipeline(tiny_cfg)
    b = prepare_batch(tiny_batch, 64)
    with torch.no_grad():
        fake = pl.net(b.rgb, b.K).x_dprime
    opt = torch.optim.Adam(list(pl.d1.parameters()) + list(pl.d2.parameters()), lr=2e-4, betas=(0.5, 0.999))
    hist, d1 = [], []
    for _ in range(8):
        dl = discriminator_losses(pl.d1, pl.d2, b, fake, tiny_cfg)
        opt.zero_grad()
        dl.d.backward()
        opt.step()
        hist.append(float(dl.d.detach()))
        d1.append(float(dl.terms["d1_real"] + dl.terms["d1_fake"]))
    assert set(dl.terms) == {"d1_real", "d1_fake", "d2_hand", "d2_hoi"}
    assert hist[-1] < 0.7 * hist[0], hist
    assert d1[-1] < 0.7 * d1[0], d1  # d1 alone learns real hand-only vs synthesised x''
    assert not any(p.grad is not None and p.grad.abs().sum() > 0 for p in pl.net.parameters())


def test_discriminator_step_reuses_generator_fakes(tiny_cfg, tiny_batch):
    pl = DAPosePipeline(tiny_cfg.replace(d2_on_generated=True))
    g = pl.training_step(tiny_batch, ctx(step=5))
    fake = pl._fake[2]
    d = pl.training_step(tiny_batch, ctx(step=5, optimizer="discriminator"))
    assert set(d) == {"d", "d1_real", "d1_fake", "d2_hand", "d2_hoi", "d2_fake"} and pl._fake is None
    b = prepare_batch(tiny_batch, 64)
    ref = discriminator_losses(pl.d1, pl.d2, b, fake, pl.cfg)
    assert torch.allclose(d["d"], ref.d)
    assert set(g) == {"heat", "pos", "img_adv", "img_l1", "mpjpe_mm"}
    warm = pl.training_step(tiny_batch, ctx(phase="pretrain", losses=("heat", "pos")))
    assert set(warm) == {"heat", "pos", "mpjpe_mm"} and pl._fake is None


def test_silhouette_terms_against_hand_computed_values(tiny_batch):
    """The soft IoU loss and the outside share on handmade masks: each domain gets its own target
    (hand-only s_Hand, paired mask_hand_full, HOI only s_HOI), and 2x downsampling averages masks."""
    b = prepare_batch(tiny_batch, 64)
    assert b.has_silhouette.tolist() == [True, False, True, True, False, True]
    assert torch.equal(b.hand_silhouette[0], tiny_batch["mask_hand"][0])
    assert torch.equal(b.hand_silhouette[2], tiny_batch["mask_hand_full"][2])
    assert torch.equal(b.mask_hoi[1], (tiny_batch["mask_hand"][1] + tiny_batch["mask_object"][1]).clamp(max=1))
    B = b.size
    t = torch.zeros(B, 1, 64, 64)
    t[:, :, 16:48, 16:48] = 1.0  # 32 x 32 target
    fg = torch.zeros(B, 1, 64, 64)
    fg[:, :, :, :32] = 1.0  # left half is hand or object
    b = type(b)(**{**b.__dict__, "hand_silhouette": t, "mask_hoi": fg})
    sil = torch.zeros(B, 1, 64, 64)
    sil[:, :, 16:48, 32:64] = 1.0  # shifted right by 16: overlap 32 x 16
    iou, outside = silhouette_terms(sil, b)
    inter, union = 32 * 16, 2 * 32 * 32 - 32 * 16
    assert iou.item() == pytest.approx(1 - inter / union)
    assert outside.item() == pytest.approx(1.0)  # all of it right of the foreground
    # soft values: a = 0.5 on the target, 0 elsewhere: IoU = 0.5 * n / n
    iou_half, _ = silhouette_terms(0.5 * t, b)
    assert iou_half.item() == pytest.approx(0.5)
    # the same geometry at half resolution, masks area-averaged: the same numbers
    iou2, outside2 = silhouette_terms(torch.nn.functional.avg_pool2d(sil, 2), b)
    assert iou2.item() == pytest.approx(iou.item()) and outside2.item() == pytest.approx(1.0)
    # exact fit, inside the foreground: both zero
    b_in = type(b)(**{**b.__dict__, "mask_hoi": torch.ones(B, 1, 64, 64)})
    z_iou, z_out = silhouette_terms(t, b_in)
    assert z_iou.item() == pytest.approx(0.0, abs=1e-7) and z_out.item() == 0.0


def test_twin_fields_are_the_unmasked_twin_of_paired_samples(tiny_batch):
    b = prepare_batch(tiny_batch, 64)
    assert b.has_twin.tolist() == (tiny_batch["domain"] == PAIRED).tolist()
    assert torch.equal(b.twin[2], tiny_batch["rgb_hand_only"][2])  # unmasked, unlike hand_target
    assert not torch.equal(b.twin[2], b.hand_target[2])
    assert b.twin[0].abs().sum() == 0 and b.twin[1].abs().sum() == 0


def test_twin_loss_against_hand_computed_values(tiny_cfg, tiny_batch):
    """Zero at the twin's prediction; a 1 cm shift of every joint and +0.1 on every cell of two of
    three stages give the analytic terms; rows without a twin (NaN teachers) contribute nothing."""
    b = prepare_batch(tiny_batch, 64)
    torch.manual_seed(0)
    B, s = b.size, tiny_cfg.map_size
    th = torch.rand(3, B, 21, s, s)
    tj = torch.randn(B, 21, 3) * 0.03 + torch.tensor([0.0, 0.0, 0.5])
    th[:, ~b.has_twin], tj[~b.has_twin] = float("nan"), float("nan")

    class _M:
        pass

    def out_with(stages, joints):
        o = DAPoseOutput.__new__(DAPoseOutput)
        f, m = _M(), _M()
        f.stages, f.heatmaps, m.joints = stages, stages[-1], joints
        object.__setattr__(o, "fpe", f)
        object.__setattr__(o, "mesh", m)
        return o

    good = torch.where(b.has_twin[:, None, None], tj, torch.zeros_like(tj))
    hgood = list(torch.where(b.has_twin[:, None, None, None], th, torch.zeros_like(th)))
    assert twin_loss(out_with(hgood, good), th, tj, b, tiny_cfg).item() == 0.0
    shift = torch.tensor([0.01, 0.0, 0.0])
    y = (good + shift).requires_grad_(True)
    loss = twin_loss(out_with([hgood[0] + 0.1, hgood[1], hgood[2] + 0.1], y), th, tj, b, tiny_cfg)
    heat = 2 * 0.01 * s * s  # two stages off by 0.1 on every cell
    d2 = (project(good + shift, b.K) - project(good, b.K))[b.has_twin] * (100.0 / 64)
    l2 = d2.pow(2).sum(-1).mean(-1).mean() / 100.0
    want = tiny_cfg.w_heat * heat + tiny_cfg.w_pos3d * 1.0 + tiny_cfg.w_pos2d * l2
    assert loss.item() == pytest.approx(want.item(), rel=1e-5)
    loss.backward()
    assert torch.isfinite(y.grad).all() and y.grad[~b.has_twin].abs().sum() == 0
    with pytest.raises(ValueError, match="stages"):
        twin_loss(out_with(hgood[:2], good), th, tj, b, tiny_cfg)


def test_param_prior_against_hand_computed_values():
    """Per-entry mean squares of the articulation and shape parts of p, averaged over the batch;
    the rotation and camera entries are free; zero at p = 0; pca and shapeless layouts."""
    lay = ParamLayout(45, 10, 3)
    p = torch.zeros(2, lay.dim)
    assert [t.item() for t in param_prior(p, lay)] == [0.0, 0.0]
    p[:, :3] = 5.0
    p[:, -3:] = 7.0  # rotation and camera: not penalised
    p[0, 3:48] = 0.2  # sample 0: every articulation entry 0.2 rad
    p[1, 48] = 3.0  # sample 1: one shape coefficient 3
    p.requires_grad_(True)
    pose, shape = param_prior(p, lay)
    assert pose.item() == pytest.approx(0.04 / 2) and shape.item() == pytest.approx(9.0 / 10 / 2)
    (pose + shape).backward()
    assert p.grad[:, :3].abs().sum() == 0 and p.grad[:, -3:].abs().sum() == 0
    assert p.grad[0, 3].item() == pytest.approx(2 * 0.2 / 45 / 2) and p.grad[1, 48].item() == pytest.approx(2 * 3.0 / 10 / 2)
    pca = ParamLayout(6, 0, 6)
    q = torch.zeros(1, pca.dim)
    q[0, 6:12] = 1.0
    assert [t.item() for t in param_prior(q, pca)] == [1.0, 0.0]


def test_param_prior_weights_the_warm_up_and_joint_passes(tiny_cfg, tiny_batch):
    """With w_pose_prior / w_shape_prior the pipeline returns a 'prior' loss (the meshes of x and,
    in a joint pass, of x'); the warm-up phase optimises it; at weight 0 there is none."""
    torch.manual_seed(0)
    pl = DAPosePipeline(tiny_cfg)
    assert "prior" not in pl.training_step(tiny_batch, ctx())
    assert "prior" in [ph for ph in pl.phases() if ph.name == "pretrain"][0].losses
    cfg = tiny_cfg.replace(w_pose_prior=0.5, w_shape_prior=0.25)
    torch.manual_seed(0)
    pl = DAPosePipeline(cfg)
    warm = pl.training_step(tiny_batch, ctx(phase="pretrain", losses=("heat", "pos", "prior")))
    b = prepare_batch(tiny_batch, 64)
    b = b.select(b.pose | b.pose3d)  # the warm-up runs the labelled samples only
    with torch.no_grad():
        fpe = pl.net.fpe(b.rgb)
        pt, st = param_prior(pl.net.hme(fpe.features, fpe.heatmaps), pl.net.hme.layout)
    assert warm["prior"].item() == pytest.approx((0.5 * pt + 0.25 * st).item(), rel=1e-5) and warm["prior"] > 0
    joint = pl.training_step(tiny_batch, ctx(losses=JOINT_LOSSES + ("prior",)))
    assert joint["prior"] > warm["prior"] * 1.01  # x and x' both counted
    with pytest.raises(ValueError, match="w_shape_prior"):
        tiny_cfg.replace(w_shape_prior=-1.0)


def _aligned_inputs(seed: int, n: int = 3):
    g = torch.Generator().manual_seed(seed)
    y = torch.randn(n, 21, 3, generator=g, dtype=torch.float64) * 0.04
    t = torch.randn(n, 21, 3, generator=g, dtype=torch.float64) * 0.04 + 0.3
    return y, t


def test_aligned_pose_loss_against_scipy_rotation_fit():
    """The rigidly aligned error equals scipy's optimal rotation fit of the centred point sets
    (cm^2, mean over joints and the labelled samples); a rigidly moved copy of the label scores 0;
    unlabelled samples count for nothing."""
    y, t = _aligned_inputs(0)
    labelled = torch.tensor([True, True, False])
    b = SimpleNamespace(joints_3d=t, pose3d=labelled)
    got = aligned_pose_loss(SimpleNamespace(joints=y), b).item()
    want = []
    for i in range(2):
        yc, tc = (y[i] - y[i].mean(0)).numpy(), (t[i] - t[i].mean(0)).numpy()
        R, _ = Rotation.align_vectors(tc, yc)  # argmin_R sum |tc - R yc|^2, det R = +1
        want.append(((100.0 * (R.apply(yc) - tc)) ** 2).sum(-1).mean())
    assert got == pytest.approx(np.mean(want), rel=1e-9)
    R = torch.tensor(Rotation.from_rotvec([0.3, -2.0, 1.1]).as_matrix())
    moved = SimpleNamespace(joints=t @ R.T + torch.tensor([0.1, -0.2, 0.5], dtype=torch.float64))
    assert aligned_pose_loss(moved, b).item() < 1e-18
    none = SimpleNamespace(joints_3d=t, pose3d=torch.zeros(3, dtype=torch.bool))
    assert aligned_pose_loss(SimpleNamespace(joints=y), none).item() == 0.0


def test_aligned_pose_loss_gradient_is_the_aligned_errors():
    """The rotation is solved without gradient, yet the gradient is that of the aligned error
    itself (the fit is a minimum, so its own derivative drops out): float64 finite differences;
    rows without labels get none."""
    y, t = _aligned_inputs(1)
    b = SimpleNamespace(joints_3d=t, pose3d=torch.tensor([True, False, True]))
    yy = y.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda j: aligned_pose_loss(SimpleNamespace(joints=j), b), (yy,), eps=1e-7, atol=1e-6)
    aligned_pose_loss(SimpleNamespace(joints=yy), b).backward()
    assert yy.grad[1].abs().sum() == 0 and yy.grad[0].abs().sum() > 0


def test_aligned_pose_term_adds_to_pos_for_x_and_x_prime(tiny_cfg, tiny_batch):
    """With w_pos3d_aligned the pipeline's "pos" grows by that weight times the aligned error of
    the meshes of x (warm-up) and of x and x' (joint pass)."""
    w = 0.3
    cfg = tiny_cfg.replace(w_pos3d_aligned=w)
    for phase, losses in (("pretrain", ("heat", "pos")), ("joint", JOINT_LOSSES)):
        torch.manual_seed(0)
        base = DAPosePipeline(tiny_cfg)
        torch.manual_seed(0)
        pl = DAPosePipeline(cfg)
        c = ctx(phase=phase, losses=losses) if phase == "pretrain" else ctx(losses=losses)
        torch.manual_seed(1)
        b0 = base.training_step(tiny_batch, c)
        torch.manual_seed(1)
        b1 = pl.training_step(tiny_batch, c)
        b = prepare_batch(tiny_batch, 64)
        if phase == "pretrain":
            b = b.select(b.pose | b.pose3d)
            with torch.no_grad():
                fpe = pl.net.fpe(b.rgb)
                mesh = pl.net.hme.decode(pl.net.hme(fpe.features, fpe.heatmaps), b.K, 64)
            extra = w * aligned_pose_loss(mesh, b).item()
            assert b1["pos"].item() - b0["pos"].item() == pytest.approx(extra, rel=1e-4)
            assert extra > 0
        else:  # the joint pass adds it too (x and x')
            assert b1["pos"].item() - b0["pos"].item() > 0
    with pytest.raises(ValueError, match="w_pos3d_aligned"):
        tiny_cfg.replace(w_pos3d_aligned=-1.0)
