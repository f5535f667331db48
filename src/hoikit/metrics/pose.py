"""Hand pose metrics: joint errors under the benchmark alignments, PCK curves and their AUC.

Every function takes torch tensors or numpy arrays. Joint positions are in metres, in hoikit's
keypoint order (wrist; thumb CMC, MCP, IP, tip; index MCP, PIP, DIP, tip; middle; ring; little);
errors are reported in millimetres (``unit_scale=1000``). Array outputs follow the type, floating
dtype and device of ``pred`` (of ``errors`` for :func:`pck_curve`); the maths runs in float64.

Protocols reproduced:

* FreiHAND / HO3D challenge evaluation (``align_w_scale``, ``align_sc_tr`` and ``EvalUtil`` of the
  official ``eval.py``): Procrustes and scale-translation alignment, PCK per joint averaged over
  joints, AUC normalised by the threshold range; 100 thresholds in 0..50 mm. DexYCB's pose
  evaluation uses the same PCK/AUC rule and range.
* Zimmermann & Brox, "Learning to Estimate 3D Hand Pose from Single RGB Images" (ICCV 2017;
  Baek et al., CVPR 2020, Fig. 4): 3D PCK over 20..50 mm on STB, 2D PCK over 0..30 px.
* Dexter-Object / Ego-Dexter annotate only the five fingertips: pass ``joints=FINGERTIP_JOINTS``
  (and ``visible`` for occluded tips).
"""

from __future__ import annotations

from typing import Sequence, Union

import numpy as np
import torch
from torch import Tensor

from ..geometry import kabsch_umeyama, orthogonal_procrustes
from ..hand.joints import FINGERTIPS

__all__ = [
    "ALIGNMENTS",
    "FINGERTIP_JOINTS",
    "THRESHOLDS_3D_0_50_MM",
    "THRESHOLDS_3D_20_50_MM",
    "THRESHOLDS_2D_0_30_PX",
    "procrustes_align",
    "rotation_error_deg",
    "align_prediction",
    "per_joint_errors",
    "mpjpe",
    "pck_curve",
    "auc",
]

ArrayLike = Union[Tensor, np.ndarray]

#: Alignment names accepted by :func:`mpjpe`, :func:`per_joint_errors`, :func:`align_prediction`.
ALIGNMENTS: tuple[str, ...] = ("none", "root", "scale_translation", "procrustes")
#: Fingertips (thumb, index, middle, ring, little) in hoikit's order; the joints Dexter-Object and
#: Ego-Dexter annotate.
FINGERTIP_JOINTS: tuple[int, ...] = tuple(FINGERTIPS)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


#: FreiHAND / HO3D / DexYCB: ``np.linspace(0, 50, 100)`` mm (``EvalUtil.get_measures(0, 0.05, 100)``).
THRESHOLDS_3D_0_50_MM: np.ndarray = _frozen(np.linspace(0.0, 50.0, 100))
#: Zimmermann & Brox's STB curve (Baek et al., Fig. 4): their script evaluates
#: ``np.linspace(0, 50, 20)`` mm and keeps the part from index 8 on, i.e. 12 thresholds from
#: 21.05 mm to 50 mm; the "AUC 20-50 mm" every follow-up compares against is computed on these.
THRESHOLDS_3D_20_50_MM: np.ndarray = _frozen(np.linspace(0.0, 50.0, 20)[8:])
#: Zimmermann & Brox 2D PCK: ``np.linspace(0, 30, 20)`` pixels.
THRESHOLDS_2D_0_30_PX: np.ndarray = _frozen(np.linspace(0.0, 30.0, 20))

# The official ``align_w_scale`` adds this to both Frobenius norms (metres).
_EPS = 1e-8


# ----------------------------------------------------------------------------- input handling
def _as_f64(x, name: str, device=None) -> Tensor:
    if isinstance(x, Tensor):
        t = x
    else:
        try:
            a = np.asarray(x, dtype=np.float64)
            t = torch.as_tensor(a if a.flags.writeable else a.copy())
        except (TypeError, ValueError) as e:
            raise ValueError(f"{name} must be a tensor or a numeric array, got {type(x).__name__}") from e
    if device is not None:
        t = t.to(device)
    return t.to(torch.float64)


def _wrap(t: Tensor, like):
    """Return ``t`` as the type of ``like`` (tensor on its device / ndarray) with its float dtype."""
    if isinstance(like, Tensor):
        return t.to(like.dtype if like.is_floating_point() else torch.float64)
    dtype = np.asarray(like).dtype
    return t.detach().cpu().numpy().astype(dtype if np.issubdtype(dtype, np.floating) else np.float64)


def _mask(visible, shape: tuple[int, ...], device, what: str = "pred.shape[:-1]") -> Tensor:
    if visible is None:
        return torch.ones(shape, dtype=torch.bool, device=device)
    v = visible if isinstance(visible, Tensor) else torch.as_tensor(np.array(visible))
    if tuple(v.shape) != tuple(shape):
        raise ValueError(f"visible must have shape {tuple(shape)} ({what}), got {tuple(v.shape)}")
    return (v != 0).to(device)


def _prepare(pred, gt, visible):
    """Validate and return float64 ``(B, J, D)`` pred, gt, a ``(B, J)`` mask, and whether batched."""
    p = _as_f64(pred, "pred")
    g = _as_f64(gt, "gt", device=p.device)
    if p.ndim not in (2, 3) or p.shape[-1] not in (2, 3):
        raise ValueError(f"pred must have shape (B, J, 3) or (J, 3) (2-D points: (..., 2)), got {tuple(p.shape)}")
    if g.shape != p.shape:
        raise ValueError(f"gt must have the same shape as pred {tuple(p.shape)}, got {tuple(g.shape)}")
    if p.shape[-2] == 0:
        raise ValueError(f"pred has no joints: shape {tuple(p.shape)}")
    vis = _mask(visible, tuple(p.shape[:-1]), p.device)
    batched = p.ndim == 3
    if not batched:
        p, g, vis = p[None], g[None], vis[None]
    for name, x in (("pred", p), ("gt", g)):
        bad = vis & ~torch.isfinite(x).all(-1)
        if bad.any():
            b, j = (int(i) for i in bad.nonzero()[0])
            raise ValueError(
                f"{name} contains NaN or inf at {int(bad.sum())} visible joint(s) (first: sample {b}, joint {j}); "
                "mark missing joints with `visible`"
            )
    p = torch.where(torch.isfinite(p), p, torch.zeros_like(p))
    g = torch.where(torch.isfinite(g), g, torch.zeros_like(g))
    return p, g, vis, batched


def _check_index(i: int, J: int, name: str) -> int:
    if not isinstance(i, (int, np.integer)) or not 0 <= int(i) < J:
        raise ValueError(f"{name} must be a joint index in [0, {J}), got {i!r}")
    return int(i)


def _require_visible(vis: Tensor, idx: Sequence[int], align: str) -> None:
    missing = ~vis[:, list(idx)].all(-1)
    if missing.any():
        raise ValueError(
            f"align={align!r} needs joints {tuple(idx)} visible in every sample; "
            f"{int(missing.sum())} sample(s) lack them (first: sample {int(missing.nonzero()[0, 0])})"
        )


# ----------------------------------------------------------------------------- alignment
def _procrustes(p: Tensor, g: Tensor, vis: Tensor, allow_reflection: bool) -> Tensor:
    """Batched FreiHAND/HO3D ``align_w_scale`` on the visible joints; float64 ``(B, J, D)``."""
    w = vis[..., None].to(p.dtype)
    n = w.sum(-2, keepdim=True).clamp_min(1.0)
    mu_p, mu_g = (p * w).sum(-2, keepdim=True) / n, (g * w).sum(-2, keepdim=True) / n
    pc, gc = p - mu_p, (g - mu_g) * w
    s_p = (pc * w).flatten(1).norm(dim=-1)[:, None, None] + _EPS
    s_g = gc.flatten(1).norm(dim=-1)[:, None, None] + _EPS
    # the rotation of the unit-norm point sets (Kabsch / Umeyama), applied with the optimal scale,
    # then G's norm and mean
    R, scale = orthogonal_procrustes(pc / s_p, gc / s_g, w[..., 0], allow_reflection)
    return (pc / s_p) @ R.transpose(-1, -2) * (scale[:, None, None] * s_g) + mu_g


def _align(p: Tensor, g: Tensor, vis: Tensor, align: str, root: int, ref_bone, allow_reflection: bool) -> Tensor:
    if align not in ALIGNMENTS:
        raise ValueError(f"unknown align {align!r}; choose one of {ALIGNMENTS}")
    J = p.shape[-2]
    root = _check_index(root, J, "root")
    if align == "none":
        return p
    if align == "root":
        _require_visible(vis, (root,), align)
        return p - p[:, root : root + 1] + g[:, root : root + 1]
    if align == "scale_translation":
        if len(ref_bone) != 2:
            raise ValueError(f"ref_bone must be a pair of joint indices, got {ref_bone!r}")
        i, j = (_check_index(k, J, "ref_bone") for k in ref_bone)
        _require_visible(vis, (i, j, root), align)
        lp = (p[:, j] - p[:, i]).norm(dim=-1)
        lg = (g[:, j] - g[:, i]).norm(dim=-1)
        # HO3D's align_sc_tr skips the division when the predicted bone has zero length
        ratio = torch.where(lp > 0, lg / torch.where(lp > 0, lp, torch.ones_like(lp)), lg)
        return (p - p[:, root : root + 1]) * ratio[:, None, None] + g[:, root : root + 1]
    return _procrustes(p, g, vis, allow_reflection)


def procrustes_align(pred: ArrayLike, gt: ArrayLike, allow_reflection: bool = False, visible=None) -> ArrayLike:
    """Similarity-align ``pred`` onto ``gt`` as the FreiHAND / HO3D evaluation does.

    ``align_w_scale`` of the official FreiHAND and HO3D ``eval.py``: centre both point sets on
    their mean, divide each by its Frobenius norm (plus 1e-8), solve the orthogonal Procrustes
    problem by SVD, rescale by the optimal scale (the sum of singular values), then restore the
    ground truth's norm and mean. Only ``visible`` joints enter the fit; all joints are moved.

    Reflections: the official code calls ``scipy.linalg.orthogonal_procrustes``, which may return
    an improper matrix (det -1), i.e. it can mirror the prediction; ``allow_reflection=True``
    reproduces it exactly. The default ``False`` restricts the fit to rotations (Kabsch/Umeyama
    sign fix); both give the same result whenever the best orthogonal fit is a rotation, as it is
    for any plausible hand prediction.

    Args:
        pred: (B, J, 3) or (J, 3) predicted joints (metres; 2-D points (..., 2) work too).
        gt: same shape, ground truth.
        allow_reflection: allow an improper orthogonal matrix (mirroring), as the official code.
        visible: optional (B, J) or (J,) bool mask of the joints used for the fit.

    Returns:
        The aligned prediction, same shape, type, dtype and device as ``pred`` (differentiable for
        tensors).
    """
    p, g, vis, batched = _prepare(pred, gt, visible)
    out = _procrustes(p, g, vis, allow_reflection)
    return _wrap(out if batched else out[0], pred)


def rotation_error_deg(pred: ArrayLike, gt: ArrayLike, visible=None) -> ArrayLike:
    """Global orientation error: the angle of the rotation that best aligns the centred ``pred`` to
    the centred ``gt`` (the rotation of :func:`procrustes_align`'s fit, reflections excluded).

    It separates how wrongly a skeleton is turned from how wrongly it is articulated (which the
    Procrustes-aligned error measures); translation and scale do not change it.

    Args:
        pred: (B, J, 3) or (J, 3) predicted joints.
        gt: same shape, ground truth.
        visible: optional (B, J) or (J,) bool mask of the joints used for the fit.

    Returns:
        (B,) or () angles in degrees, in [0, 180], same type as ``pred``.
    """
    p, g, vis, batched = _prepare(pred, gt, visible)
    if p.shape[-1] != 3:
        raise ValueError(f"rotation_error_deg needs 3-D joints, got (..., {p.shape[-1]})")
    Q = kabsch_umeyama(p, g, weights=vis).rotation  # p @ Q.T ~ g, up to the translation
    # atan2(sin, cos) rather than arccos(cos): arccos loses half the digits near 0 (1e-6 deg for an
    # exact fit), the sine from the skew part is exact there and the cosine is exact near 180
    cos = (Q.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    A = Q - Q.transpose(-1, -2)
    sin = 0.5 * torch.stack([A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]], -1).norm(dim=-1)
    ang = torch.rad2deg(torch.atan2(sin, cos))
    return _wrap(ang if batched else ang[0], pred)


def align_prediction(
    pred: ArrayLike, gt: ArrayLike, align: str = "procrustes", *, visible=None, root: int = 0,
    ref_bone: tuple[int, int] = (0, 9), allow_reflection: bool = False,
) -> ArrayLike:
    """Apply one of :data:`ALIGNMENTS` to ``pred`` (see :func:`per_joint_errors` for each rule).

    Args:
        pred: (B, J, 3) or (J, 3) predicted joints, metres.
        gt: same shape, ground truth.
        align: "none", "root", "scale_translation" or "procrustes".
        visible: optional (B, J) or (J,) mask of annotated joints (used for fitting).
        root: root joint index (wrist, 0) for "root" and "scale_translation".
        ref_bone: reference bone (i, j) for "scale_translation" (default wrist -> middle MCP).
        allow_reflection: for "procrustes", see :func:`procrustes_align`.

    Returns:
        Aligned prediction, same shape, type and dtype as ``pred``, metres.
    """
    p, g, vis, batched = _prepare(pred, gt, visible)
    out = _align(p, g, vis, align, root, ref_bone, allow_reflection)
    return _wrap(out if batched else out[0], pred)


# ----------------------------------------------------------------------------- joint errors
def _errors(pred, gt, align, visible, root, ref_bone, allow_reflection, joints, unit_scale):
    p, g, vis, batched = _prepare(pred, gt, visible)
    err = (_align(p, g, vis, align, root, ref_bone, allow_reflection) - g).norm(dim=-1) * unit_scale
    err = err.masked_fill(~vis, float("nan"))
    if joints is not None:
        idx = [_check_index(j, p.shape[-2], "joints") for j in (joints.tolist() if hasattr(joints, "tolist") else joints)]
        if not idx:
            raise ValueError("joints must name at least one joint, got an empty sequence")
        err, vis = err[:, idx], vis[:, idx]
    return err, vis, batched


def per_joint_errors(
    pred: ArrayLike, gt: ArrayLike, align: str = "none", *, visible=None, root: int = 0,
    ref_bone: tuple[int, int] = (0, 9), allow_reflection: bool = False, joints: Sequence[int] | None = None,
    unit_scale: float = 1000.0,
) -> ArrayLike:
    """Euclidean error of every joint after alignment, in millimetres.

    Alignments (fitted per sample on the visible joints, then the error is taken on ``joints``):

    * ``"none"``: absolute camera-space error.
    * ``"root"``: root-relative; both skeletons translated so their ``root`` joint (wrist) coincides.
    * ``"scale_translation"``: HO3D's ``align_sc_tr``: the prediction is scaled by
      ``|gt[j] - gt[i]| / |pred[j] - pred[i]|`` for ``ref_bone = (i, j)`` (default wrist -> middle
      MCP, joints 0 and 9 in hoikit's order; joints 0 and 4 in HO3D's MANO order) and translated so
      its root lands on the ground-truth root. No rotation.
    * ``"procrustes"``: similarity (rotation, scale, translation), see :func:`procrustes_align`.

    Args:
        pred: (B, J, 3) or (J, 3) predicted joints, metres (2-D points (..., 2) are accepted, e.g.
            pixels with ``unit_scale=1``).
        gt: same shape, ground truth.
        align: one of :data:`ALIGNMENTS`.
        visible: optional (B, J) or (J,) mask of annotated joints; NaN/inf is allowed only where it
            is False.
        root: root joint index for "root" / "scale_translation" (0, the wrist).
        ref_bone: joint pair whose length sets the scale for "scale_translation".
        allow_reflection: let "procrustes" mirror the prediction (as the official code can).
        joints: optional subset of joint indices to report, e.g. :data:`FINGERTIP_JOINTS`.
        unit_scale: factor from input units to reported units (1000: metres -> mm).

    Returns:
        (B, J') or (J',) errors in mm (``J'`` = number of reported joints), NaN where not visible;
        same type, dtype and device as ``pred``.
    """
    err, _, batched = _errors(pred, gt, align, visible, root, ref_bone, allow_reflection, joints, unit_scale)
    return _wrap(err if batched else err[0], pred)


def mpjpe(
    pred: ArrayLike, gt: ArrayLike, align: str = "none", *, visible=None, root: int = 0,
    ref_bone: tuple[int, int] = (0, 9), allow_reflection: bool = False, joints: Sequence[int] | None = None,
    reduce: bool | str = True, unit_scale: float = 1000.0,
):
    """Mean per-joint position error, in millimetres (FreiHAND / HO3D / DexYCB "mean EPE").

    The reduction follows FreiHAND's ``EvalUtil``: each joint's error is averaged over the samples
    where it is visible, and these per-joint means are averaged over the joints that are visible
    at least once. Without a mask this is the plain mean over all samples and joints. Alignment
    rules and arguments as in :func:`per_joint_errors`.

    Args:
        pred: (B, J, 3) or (J, 3) predicted joints, metres.
        gt: same shape, ground truth, metres.
        align: "none", "root", "scale_translation" or "procrustes".
        visible, root, ref_bone, allow_reflection, joints, unit_scale: see :func:`per_joint_errors`.
        reduce: ``True`` / ``"mean"``: float, the mean EPE above. ``"median"``: float, EvalUtil's
            median EPE (per-joint median over samples, averaged over joints). ``"joint"``: (J',)
            per-joint means. ``"sample"``: (B,) per-sample means over visible joints (0-d for
            unbatched input). ``False`` / ``"none"``: the (B, J') errors of :func:`per_joint_errors`.

    Returns:
        A Python float, or an array as described for ``reduce`` (type of ``pred``; NaN where
        nothing was visible), mm.
    """
    modes = (True, False, "mean", "median", "joint", "sample", "none")
    if not any(reduce is m or (isinstance(reduce, str) and reduce == m) for m in modes):
        raise ValueError(f"unknown reduce {reduce!r}; choose one of {modes}")
    err, vis, batched = _errors(pred, gt, align, visible, root, ref_bone, allow_reflection, joints, unit_scale)
    if reduce is False or reduce == "none":
        return _wrap(err if batched else err[0], pred)
    if reduce == "sample":
        out = err.nansum(-1) / vis.sum(-1)  # 0 / 0 -> NaN where no joint is visible
        return _wrap(out if batched else out[0], pred)
    counts = vis.sum(0)
    per_joint = err.nansum(0) / counts
    if reduce == "joint":
        return _wrap(per_joint, pred)
    if not (counts > 0).any():
        raise ValueError("no visible joint: the mean error is undefined")
    if reduce == "median":  # numpy's median (mean of the two middle values), as EvalUtil
        e = err.detach().cpu().numpy()[:, (counts > 0).cpu().numpy()]
        return float(np.mean(np.nanmedian(e, axis=0)))
    return float(per_joint[counts > 0].mean())


# ----------------------------------------------------------------------------- PCK / AUC
def _thresholds(thresholds, device) -> Tensor:
    t = _as_f64(thresholds, "thresholds", device=device)
    if t.ndim != 1 or t.numel() == 0 or not torch.isfinite(t).all():
        raise ValueError(f"thresholds must be a finite, non-empty 1-D array (T,), got shape {tuple(t.shape)}")
    return t


def pck_curve(errors: ArrayLike, thresholds: ArrayLike, visible=None) -> ArrayLike:
    """Percentage of correct keypoints at each threshold, FreiHAND / Zimmermann & Brox ``EvalUtil``.

    A joint is correct when its error is ``<=`` the threshold. The fraction is computed for each
    joint over the samples where it is visible, then averaged over the joints visible at least
    once (not over all visible entries: with a mask, joints weigh equally however often they are
    annotated).

    Args:
        errors: (N, J) errors (e.g. mm from :func:`per_joint_errors`, pixels for 2D PCK).
        thresholds: (T,) thresholds in the unit of ``errors``, e.g. :data:`THRESHOLDS_3D_0_50_MM`.
        visible: optional (N, J) mask; masked entries are excluded (and may be NaN).

    Returns:
        (T,) PCK values in [0, 1], same type as ``errors``.
    """
    e = _as_f64(errors, "errors")
    if e.ndim != 2:
        raise ValueError(f"errors must have shape (N, J), got {tuple(e.shape)}")
    t = _thresholds(thresholds, e.device)
    vis = _mask(visible, tuple(e.shape), e.device, what="errors.shape")
    if (vis & ~torch.isfinite(e)).any():
        raise ValueError("errors contain NaN or inf at visible entries; exclude them with `visible`")
    if (vis & (e < 0)).any():
        raise ValueError("errors must be non-negative distances")
    counts = vis.sum(0)
    keep = counts > 0
    if not keep.any():
        raise ValueError(f"no visible entry in errors of shape {tuple(e.shape)}")
    hits = torch.stack([((e <= ti) & vis).sum(0) for ti in t], dim=-1)  # (J, T)
    curve = (hits[keep].to(torch.float64) / counts[keep, None]).mean(0)
    return _wrap(curve, errors)


def auc(pck: ArrayLike, thresholds: ArrayLike) -> float:
    """Area under a PCK curve, trapezoid rule, normalised by the threshold range.

    ``trapz(pck, t) / (t[-1] - t[0])`` as FreiHAND's ``EvalUtil.get_measures`` and Zimmermann &
    Brox's ``calc_auc`` (which divide by ``trapz(ones, t)``, the same number). A perfect predictor
    scores 1. Averaging per-joint AUCs (as EvalUtil does) equals the AUC of the averaged curve.

    Args:
        pck: (T,) PCK values, e.g. from :func:`pck_curve`.
        thresholds: (T,) strictly increasing thresholds, T >= 2.

    Returns:
        AUC in [0, 1] as a float.
    """
    y = _as_f64(pck, "pck").detach().cpu()
    x = _thresholds(thresholds, "cpu")
    if y.shape != x.shape:
        raise ValueError(f"pck must have the shape of thresholds {tuple(x.shape)}, got {tuple(y.shape)}")
    if x.numel() < 2 or not (x[1:] > x[:-1]).all():
        raise ValueError(f"thresholds must be strictly increasing with at least 2 values, got {x.tolist()[:8]}")
    if not torch.isfinite(y).all():
        raise ValueError("pck contains NaN or inf")
    area = ((y[1:] + y[:-1]) * (x[1:] - x[:-1])).sum() / 2
    return float(area / (x[-1] - x[0]))
