import pytest
import torch

from hoikit.geometry import cube_rotations, intrinsics_from_fov, matrix_to_axis_angle, project
from hoikit.pipelines.da_pose import DAPoseConfig, DAPoseNet, infer, refine_params, reprojection_energy
from hoikit.pipelines.da_pose.model import ANCHOR_JOINT
from hoikit.pipelines.da_pose.refine import REFINEMENTS, refine_weights, rotated_starts


def _known_hand(B=4, S=64, seed=1):
    cfg = DAPoseConfig()
    hme = DAPoseNet(cfg).hme
    K = intrinsics_from_fov(40.0, (S, S)).repeat(B, 1, 1)
    g = torch.Generator().manual_seed(seed)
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
    return hme, p0, target, K, S


def test_refinement_reduces_reprojection_error_to_known_truth():
    """Eq. 6 (T = 50, gamma = 0.01) from a perturbed p towards 2D joints of a known hand."""
    cfg = DAPoseConfig()
    hme, p0, target, K, S = _known_hand()
    B = 4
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


def test_adam_refinement_matches_torch_adam_and_reaches_further():
    """optimizer="adam": torch's Adam on Eq. 6's energy, per sample independent, depth held to the bit."""
    hme, p0, target, K, S = _known_hand()
    d = hme.layout.depth_index

    def px(p):
        return (project(hme.decode(p, K, S).joints, K) - target).norm(dim=-1).mean(-1)

    # three steps against a hand-written loop over torch.optim.Adam with the depth gradient zeroed
    p = p0.clone().requires_grad_(True)
    opt = torch.optim.Adam([p], lr=0.02)
    for _ in range(3):
        with torch.enable_grad():
            (gr,) = torch.autograd.grad(reprojection_energy(hme, p, target, K, S).sum(), p)
        gr[:, d] = 0.0
        p.grad = gr
        opt.step()
    three = refine_params(hme, p0, target, K, S, steps=3, gamma=0.02, hold_depth=True, optimizer="adam")
    assert torch.allclose(three.params, p.detach(), atol=1e-7, rtol=0)
    assert torch.equal(three.params[:, d], p0[:, d])
    # Adam's moments are per entry: one sample refined alone follows the same path as in the batch
    alone = refine_params(hme, p0[1:2], target[1:2], K[1:2], S, steps=3, gamma=0.02, hold_depth=True, optimizer="adam")
    assert torch.allclose(alone.params, three.params[1:2], atol=1e-6, rtol=0)
    # at the recipe's T and step it reaches much closer to the known 2D joints than Eq. 6 does
    rec = REFINEMENTS["adam"]
    adam = refine_params(hme, p0, target, K, S, steps=rec["refine_steps"], gamma=rec["refine_gamma"],
                         hold_depth=True, optimizer="adam")
    eq6 = refine_params(hme, p0, target, K, S, steps=50, gamma=0.01, hold_depth=True)
    before, a, e = px(p0), px(adam.params), px(eq6.params)
    assert adam.energy.shape == (101, 4) and (adam.energy[-1] < adam.energy[0]).all()
    assert (a < 0.5 * e).all() and (a < 0.3 * before).all(), (before, e, a)
    with pytest.raises(ValueError, match="optimizer"):
        refine_params(hme, p0, target, K, S, optimizer="lbfgs")


def test_lm_refinement_reaches_the_known_joints_in_few_iterations_and_holds_depth():
    """optimizer="lm": Levenberg-Marquardt on the same energy (plus the proximal term) gets closer in
    8 iterations than Adam in 100, holds the depth entry to the bit, and each sample is independent."""
    hme, p0, target, K, S = _known_hand()
    d = hme.layout.depth_index

    def px(p):
        return (project(hme.decode(p, K, S).joints, K) - target).norm(dim=-1).mean(-1)

    rec = REFINEMENTS["lm"]
    lm = refine_params(hme, p0, target, K, S, steps=rec["refine_steps"], hold_depth=True, optimizer="lm", prox=1e-5)
    adam = refine_params(hme, p0, target, K, S, steps=100, gamma=0.02, hold_depth=True, optimizer="adam")
    before, a, m = px(p0), px(adam.params), px(lm.params)
    assert lm.energy.shape == (2, 4) and (lm.energy[1] < lm.energy[0]).all()
    assert (m < a).all() and (m < 0.1 * before).all(), (before, a, m)
    assert torch.equal(lm.params[:, d], p0[:, d])
    alone = refine_params(hme, p0[2:3], target[2:3], K[2:3], S, steps=8, hold_depth=True, optimizer="lm", prox=1e-5)
    # (float32 kernels round differently at another batch size; the finite differences amplify it)
    assert torch.allclose(alone.params, lm.params[2:3], atol=2e-3, rtol=0)
    # the proximal term keeps p near p(0): a heavy weight barely moves it
    stiff = refine_params(hme, p0, target, K, S, steps=8, hold_depth=True, optimizer="lm", prox=100.0)
    assert (stiff.params - p0).abs().max() < 0.2 * (lm.params - p0).abs().max()
    with pytest.raises(ValueError, match="refine_prox"):
        DAPoseConfig(refine_prox=-1.0)




def test_lm_articulation_prox_holds_the_fingers_and_moves_the_rest():
    """prox_articulation weighs the proximal term on the articulation and shape entries only: equal
    to the plain term when it equals prox, a near-hold of those entries when large (while the
    rotation and camera still reduce the energy), and checked for bad values."""
    hme, p0, target, K, S = _known_hand()
    lay = hme.layout
    fingers = slice(lay.rotation, lay.rotation + lay.articulation + lay.shape)
    kw = dict(steps=8, hold_depth=True, optimizer="lm")
    plain = refine_params(hme, p0, target, K, S, prox=1e-3, **kw)
    same = refine_params(hme, p0, target, K, S, prox=1e-3, prox_articulation=1e-3, **kw)
    assert torch.equal(plain.params, same.params)
    held = refine_params(hme, p0, target, K, S, prox=1e-3, prox_articulation=1e6, **kw)
    moved = (plain.params - p0)[:, fingers].abs().max()
    assert (held.params - p0)[:, fingers].abs().max() < 1e-3 * moved
    assert (held.params - p0)[:, :lay.rotation].abs().max() > 0.05  # the hand still turns
    assert (held.energy[1] < held.energy[0]).all() and (plain.energy[1] <= held.energy[1]).all()
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="prox_articulation"):
            refine_params(hme, p0, target, K, S, prox_articulation=bad, **kw)
        with pytest.raises(ValueError, match="refine_prox_articulation"):
            DAPoseConfig(refine_prox_articulation=bad)
    # the named recipe: plain lm but for the fingers' weight
    lmf, lm = REFINEMENTS["lm-fingers"], REFINEMENTS["lm"]
    assert lmf.keys() == lm.keys() and {k for k in lm if lm[k] != lmf[k]} == {"refine_prox_articulation"}
def test_confidence_weights():
    c = torch.tensor([[2.0, 1.0, 0.0] + [1.0] * 18, [-1.0] * 21, [0.5] * 20 + [-3.0]])
    w = refine_weights(c)
    assert torch.allclose(w.mean(-1), torch.ones(3))
    assert torch.allclose(w[0, :3], torch.tensor([2.0, 1.0, 0.0]) * 21 / 21.0)
    assert torch.equal(w[1], torch.ones(21))  # no positive peak: uniform
    assert w[2, -1] == 0 and torch.allclose(w[2, :20], torch.full((20,), 21 / 20))
    hme, p0, target, K, S = _known_hand(B=2)
    # weights scale each joint's term of the energy
    ww = torch.rand(2, 21, generator=torch.Generator().manual_seed(0))
    uv = project(hme.decode(p0, K, S).joints, K)
    want = (ww * ((uv - target) / S).pow(2).sum(-1)).sum(-1)
    assert torch.allclose(reprojection_energy(hme, p0, target, K, S, ww), want, atol=1e-7)
    for bad in (ww[:, :20], ww.clone().fill_(float("nan")), -ww):
        with pytest.raises(ValueError, match="weights"):
            refine_params(hme, p0, target, K, S, steps=1, weights=bad)


@pytest.mark.parametrize("rotation", ["axis_angle", "6d"])
def test_rotated_starts_turn_the_hand_about_the_anchor_joint(rotation):
    cfg = DAPoseConfig(rotation=rotation)
    hme = DAPoseNet(cfg).hme
    B, S = 3, 64
    K = intrinsics_from_fov(40.0, (S, S)).repeat(B, 1, 1)
    g = torch.Generator().manual_seed(3)
    p = 0.3 * torch.randn(B, hme.layout.dim, generator=g, dtype=torch.float64)
    hme = hme.double()
    Q = cube_rotations(torch.float64)
    starts = rotated_starts(hme, p, Q)
    assert starts.shape == (B, 24, hme.layout.dim)
    n = hme.layout.rotation
    assert torch.equal(starts[..., n:], p[:, None, n:].expand(B, 24, -1))  # articulation, shape, camera kept
    with torch.no_grad():
        J = hme.decode(p, K, S).joints
        for h in (0, 1, 9, 23):
            Jh = hme.decode(starts[:, h], K, S).joints
            anchor = J[:, ANCHOR_JOINT:ANCHOR_JOINT + 1]
            want = anchor + (J - anchor) @ Q[h].T
            assert torch.allclose(Jh, want, atol=1e-9), (h, (Jh - want).abs().max())
    with pytest.raises(ValueError, match="rotations"):
        rotated_starts(hme, p, Q[:, :2])


def test_multistart_refinement_undoes_a_flipped_rotation():
    """A start 180 degrees off: one start stays in a wrong minimum; 24 starts include the turn that undoes
    it (its own inverse) and keep it, with the least final energy, on the same path as refined alone."""
    hme, p0, target, K, S = _known_hand(B=3)
    Q = cube_rotations(torch.float64)
    flip = 20  # a 180-degree turn
    assert torch.allclose(matrix_to_axis_angle(Q[flip]).norm(), torch.tensor(torch.pi, dtype=torch.float64))
    bad = rotated_starts(hme, p0, Q[flip:flip + 1])[:, 0]
    rec = dict(steps=100, gamma=0.02, hold_depth=True, optimizer="adam")
    one = refine_params(hme, bad, target, K, S, **rec)
    many = refine_params(hme, bad, target, K, S, starts=24, **rec)
    assert torch.equal(one.start, torch.zeros(3, dtype=torch.long)) and many.params.shape == (3, 61)
    assert torch.equal(many.start, torch.full((3,), flip)), many.start
    assert many.energy.shape == (101, 3) and (many.energy[-1] < 0.1 * one.energy[-1]).all(), (one.energy[-1], many.energy[-1])
    undone = rotated_starts(hme, bad, Q[flip:flip + 1])[:, 0]
    alone = refine_params(hme, undone, target, K, S, **rec)
    assert torch.allclose(many.params, alone.params, atol=1e-5, rtol=0)
    assert torch.allclose(many.energy, alone.energy, atol=1e-7, rtol=1e-4)
    # kept: the least final energy of the 24 (refined here outside refine_params, as one batch)
    all24 = rotated_starts(hme, bad, Q).reshape(72, -1)
    each = refine_params(hme, all24, target.repeat_interleave(24, 0), K.repeat_interleave(24, 0), S, **rec)
    assert torch.equal(each.energy[-1].view(3, 24).argmin(1), many.start)
    for bad_n in (0, 25):
        with pytest.raises(ValueError, match="starts"):
            refine_params(hme, p0, target, K, S, starts=bad_n)


def test_refinement_settings_are_validated():
    with pytest.raises(ValueError, match="refine_starts"):
        DAPoseConfig(refine_starts=0)
    with pytest.raises(ValueError, match="refine_optimizer"):
        DAPoseConfig(refine_optimizer="sgd")
    assert DAPoseConfig().refine_optimizer == "gd" and not DAPoseConfig().refine_confidence  # the paper's Eq. 6
    for rec in REFINEMENTS.values():
        DAPoseConfig(**rec)  # every recipe is a valid config
    assert len({frozenset(rec) for rec in REFINEMENTS.values()}) == 1  # and sets the same fields
    from hoikit.pipelines.da_pose import PRESETS

    # the trained cpu preset refines with Adam; the paper preset keeps Eq. 6
    cpu, paper = PRESETS["cpu"]["pipeline"].replace(), PRESETS["paper"]["pipeline"].replace()
    assert all(getattr(cpu, k) == v for k, v in REFINEMENTS["adam"].items())
    assert all(getattr(paper, k) == v for k, v in REFINEMENTS["eq6"].items())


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
    net.cfg = cfg.replace(**{**REFINEMENTS["adam"], "refine_steps": 3})
    adam = infer(net, x, K)
    assert torch.equal(adam.params[:, d], adam.params_init[:, d]) and adam.energy.shape == (4, 2)
    assert torch.allclose(adam.params_init, pred.params_init) and not torch.allclose(adam.params, held.params)
    net.cfg = cfg.replace(**{**REFINEMENTS["adam24"], "refine_steps": 3})
    many = infer(net, x, K)  # start 0 is adam's own path, so the kept start ends no higher
    assert many.energy.shape == (4, 2) and (many.energy[-1] <= adam.energy[-1] * (1 + 1e-5)).all()
    net.cfg = cfg
    plain = infer(net, x, K, refine=False)
    assert torch.equal(plain.params, plain.params_init) and plain.energy.shape == (1, 2)
    assert torch.allclose(plain.params_init, pred.params_init)
