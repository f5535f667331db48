import pytest
import torch

from hoikit.geometry import intrinsics_from_fov, project
from hoikit.pipelines.da_pose import DAPoseConfig, DAPoseNet, infer, refine_params, reprojection_energy


def test_refinement_reduces_reprojection_error_to_known_truth():
    """Eq. 6 (T = 50, gamma = 0.01) from a perturbed p towards 2D joints of a known hand."""
    cfg = DAPoseConfig()
    hme = DAPoseNet(cfg).hme
    B, S = 4, 64
    K = intrinsics_from_fov(40.0, (S, S)).repeat(B, 1, 1)
    g = torch.Generator().manual_seed(1)
    truth = torch.zeros(B, 61)
    truth[:, :3] = 0.3 * torch.randn(B, 3, generator=g)
    truth[:, 3:48] = 0.1 * torch.randn(B, 45, generator=g)
    truth[:, 58:] = 0.1 * torch.randn(B, 3, generator=g)
    with torch.no_grad():
        target = project(hme.decode(truth, K, S).joints, K)
    p0 = truth.clone()
    p0[:, :3] += 0.15 * torch.randn(B, 3, generator=g)
    p0[:, 3:48] += 0.1 * torch.randn(B, 45, generator=g)
    p0[:, 58:] += 0.05 * torch.randn(B, 3, generator=g)
    with torch.no_grad():  # refinement runs with gradients enabled inside
        res = refine_params(hme, p0, target, K, S, steps=cfg.refine_steps, gamma=cfg.refine_gamma)
    assert res.energy.shape == (51, B) and res.params.shape == (B, 61)
    assert (res.energy[1:] <= res.energy[:-1] + 1e-9).all()  # steepest descent with a stable step

    def px(p):
        return (project(hme.decode(p, K, S).joints, K) - target).norm(dim=-1).mean(-1)

    before, after = px(p0), px(res.params)
    assert (after < 0.7 * before).all(), (before, after)
    assert all(p.grad is None for p in hme.parameters())
    with pytest.raises(ValueError):
        refine_params(hme, p0, target[:, :20], K, S)

    # hold_depth: the log-depth entry stays at p0's to the bit, every other entry descends as before
    held = refine_params(hme, p0, target, K, S, steps=cfg.refine_steps, gamma=cfg.refine_gamma, hold_depth=True)
    d = hme.layout.depth_index
    assert d == 60 and torch.equal(held.params[:, d], p0[:, d])
    assert not torch.equal(held.params[:, :d], p0[:, :d])
    assert (held.energy[1:] <= held.energy[:-1] + 1e-9).all() and (px(held.params) < px(p0)).all()
    # with the depth entry's step zero the other entries follow the same descent as a manual loop
    p = p0.clone()
    for _ in range(3):
        p.requires_grad_(True)
        with torch.enable_grad():
            (gr,) = torch.autograd.grad(reprojection_energy(hme, p, target, K, S).sum(), p)
        gr[:, d] = 0.0
        p = (p - cfg.refine_gamma * gr).detach()
    three = refine_params(hme, p0, target, K, S, steps=3, gamma=cfg.refine_gamma, hold_depth=True)
    assert torch.allclose(three.params, p, atol=1e-7, rtol=0)


def test_infer_outputs(tiny_batch):
    cfg = DAPoseConfig(refine_steps=3)
    net = DAPoseNet(cfg).eval()
    x, K = tiny_batch["rgb"][:2], tiny_batch["K"][:2]
    pred = infer(net, x, K)
    for img in (pred.x_prime, pred.x_dprime, pred.z):
        assert img.shape == (2, 3, 64, 64)
    assert pred.vertices.shape == (2, 778, 3) and pred.joints.shape == pred.joints_x.shape == (2, 21, 3)
    assert pred.heatmap_joints.shape == pred.joints_2d.shape == (2, 21, 2) and pred.energy.shape == (4, 2)
    assert not torch.equal(pred.params, pred.params_init)
    net.cfg = cfg.replace(refine_depth=False)
    held = infer(net, x, K)
    d = net.hme.layout.depth_index
    assert torch.equal(held.params[:, d], held.params_init[:, d]) and not torch.equal(held.params, held.params_init)
    net.cfg = cfg
    plain = infer(net, x, K, refine=False)
    assert torch.equal(plain.params, plain.params_init) and plain.energy.shape == (1, 2)
    assert torch.allclose(plain.params_init, pred.params_init)
