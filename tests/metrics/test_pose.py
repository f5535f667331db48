import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import torch
from scipy.spatial.transform import Rotation

from hoikit.hand.joints import FINGERTIPS
from hoikit.metrics.pose import (
    ALIGNMENTS, FINGERTIP_JOINTS, THRESHOLDS_2D_0_30_PX, THRESHOLDS_3D_0_50_MM, THRESHOLDS_3D_20_50_MM,
    align_prediction, auc, mpjpe, pck_curve, per_joint_errors, procrustes_align,
)


def hands(n=4, seed=0):
    """Hand-sized random joints in metres, ~0.5 m in front of the camera."""
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.04, size=(n, 21, 3)) + np.array([0.0, 0.0, 0.5])


def similarity(x, seed):
    """Random rotation, scale in [0.5, 2] and translation applied to each sample of (B, J, 3)."""
    rng = np.random.default_rng(seed)
    out = np.empty_like(x)
    for b in range(len(x)):
        R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        out[b] = rng.uniform(0.5, 2.0) * x[b] @ R.T + rng.normal(scale=0.3, size=3)
    return out


# ----------------------------------------------------------------------------- slow references
def ref_kabsch(pred, gt):
    """Closed form with scipy's rotation fit (proper rotations only), one sample (J, 3)."""
    pc, gc = pred - pred.mean(0), gt - gt.mean(0)
    R, _ = Rotation.align_vectors(gc, pc)  # argmin_R sum |gc - R pc|^2
    rp = R.apply(pc)
    return np.sum(gc * rp) / np.sum(pc * pc) * rp + gt.mean(0)


def ref_optimise(pred, gt, starts=6):
    """Numerical least squares over (rotation vector, log scale, translation), best of several starts."""
    def residual(q):
        return (np.exp(q[3]) * Rotation.from_rotvec(q[:3]).apply(pred) + q[4:] - gt).ravel()

    rng = np.random.default_rng(1)
    best = None
    for _ in range(starts):
        q0 = np.concatenate([rng.normal(size=3), [0.0], gt.mean(0) - pred.mean(0)])
        r = scipy.optimize.least_squares(residual, q0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        best = r if best is None or r.cost < best.cost else best
    q = best.x
    return np.exp(q[3]) * Rotation.from_rotvec(q[:3]).apply(pred) + q[4:]


def ref_official_style(pred, gt):
    """The FreiHAND/HO3D recipe spelled out with scipy.linalg.orthogonal_procrustes (may reflect)."""
    mg, mp = gt.mean(0), pred.mean(0)
    g, p = gt - mg, pred - mp
    sg, sp = np.linalg.norm(g) + 1e-8, np.linalg.norm(p) + 1e-8
    R, s = scipy.linalg.orthogonal_procrustes(g / sg, p / sp)
    return (p / sp) @ R.T * s * sg + mg


# ----------------------------------------------------------------------------- MPJPE
def test_unit_translation_gives_5mm_and_0_after_root_alignment():
    gt = hands()
    pred = gt + np.array([0.003, 0.004, 0.0])
    assert mpjpe(pred, gt) == pytest.approx(5.0, abs=1e-9)
    assert mpjpe(pred, gt, align="root") == pytest.approx(0.0, abs=1e-9)
    e = per_joint_errors(pred, gt)
    assert e.shape == (4, 21) and np.allclose(e, 5.0, atol=1e-9)
    assert mpjpe(pred[0], gt[0]) == pytest.approx(5.0, abs=1e-9)  # unbatched (J, 3)


def test_root_alignment_uses_chosen_root():
    gt = hands(2)
    pred = gt.copy()
    pred[:, 5] += [0.0, 0.0, 0.021]  # only the index MCP is off
    assert mpjpe(pred, gt, align="root") == pytest.approx(21.0 / 21, abs=1e-9)
    assert mpjpe(pred, gt, align="root", root=5) == pytest.approx(21.0 * 20 / 21, abs=1e-9)


def test_procrustes_invariant_to_similarity_transform():
    gt = hands(5)
    pred = gt + np.random.default_rng(2).normal(scale=0.008, size=gt.shape)
    base = mpjpe(pred, gt, align="procrustes", reduce="sample")
    moved = mpjpe(similarity(pred, seed=3), gt, align="procrustes", reduce="sample")
    assert np.all(base > 1.0)
    np.testing.assert_allclose(moved, base, rtol=1e-6)
    assert mpjpe(similarity(gt, seed=4), gt, align="procrustes") == pytest.approx(0.0, abs=1e-4)


def test_procrustes_matches_slow_references():
    gt = hands(3, seed=5)
    pred = similarity(gt + np.random.default_rng(6).normal(scale=0.01, size=gt.shape), seed=7)
    ours = procrustes_align(pred, gt)
    # the official 1e-8 m added to both norms shifts the scale by ~1e-8 relative: a few nm here
    for b in range(3):
        np.testing.assert_allclose(ours[b], ref_kabsch(pred[b], gt[b]), atol=5e-8)
        np.testing.assert_allclose(ours[b], ref_optimise(pred[b], gt[b]), atol=1e-6)
        np.testing.assert_allclose(ours[b], ref_official_style(pred[b], gt[b]), atol=1e-12)
    err = np.linalg.norm(ours - gt, axis=-1).mean() * 1000
    assert mpjpe(pred, gt, align="procrustes") == pytest.approx(err, rel=1e-12)


def test_reflection_only_aligned_when_allowed():
    gt = hands(2, seed=8)
    mirrored = similarity(gt * np.array([-1.0, 1.0, 1.0]), seed=9)
    assert mpjpe(mirrored, gt, align="procrustes", allow_reflection=True) == pytest.approx(0.0, abs=1e-4)
    assert mpjpe(mirrored, gt, align="procrustes") > 10.0
    # allow_reflection=True is exactly the official (scipy orthogonal_procrustes) recipe
    np.testing.assert_allclose(
        procrustes_align(mirrored, gt, allow_reflection=True)[0], ref_official_style(mirrored[0], gt[0]), atol=1e-12
    )
    np.testing.assert_allclose(procrustes_align(mirrored, gt)[1], ref_kabsch(mirrored[1], gt[1]), atol=5e-8)


def test_scale_translation_recovers_scaled_and_shifted_prediction():
    gt = hands(3, seed=10)
    pred = gt * np.array([0.7, 1.3, 2.0])[:, None, None] + np.array([0.1, -0.2, 0.3])
    assert mpjpe(pred, gt, align="scale_translation") == pytest.approx(0.0, abs=1e-9)
    assert mpjpe(pred, gt, align="root") > 1.0
    # the scale comes from the wrist -> middle MCP bone only: stretching another bone is not undone
    bent = pred.copy()
    bent[:, 9] = bent[:, 0] + 2.0 * (bent[:, 9] - bent[:, 0])
    e = per_joint_errors(bent, gt, align="scale_translation")
    assert np.all(e[:, 0] < 1e-9) and np.all(e[:, 1:].mean(1) > 1.0)
    assert per_joint_errors(bent, gt, align="scale_translation", ref_bone=(0, 5))[:, 5].max() < 1e-9


def test_visibility_mask_excludes_joints_from_fit_and_score():
    gt = hands(2, seed=11)
    pred = similarity(gt, seed=12)
    vis = np.ones((2, 21), bool)
    vis[:, 7] = False
    pred[:, 7] += 1.0  # wildly wrong but not annotated
    gt_nan = gt.copy()
    gt_nan[:, 7] = np.nan  # missing annotations may be NaN
    assert mpjpe(pred, gt_nan, align="procrustes", visible=vis) == pytest.approx(0.0, abs=1e-4)
    assert mpjpe(pred, gt, align="procrustes") > 10.0
    assert np.isnan(per_joint_errors(pred, gt, visible=vis)[:, 7]).all()


def test_reduce_follows_evalutil_per_joint_averaging():
    gt = np.zeros((3, 2, 3))
    pred = gt.copy()
    pred[..., 0] = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]) / 1000
    vis = np.array([[1, 1], [1, 0], [1, 0]])
    assert mpjpe(pred, gt, visible=vis) == pytest.approx(2.5)  # (3 + 2) / 2, not 11 / 4
    np.testing.assert_allclose(mpjpe(pred, gt, visible=vis, reduce="joint"), [3.0, 2.0])
    np.testing.assert_allclose(mpjpe(pred, gt, visible=vis, reduce="sample"), [1.5, 3.0, 5.0])
    assert mpjpe(pred, gt, visible=vis, reduce="median") == pytest.approx(2.5)
    p4 = np.zeros((4, 1, 3))
    p4[:, 0, 0] = np.array([1.0, 2.0, 3.0, 10.0]) / 1000
    assert mpjpe(p4, np.zeros_like(p4), reduce="median") == pytest.approx(2.5)  # numpy median, not lower


def test_fingertip_subset():
    assert FINGERTIP_JOINTS == (4, 8, 12, 16, 20) == tuple(FINGERTIPS)
    gt = hands(2, seed=13)
    pred = gt.copy()
    pred[:, list(FINGERTIP_JOINTS)] += [0.0, 0.01, 0.0]
    assert mpjpe(pred, gt, joints=FINGERTIP_JOINTS) == pytest.approx(10.0, abs=1e-9)
    assert mpjpe(pred, gt) == pytest.approx(10.0 * 5 / 21, abs=1e-9)
    assert per_joint_errors(pred, gt, joints=FINGERTIP_JOINTS).shape == (2, 5)


def test_torch_and_numpy_agree_and_keep_types():
    gt = hands(3, seed=14)
    pred = gt + np.random.default_rng(15).normal(scale=0.01, size=gt.shape)
    for align in ALIGNMENTS:
        ref = mpjpe(pred, gt, align=align)
        assert isinstance(ref, float)
        assert mpjpe(torch.from_numpy(pred), torch.from_numpy(gt), align=align) == pytest.approx(ref, rel=1e-12)
    e = per_joint_errors(torch.from_numpy(pred).float(), torch.from_numpy(gt).float(), align="procrustes")
    assert isinstance(e, torch.Tensor) and e.dtype == torch.float32 and e.shape == (3, 21)
    a = align_prediction(pred.astype(np.float32), gt.astype(np.float32), "root")
    assert isinstance(a, np.ndarray) and a.dtype == np.float32


def test_procrustes_align_is_differentiable():
    gt = torch.from_numpy(hands(2, seed=16))
    pred = (gt + 0.01 * torch.randn_like(gt)).requires_grad_(True)
    aligned = procrustes_align(pred, gt)
    (aligned - gt).norm(dim=-1).mean().backward()
    assert pred.grad is not None and torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(pred=np.zeros((2, 21, 3)), gt=np.zeros((2, 20, 3))), r"same shape as pred \(2, 21, 3\), got \(2, 20, 3\)"),
        (dict(pred=np.zeros((2, 21, 4)), gt=np.zeros((2, 21, 4))), r"\(B, J, 3\) or \(J, 3\).*got \(2, 21, 4\)"),
        (dict(pred=np.zeros((1, 2, 21, 3)), gt=np.zeros((1, 2, 21, 3))), r"got \(1, 2, 21, 3\)"),
        (dict(pred=np.full((2, 21, 3), np.nan), gt=np.zeros((2, 21, 3))), "pred contains NaN"),
        (dict(pred=np.zeros((2, 21, 3)), gt=np.zeros((2, 21, 3)), align="umeyama"), "unknown align 'umeyama'"),
        (dict(pred=np.zeros((2, 21, 3)), gt=np.zeros((2, 21, 3)), visible=np.ones((2, 20))), r"visible must have shape \(2, 21\)"),
        (dict(pred=np.zeros((2, 21, 3)), gt=np.zeros((2, 21, 3)), align="root", root=21), r"root must be a joint index in \[0, 21\)"),
        (dict(pred=np.zeros((2, 21, 3)), gt=np.zeros((2, 21, 3)), joints=(4, 30)), "joints must be a joint index"),
        (dict(pred=np.zeros((2, 21, 3)), gt=np.zeros((2, 21, 3)), reduce="max"), "unknown reduce"),
        (dict(pred=np.zeros((1, 21, 3)), gt=np.zeros((1, 21, 3)), align="root", visible=np.arange(21)[None] > 0), "needs joints"),
    ],
)
def test_bad_pose_input_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mpjpe(**kwargs)


# ----------------------------------------------------------------------------- PCK / AUC
def test_pck_and_auc_hand_computed():
    errors = np.array([[1.0, 2.0], [3.0, 4.0]])
    t = np.array([0.0, 2.0, 4.0])
    np.testing.assert_allclose(pck_curve(errors, t), [0.0, 0.5, 1.0])
    # trapezoids: (0 + 0.5) / 2 * 2 + (0.5 + 1) / 2 * 2 = 2, over the range 4
    assert auc(pck_curve(errors, t), t) == pytest.approx(0.5)
    pt = pck_curve(torch.from_numpy(errors), t)
    assert isinstance(pt, torch.Tensor) and torch.allclose(pt, torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64))


def test_pck_visibility_averages_per_joint():
    errors = np.array([[1.0, 2.0], [3.0, np.nan], [5.0, 9.0]])
    vis = np.array([[1, 1], [1, 0], [1, 0]])
    # joint 0: {1, 3, 5} -> 1/3 within 2; joint 1: {2} -> 1; mean 2/3 (a flat count would give 1/2)
    np.testing.assert_allclose(pck_curve(errors, [2.0], visible=vis), [2.0 / 3.0])
    with pytest.raises(ValueError, match="NaN"):
        pck_curve(errors, [2.0])


def test_auc_perfect_predictor_and_presets():
    zeros = np.zeros((10, 21))
    for t in (THRESHOLDS_3D_0_50_MM, THRESHOLDS_3D_20_50_MM, THRESHOLDS_2D_0_30_PX):
        assert auc(pck_curve(zeros, t), t) == pytest.approx(1.0)
    assert THRESHOLDS_3D_0_50_MM.shape == (100,) and THRESHOLDS_3D_0_50_MM[[0, -1]].tolist() == [0.0, 50.0]
    assert len(THRESHOLDS_3D_20_50_MM) == 12 and THRESHOLDS_3D_20_50_MM[0] == pytest.approx(400 / 19)
    assert THRESHOLDS_3D_20_50_MM[-1] == 50.0 and THRESHOLDS_2D_0_30_PX[[0, -1]].tolist() == [0.0, 30.0]
    with pytest.raises(ValueError):
        THRESHOLDS_3D_0_50_MM[0] = 1.0  # presets are read-only


def test_auc_matches_brute_force_integration():
    rng = np.random.default_rng(17)
    errors = rng.gamma(2.0, 10.0, size=(50, 21))
    t = np.sort(rng.uniform(0.0, 50.0, size=9))
    pck = pck_curve(errors, t)
    manual = sum(0.5 * (pck[i] + pck[i + 1]) * (t[i + 1] - t[i]) for i in range(len(t) - 1)) / (t[-1] - t[0])
    assert auc(pck, t) == pytest.approx(manual, rel=1e-12)
    # a dense grid converges to the exact integral of the step-function PCK: 1 - mean(clip(e / 50, 0, 1))
    dense = np.linspace(0.0, 50.0, 5001)
    exact = 1.0 - np.mean(np.clip(errors / 50.0, 0.0, 1.0))
    assert auc(pck_curve(errors, dense), dense) == pytest.approx(exact, abs=2e-4)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: pck_curve(np.zeros(5), [1.0]), r"\(N, J\), got \(5,\)"),
        (lambda: pck_curve(np.zeros((2, 3)), [[1.0]]), "thresholds must be"),
        (lambda: pck_curve(np.zeros((2, 3)), [1.0], visible=np.zeros((2, 3))), "no visible entry"),
        (lambda: pck_curve(np.zeros((2, 3)), [1.0], visible=np.ones((3, 2))), r"visible must have shape \(2, 3\)"),
        (lambda: auc([0.0, 1.0], [0.0, 1.0, 2.0]), r"shape of thresholds \(3,\), got \(2,\)"),
        (lambda: auc([0.0, 1.0], [1.0, 1.0]), "strictly increasing"),
        (lambda: auc([np.nan, 1.0], [0.0, 1.0]), "NaN"),
    ],
)
def test_bad_pck_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_rotation_error_deg_recovers_a_known_rotation_and_ignores_translation_and_scale():
    from hoikit.metrics import rotation_error_deg

    rng = np.random.default_rng(0)
    gt = rng.normal(size=(4, 21, 3)) * 0.05
    angles = np.array([0.0, 30.0, 120.0, 179.0])
    axes = rng.normal(size=(4, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = Rotation.from_rotvec(axes * np.radians(angles)[:, None]).as_matrix()
    pred = 1.7 * np.einsum("bij,bkj->bki", R, gt) + np.array([0.1, -0.2, 0.5])
    err = rotation_error_deg(pred, gt)
    assert isinstance(err, np.ndarray) and err.shape == (4,)
    np.testing.assert_allclose(err, angles, atol=1e-9)  # arccos of the trace gave 1.2e-6 deg at 0 (CI)
    t = rotation_error_deg(torch.from_numpy(pred[1]).float(), torch.from_numpy(gt[1]).float())
    assert t.shape == () and abs(float(t) - 30.0) < 1e-2
    # hidden joints do not enter the fit: scrambling them changes nothing
    vis = np.ones((4, 21), bool)
    vis[:, :5] = False
    bad = pred.copy()
    bad[:, :5] = rng.normal(size=(4, 5, 3))
    np.testing.assert_allclose(rotation_error_deg(bad, gt, visible=vis), angles, atol=1e-6)
    with pytest.raises(ValueError, match="3-D joints"):
        rotation_error_deg(pred[..., :2], gt[..., :2])
