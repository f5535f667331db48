"""Evaluation of Baek et al. (CVPR 2020) as in their Fig. 4: 3D PCK over 20-50 mm and its AUC, 2D
PCK over 0-30 px, mean joint errors, fingertip-only variants, for the full model, without test-time
refinement and for the initial mesh estimate (the x' path), binned by occlusion level.

:func:`evaluate_predictions` is the pure metric function (arrays in, numbers out) the CLI
(``hoikit eval da-pose``) and the reproduction scripts share; :func:`run_evaluation` runs Sec. 3.5
inference over a dataset and calls it; :func:`net_from_checkpoint` rebuilds the network from a
``hoikit.train`` checkpoint dict (the pipeline does not import the trainer: pass it the dict that
``hoikit.train.load_checkpoint`` returns).

Variants (the legend of Fig. 4): ``refined`` (the full model, Eq. 6 refinement), ``no_refine``
(p(0), "wo/ test refine."), ``init_mesh`` (the mesh m estimated from x, "init. mesh est."); and,
not in the paper, ``init_refined``: the x path's p refined (the same recipe) on the heatmaps of x,
without the GAN. Every estimator has that output, the hand-only baseline included, so it is the
fair baseline for a comparison of refined outputs.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from ...geometry.camera import project, unproject
from ...metrics.pose import (
    FINGERTIP_JOINTS, THRESHOLDS_2D_0_30_PX, THRESHOLDS_3D_20_50_MM, auc, pck_curve, per_joint_errors, rotation_error_deg,
)
from .._config import config_from_dict
from .config import DAPoseConfig
from .model import DAPoseNet
from .refine import infer, refine_to_heatmaps

__all__ = [
    "VARIANTS", "UNREFINED_VARIANTS", "OCCLUSION_BINS", "PCK_MM", "PCK_PX", "joint_metrics", "occlusion_levels", "evaluate_predictions",
    "DAPoseEvaluation", "EvalDataset", "EvalRun", "run_evaluation", "config_from_checkpoint", "net_from_checkpoint",
    "SUMMARY_ROWS", "metric_table", "occlusion_table", "parameter_spread", "procrustes_error_mm", "without_articulation",
]

#: Variant names, best expected first.
VARIANTS = ("refined", "no_refine", "init_mesh", "init_refined")
#: Variants without the refinement.
UNREFINED_VARIANTS = ("no_refine", "init_mesh")
#: Occlusion bin edges (fraction of the hand's silhouette hidden): [0, .1), [.1, .3), [.3, .6), [.6, 1].
OCCLUSION_BINS = (0.0, 0.1, 0.3, 0.6, 1.0)
#: 3D PCK thresholds reported as single numbers, mm.
PCK_MM = (20.0, 30.0, 40.0, 50.0)
#: 2D PCK thresholds reported as single numbers, pixels.
PCK_PX = (5.0, 10.0, 20.0, 30.0)


def _arr(x: Any, name: str, shape_tail: tuple[int, ...], n: int | None = None) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().double().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or tuple(a.shape[1:]) != shape_tail or (n is not None and a.shape[0] != n):
        want = f"({n if n is not None else 'N'}, {', '.join(map(str, shape_tail))})"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a


def _block(err: np.ndarray, thresholds: np.ndarray, points: Sequence[float], unit: str, prefix: str,
           mean_key: str, auc_key: str, valid: np.ndarray) -> dict[str, float]:
    """Mean, PCK at ``points`` and AUC over ``thresholds`` of an (N, J) error array. As
    FreiHAND's EvalUtil (and :func:`hoikit.metrics.pose.mpjpe`), each joint is averaged over the
    samples where it is valid, then the joints are averaged."""
    curve = pck_curve(err, thresholds, visible=valid)
    counts = valid.sum(0)
    per_joint = np.where(valid, err, 0.0).sum(0)[counts > 0] / counts[counts > 0]
    out = {mean_key: float(per_joint.mean())}
    out.update({f"{prefix}_{p:g}{unit}": float(pck_curve(err, np.array([p]), visible=valid)[0]) for p in points})
    out[auc_key] = auc(curve, thresholds)
    return out


def procrustes_error_mm(pred3d: np.ndarray, gt3d: np.ndarray, valid: np.ndarray) -> float:
    """Mean Procrustes-aligned joint error (mm) over the valid joints of the samples with at least
    three of them (each sample's similarity fit uses its valid joints).

    Args:
        pred3d, gt3d: (N, 21, 3) joints, metres.
        valid: (N, 21) bool.
    """
    fit = valid.sum(1) >= 3
    if not fit.any():
        return math.nan
    e = per_joint_errors(pred3d[fit], gt3d[fit], align="procrustes", visible=valid[fit])
    return float(np.nanmean(np.where(valid[fit], e, np.nan)))


def joint_metrics(pred3d: Any, gt3d: Any, pred2d: Any = None, gt2d: Any = None, valid: Any = None,
                  pck_mm: Sequence[float] = PCK_MM, pck_px: Sequence[float] = PCK_PX,
                  thresholds_3d: Any = THRESHOLDS_3D_20_50_MM, thresholds_2d: Any = THRESHOLDS_2D_0_30_PX) -> dict[str, float]:
    """Joint metrics of one set of predictions (all joints and the five fingertips).

    Args:
        pred3d, gt3d: (N, 21, 3) joints, metres, camera frame, hoikit order.
        pred2d, gt2d: optional (N, 21, 2) joints, pixels.
        valid: optional (N, 21) bool, the annotated joints (default: all).
        pck_mm, pck_px: thresholds whose PCK is reported as a number.
        thresholds_3d, thresholds_2d: the curves the AUCs integrate (default: Zimmermann & Brox's
            20-50 mm and 0-30 px, as Baek et al.'s Fig. 4).

    Returns:
        ``{name: value}``: ``mpjpe_mm`` (absolute camera-frame error), ``mpjpe_root_mm``
        (root-relative, wrist aligned), ``pck3d_{t}mm`` and ``auc3d_20_50`` (absolute),
        ``pck3d_root_{t}mm`` and ``auc3d_root_20_50`` (root-relative), the same with ``_tips``
        (fingertips only: ``mpjpe_tips_mm``, ``pck3d_tips_{t}mm``, ...), and with 2D inputs
        ``err2d_px``, ``pck2d_{t}px``, ``auc2d_0_30`` and their ``_tips`` forms. PCK and AUC are
        fractions in [0, 1]; errors in mm or pixels as named.

    Raises:
        ValueError: shapes that disagree, NaN or inf at valid joints, or no valid joint.
    """
    p3 = _arr(pred3d, "pred3d", (21, 3))
    n = p3.shape[0]
    if n == 0:
        raise ValueError("no samples to evaluate (pred3d has shape (0, 21, 3))")
    g3 = _arr(gt3d, "gt3d", (21, 3), n)
    v = np.ones((n, 21), bool) if valid is None else np.asarray(valid, bool)
    if v.shape != (n, 21):
        raise ValueError(f"valid must have shape ({n}, 21), got {v.shape}")
    if not v.any():
        raise ValueError("valid marks no joint: nothing to evaluate")
    t3, t2 = np.asarray(thresholds_3d, np.float64), np.asarray(thresholds_2d, np.float64)
    tips = list(FINGERTIP_JOINTS)
    out: dict[str, float] = {}
    root_ok = v[:, 0]  # root-relative errors need the wrist: samples without it are left out of those
    for align, tag in (("none", ""), ("root", "_root")):
        keep = root_ok if align == "root" else np.ones(n, bool)
        err = np.full((n, 21), np.nan)
        if keep.any():
            err[keep] = per_joint_errors(p3[keep], g3[keep], align=align, visible=v[keep])
        vk = v & keep[:, None]
        for sub, name in ((slice(None), ""), (tips, "_tips")):
            keys = (f"pck3d{tag}{name}", f"mpjpe{tag}{name}_mm", f"auc3d{tag}{name}_20_50")
            if vk[:, sub].any():
                out.update(_block(err[:, sub], t3, pck_mm, "mm", *keys, vk[:, sub]))
            else:  # nothing to score (e.g. no annotated wrist): NaN, null in JSON
                out.update({keys[1]: math.nan, **{f"{keys[0]}_{p:g}mm": math.nan for p in pck_mm}, keys[2]: math.nan})
    # articulation vs orientation: the error after a similarity fit, and the angle of that fit's rotation
    fit = v.sum(1) >= 3
    if fit.any():
        out["mpjpe_pa_mm"] = procrustes_error_mm(p3, g3, v)
        out["rot_err_median_deg"] = float(np.median(rotation_error_deg(p3[fit], g3[fit], visible=v[fit])))
    else:
        out["mpjpe_pa_mm"] = out["rot_err_median_deg"] = math.nan
    if (pred2d is None) != (gt2d is None):
        raise ValueError("pass both pred2d and gt2d, or neither")
    if pred2d is not None:
        p2, g2 = _arr(pred2d, "pred2d", (21, 2), n), _arr(gt2d, "gt2d", (21, 2), n)
        if not v.any():
            raise ValueError("valid marks no joint: nothing to evaluate")
        err = per_joint_errors(p2, g2, visible=v, unit_scale=1.0)
        for sub, name in ((slice(None), ""), (tips, "_tips")):
            out.update(_block(err[:, sub], t2, pck_px, "px", f"pck2d{name}", f"err2d{name}_px", f"auc2d{name}_0_30", v[:, sub]))
    return out


def occlusion_levels(mask_hand: Any, mask_hand_full: Any) -> np.ndarray:
    """(N,) hidden fraction of each hand, ``1 - visible / full`` pixels, in [0, 1].

    Args:
        mask_hand: (N, H, W) or (N, 1, H, W) visible hand pixels.
        mask_hand_full: same shape, the unoccluded silhouette (the hand-only render).

    Returns:
        (N,) float64; NaN where the full silhouette is empty (no hand in the image).
    """
    def flat(m, name):
        if isinstance(m, torch.Tensor):
            m = m.detach().cpu().numpy()
        a = np.asarray(m)
        if a.ndim == 4 and a.shape[1] == 1:
            a = a[:, 0]
        if a.ndim != 3:
            raise ValueError(f"{name} must be (N, H, W) or (N, 1, H, W), got {a.shape}")
        return (a > 0.5).reshape(len(a), -1)

    vis, full = flat(mask_hand, "mask_hand"), flat(mask_hand_full, "mask_hand_full")
    if vis.shape != full.shape:
        raise ValueError(f"mask_hand {vis.shape} and mask_hand_full {full.shape} must have the same shape")
    nf = full.sum(1).astype(np.float64)
    nv = (vis & full).sum(1).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        occ = 1.0 - nv / nf
    return np.where(nf > 0, np.clip(occ, 0.0, 1.0), np.nan)


def _bin_label(lo: float, hi: float, last: bool) -> str:
    return f"[{lo:.2f}, {hi:.2f}{']' if last else ')'}"


@dataclass
class DAPoseEvaluation:
    """Result of :func:`evaluate_predictions`.

    Attributes:
        samples: number of evaluated samples.
        metrics: ``{variant: joint_metrics(...)}``.
        by_occlusion: one entry per bin: ``{"bin", "lo", "hi", "count", "metrics": {variant: ...} or None}``.
        curves: ``{variant: {"pck3d": (T,) list, "pck2d": (T',) list}}`` (absolute 3D, all joints).
        thresholds: ``{"pck3d": mm list, "pck2d": px list}``.
        unbinned: samples without an occlusion level (no masks, or an empty silhouette).
    """

    samples: int
    metrics: dict[str, dict[str, float]]
    by_occlusion: list[dict[str, Any]] = field(default_factory=list)
    curves: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    thresholds: dict[str, list[float]] = field(default_factory=dict)
    unbinned: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (non-finite numbers become None)."""
        def clean(o):
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, (list, tuple)):
                return [clean(v) for v in o]
            if isinstance(o, (float, np.floating)):
                return float(o) if math.isfinite(float(o)) else None
            if isinstance(o, np.integer):
                return int(o)
            return o

        return clean(dataclasses.asdict(self))


def evaluate_predictions(gt3d: Any, pred3d: Mapping[str, Any], gt2d: Any = None, pred2d: Mapping[str, Any] | None = None,
                         occlusion: Any = None, valid: Any = None, bins: Sequence[float] = OCCLUSION_BINS,
                         **metric_kw) -> DAPoseEvaluation:
    """Fig. 4's metrics for each variant, overall and per occlusion bin.

    Args:
        gt3d: (N, 21, 3) ground-truth joints, metres.
        pred3d: ``{variant: (N, 21, 3)}``, e.g. ``{"refined": ..., "no_refine": ..., "init_mesh": ...}``.
        gt2d: optional (N, 21, 2) ground-truth 2D joints, pixels.
        pred2d: ``{variant: (N, 21, 2)}`` (needed with ``gt2d``; the variants of ``pred3d``).
        occlusion: optional (N,) hidden fraction per sample (:func:`occlusion_levels`); NaN = unknown.
        valid: optional (N, 21) annotated joints.
        bins: increasing occlusion bin edges; the last bin is closed.
        **metric_kw: passed to :func:`joint_metrics` (``pck_mm``, ``pck_px``, thresholds).

    Returns:
        :class:`DAPoseEvaluation`.
    """
    if not pred3d:
        raise ValueError("pred3d must name at least one variant")
    g3 = _arr(gt3d, "gt3d", (21, 3))
    n = len(g3)
    p3 = {k: _arr(v, f"pred3d[{k!r}]", (21, 3), n) for k, v in pred3d.items()}
    p2 = None
    if gt2d is not None:
        if pred2d is None or set(pred2d) != set(pred3d):
            raise ValueError(f"with gt2d, pred2d must hold the variants of pred3d {sorted(pred3d)}, got "
                             f"{sorted(pred2d) if pred2d else None}")
        g2 = _arr(gt2d, "gt2d", (21, 2), n)
        p2 = {k: _arr(v, f"pred2d[{k!r}]", (21, 2), n) for k, v in pred2d.items()}
    v = None if valid is None else np.asarray(valid, bool)
    if v is not None and v.shape != (n, 21):
        raise ValueError(f"valid must have shape ({n}, 21), got {v.shape}")
    edges = [float(b) for b in bins]
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError(f"bins must be at least two increasing edges, got {list(bins)}")

    def metrics_of(sel: np.ndarray) -> dict[str, dict[str, float]]:
        return {k: joint_metrics(p3[k][sel], g3[sel], None if p2 is None else p2[k][sel], None if p2 is None else g2[sel],
                                 None if v is None else v[sel], **metric_kw) for k in p3}

    everything = np.ones(n, bool)
    res = DAPoseEvaluation(samples=n, metrics=metrics_of(everything))
    t3 = np.asarray(metric_kw.get("thresholds_3d", THRESHOLDS_3D_20_50_MM), np.float64)
    t2 = np.asarray(metric_kw.get("thresholds_2d", THRESHOLDS_2D_0_30_PX), np.float64)
    res.thresholds = {"pck3d": t3.tolist(), **({"pck2d": t2.tolist()} if p2 is not None else {})}
    for k in p3:
        e3 = per_joint_errors(p3[k], g3, visible=v)
        c = {"pck3d": np.asarray(pck_curve(e3, t3, visible=v)).tolist()}
        if p2 is not None:
            c["pck2d"] = np.asarray(pck_curve(per_joint_errors(p2[k], g2, visible=v, unit_scale=1.0), t2, visible=v)).tolist()
        res.curves[k] = c
    if occlusion is not None:
        occ = np.asarray(occlusion, np.float64).reshape(-1)
        if occ.shape != (n,):
            raise ValueError(f"occlusion must have shape ({n},), got {occ.shape}")
        known = np.isfinite(occ)
        res.unbinned = int((~known).sum())
        for i, (lo, hi) in enumerate(zip(edges, edges[1:])):
            last = i == len(edges) - 2
            sel = known & (occ >= lo) & ((occ <= hi) if last else (occ < hi))
            res.by_occlusion.append({"bin": _bin_label(lo, hi, last), "lo": lo, "hi": hi, "count": int(sel.sum()),
                                     "metrics": metrics_of(sel) if sel.any() else None})
    else:
        res.unbinned = n
    return res


# ----------------------------------------------------------------------------- checkpoints
def config_from_checkpoint(ckpt: Mapping[str, Any]) -> DAPoseConfig:
    """The :class:`DAPoseConfig` stored in a ``hoikit.train`` checkpoint dict.

    Raises:
        ValueError: not a da_pose checkpoint (another pipeline's config, or none).
    """
    try:
        cfg = json.loads(ckpt["config"]) if isinstance(ckpt.get("config"), str) else ckpt.get("config")
        pc = cfg["pipeline"]
    except (KeyError, TypeError, ValueError, AttributeError):
        raise ValueError("the checkpoint holds no pipeline config: not a checkpoint of `hoikit train da-pose`") from None
    cls = pc.get("_class", "") if isinstance(pc, dict) else ""
    if not cls.endswith("DAPoseConfig"):
        raise ValueError(f"the checkpoint is not a da_pose model: its pipeline config is {cls or type(pc).__name__!r}, "
                         "expected DAPoseConfig (train one with `hoikit train da-pose`)")
    return config_from_dict(DAPoseConfig, pc)


def net_from_checkpoint(ckpt: Mapping[str, Any], device: str | torch.device = "cpu") -> DAPoseNet:
    """The trained :class:`DAPoseNet` (eval mode) of a ``hoikit.train`` checkpoint dict.

    Raises:
        ValueError: not a da_pose checkpoint, or weights that do not fit the stored config.
    """
    cfg = config_from_checkpoint(ckpt)
    state = (ckpt.get("modules") or {}).get("net")
    if state is None:
        raise ValueError(f"the checkpoint has no 'net' module (modules: {sorted(ckpt.get('modules') or {})})")
    net = DAPoseNet(cfg)
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"the checkpoint's weights do not fit its config: {str(e).splitlines()[0]}") from e
    return net.to(device).eval()


# ----------------------------------------------------------------------------- running
class EvalDataset(torch.utils.data.Dataset):
    """Labelled samples for evaluation from one or more dataset folders (``DIR`` or
    ``"hoi=DIR,hand=DIR"``; the domain names are ignored: every sample with joints is scored).

    Each sample is a dict: rgb, K, joints_2d, joints_3d, and when the folder has them mask_hand,
    mask_hand_full (paired data), joints_valid. Folders of hand-only scenes (no object field) use
    mask_hand as the full silhouette: nothing occludes those hands, occlusion 0.

    Images at another size than the model's (converted real datasets: FreiHAND 224, RHD 320, ...)
    are cropped to the square around their labelled 2D joints (:func:`hoikit.data.transforms.joints_box`,
    the training crops' framing) and resized (:func:`~hoikit.data.transforms.crop_sample`); such
    samples also carry ``K_full`` and ``joints_2d_full``, so that 2D metrics stay in the dataset's pixels.

    Args:
        spec: the folder(s).
        image_size: the model's input side.
        crop: ``"auto"`` (crop the samples whose size differs), ``"joints"`` (crop every sample around
            its joints, as benchmark crops around the ground-truth hand do) or ``"none"`` (refuse
            another size).
        context: crop side over the joints' box's longer side.

    Raises:
        ValueError: a folder without joints, with multi-view samples, or (``crop="none"``) made at
            another image size.
    """

    def __init__(self, spec: str, image_size: int, crop: str = "auto", context: float | None = None):
        from ...data import HOIDataset, read_manifest
        from .data import parse_data_spec

        from ...data.transforms import JOINTS_CONTEXT

        self.image_size, self.crop = int(image_size), crop
        self.context = JOINTS_CONTEXT if context is None else float(context)
        self.parts, self.lengths = [], []
        for _, root in parse_data_spec(str(spec)):
            m = read_manifest(root)
            conf, have = m.get("config") or {}, set(m.get("fields") or ())
            if (conf.get("num_views") or 1) != 1:
                raise ValueError(f"{root} holds multi-view samples ({conf['num_views']} views); eval da-pose takes single-view crops")
            if crop not in ("auto", "joints", "none"):
                raise ValueError(f"crop must be 'auto', 'joints' or 'none', got {crop!r}")
            if crop == "none" and conf.get("image_size") not in (None, image_size):
                raise ValueError(f"{root} holds {conf['image_size']}x{conf['image_size']} images but the model takes "
                                 f"{image_size}x{image_size}; generate it with --set image_size={image_size}")
            if have and not {"joints_3d", "joints_2d"} <= have:
                raise ValueError(f"{root} has no joint labels (fields: {sorted(have)}); eval da-pose needs a preset with "
                                 "joints (hoi, paired, hand-only)")
            want = ["rgb", "K", "joints_2d", "joints_3d"] + [f for f in ("mask_hand", "mask_hand_full", "joints_valid") if f in have]
            ds = HOIDataset(root, fields=want)
            self.parts.append((ds, "mask_hand" in have and "mask_hand_full" not in have and "mask_object" not in have))
            self.lengths.append(len(ds))
        self.offsets = np.cumsum([0] + self.lengths)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        k = int(np.searchsorted(self.offsets, i, side="right") - 1)
        ds, hand_only = self.parts[k]
        d = ds[int(i - self.offsets[k])].to_dict()
        out = {key: d[key] for key in ("rgb", "K", "joints_2d", "joints_3d", "mask_hand", "mask_hand_full", "joints_valid") if key in d}
        if hand_only and "mask_hand" in out:
            out["mask_hand_full"] = out["mask_hand"]
        if any(key not in out for key in ("joints_2d", "joints_3d")):
            raise ValueError(f"sample {i} of {ds.root} has no joints")
        S = self.image_size
        if self.crop == "joints" or out["rgb"].shape[:2] != (S, S):
            if self.crop == "none":
                raise ValueError(f"sample {i} of {ds.root} is {out['rgb'].shape[1]}x{out['rgb'].shape[0]} but the model takes "
                                 f"{S}x{S}; use crop='auto' (eval: --crop auto) to crop it around its joints")
            from ...data.transforms import crop_sample, joints_box

            out = crop_sample(out, joints_box(out["joints_2d"], out.get("joints_valid"), self.context), S)
        return out


def _collate(samples: list[dict]) -> dict[str, torch.Tensor]:
    out = {}
    for k in samples[0]:
        if not all(k in s for s in samples):
            continue
        a = np.stack([np.asarray(s[k]) for s in samples])
        t = torch.from_numpy(a)
        if k == "rgb":
            t = t.permute(0, 3, 1, 2).float() / 255.0
        elif t.is_floating_point() or t.dtype == torch.uint8:
            t = t.float()
        out[k] = t
    return out


@dataclass
class EvalRun:
    """Result of :func:`run_evaluation`.

    Attributes:
        evaluation: the metrics.
        arrays: per-sample arrays (numpy): ``gt3d``, ``gt2d``, ``K``, ``pred3d_<variant>``,
            ``pred2d_<variant>``, ``params_<variant>`` (N, P), ``noart3d_<variant>`` (the joints of
            those parameters with the articulation at 0, :func:`without_articulation`), ``occlusion`` (when known),
            ``energy`` (Eq. 6 energy at the start and the end, (N, 2)).
        examples: the first ``keep`` samples' inputs and predictions for a report: ``rgb`` (k, 3, S, S)
            and the :class:`~hoikit.pipelines.da_pose.refine.DAPosePrediction` fields as tensors.
        seconds: wall time of the inference calls (data loading excluded).
    """

    evaluation: DAPoseEvaluation
    arrays: dict[str, np.ndarray]
    examples: dict[str, torch.Tensor]
    seconds: float

    def per_sample(self) -> dict[str, Any]:
        """Per-sample scores for paired comparisons of two models on the same set
        (:func:`hoikit.metrics.paired_difference`): ``{variant: {"mpjpe_mm": [N], "mpjpe_root_mm":
        [N], "mpjpe_pa_mm": [N]}}`` (mean over the sample's annotated joints; None where it has none,
        root-relative needs the wrist, Procrustes three joints) and ``occlusion`` ([N] hidden
        fraction, None where unknown)."""
        a = self.arrays
        valid = a.get("valid")
        out: dict[str, Any] = {}
        for k in a:
            if not k.startswith("pred3d_"):
                continue
            v = k[len("pred3d_"):]
            row = {}
            n = len(a[k])
            vis = np.ones((n, 21), bool) if valid is None else np.asarray(valid, bool)
            for name, align in (("mpjpe_mm", "none"), ("mpjpe_root_mm", "root"), ("mpjpe_pa_mm", "procrustes")):
                # root-relative needs the wrist; a similarity fit needs three joints
                keep = {"root": vis[:, 0], "procrustes": vis.sum(1) >= 3}.get(align, np.ones(n, bool))
                e = np.full((n, 21), np.nan)
                if keep.any():
                    e[keep] = per_joint_errors(a[k][keep], a["gt3d"][keep], align, visible=vis[keep])
                e = np.where(vis, e, np.nan)
                ok = np.isfinite(e)
                m = np.where(ok.any(1), np.where(ok, e, 0.0).sum(1) / np.maximum(ok.sum(1), 1), np.nan)
                row[name] = [float(x) if math.isfinite(x) else None for x in m]
            out[v] = row
        if "occlusion" in a:
            out["occlusion"] = [float(x) if math.isfinite(x) else None for x in a["occlusion"]]
        return out


def crop_to_frame_pixels(uv: torch.Tensor, K_crop: torch.Tensor, K_frame: torch.Tensor) -> torch.Tensor:
    """(B, J, 2) pixels of a crop (intrinsics ``K_crop`` (B, 3, 3)) -> the same rays' pixels under
    ``K_frame`` (a crop changes only K: same camera centre and axes)."""
    K_crop = K_crop.to(uv.dtype)
    rays = unproject(uv, torch.ones_like(uv[..., 0]), K_crop)
    return project(rays, K_frame.to(K_crop))


def _peak_error_px(peaks: np.ndarray, gt2d: np.ndarray, valid: np.ndarray | None = None) -> dict[str, float]:
    """Mean and median 2D error (pixels) of heatmap peaks (N, 21, 2) against the labels, over valid joints."""
    e = per_joint_errors(peaks, gt2d, visible=valid, unit_scale=1.0)
    e = e[np.isfinite(e)]
    return {"err2d_heatmaps_x_px": float(e.mean()), "err2d_heatmaps_x_median_px": float(np.median(e))}


def parameter_spread(params: Any, layout) -> dict[str, float]:
    """Plausibility of predicted hands: the mean square of the articulation entries of p (radians^2
    about the mean pose, for axis_angle) and of its shape coefficients, over samples and entries.

    Joint errors do not show a mesh that is no hand: 21 joints can sit near their labels on a hand
    stretched by shape coefficients of +-15. For scale, the data engine's grasps have an
    articulation mean square of about 0.07 rad^2 and its shapes beta ~ N(0, 1), i.e. about 1.

    Args:
        params: (N, P) parameter vectors.
        layout: the network's :class:`~hoikit.pipelines.da_pose.model.ParamLayout`.

    Returns:
        ``{"param_articulation_ms": float, "param_shape_ms": float}`` (NaN for an empty part).
    """
    p = torch.as_tensor(np.asarray(params, dtype=np.float64))
    _, art, beta, _ = layout.split(p)
    ms = lambda t: float(t.pow(2).mean()) if t.numel() else float("nan")  # noqa: E731
    return {"param_articulation_ms": ms(art), "param_shape_ms": ms(beta)}


def without_articulation(params: torch.Tensor, layout) -> torch.Tensor:
    """``params`` (B, P) with the articulation entries set to 0, i.e. the mean pose's fingers on the
    same rotation, shape and camera: the reference that :data:`SUMMARY_ROWS`' "Procrustes-aligned
    error, mean-pose fingers" scores, so that a model's articulation can be told from none."""
    out = params.clone()
    out[:, layout.rotation: layout.rotation + layout.articulation] = 0
    return out


def run_evaluation(net: DAPoseNet, dataset, batch_size: int = 8, refine: bool = True, keep: int = 0,
                   progress=None, **metric_kw) -> EvalRun:
    """Sec. 3.5 inference over ``dataset`` (an :class:`EvalDataset` or any dataset of such dicts),
    then :func:`evaluate_predictions`.

    Args:
        net: the network (put in eval mode here).
        dataset: samples with rgb, K, joints_2d, joints_3d and optionally mask_hand / mask_hand_full / joints_valid.
        batch_size: crops per forward pass.
        refine: run the refinement (the ``refined`` and ``init_refined`` variants); without it only ``no_refine`` and ``init_mesh``.
        keep: number of leading samples whose inputs and predictions are returned for a report.
        progress: optional callable ``progress(done, total)``.
        **metric_kw: passed to :func:`joint_metrics`.
    """
    import time

    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if len(dataset) == 0:
        raise ValueError("the evaluation set is empty")
    net.eval()
    dev = next(net.parameters()).device
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=_collate)
    variants = VARIANTS if refine else UNREFINED_VARIANTS
    acc: dict[str, list] = {}
    kept: dict[str, list] = {}
    n_kept, done, seconds = 0, 0, 0.0
    for b in loader:
        rgb, K = b["rgb"].to(dev), b["K"].to(dev)
        t0 = time.perf_counter()
        pred = infer(net, rgb, K, refine=refine)
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        seconds += time.perf_counter() - t0
        j3 = {"refined": pred.joints, "no_refine": pred.joints_norefine, "init_mesh": pred.joints_x}
        pv = {"refined": pred.params, "no_refine": pred.params_init, "init_mesh": pred.params_x}
        if refine:
            px = refine_to_heatmaps(net, pred.params_x, pred.heatmap_joints_x, pred.heatmap_confidence_x, K).params
            with torch.no_grad():
                j3["init_refined"], pv["init_refined"] = net.hme.decode(px, K, net.cfg.image_size).joints, px
        # 2D metrics in the dataset's own pixels: a crop only changed K (same camera centre and axes)
        K2d = b.get("K_full", b["K"])
        rows = {"gt3d": b["joints_3d"], "gt2d": b.get("joints_2d_full", b["joints_2d"]), "K": K2d,
                "energy": torch.stack([pred.energy[0], pred.energy[-1]], -1),
                "peaks2d_x": crop_to_frame_pixels(pred.heatmap_joints_x, K, K2d)}
        with torch.no_grad():
            for v in variants:
                rows[f"pred3d_{v}"] = j3[v]
                rows[f"pred2d_{v}"] = project(j3[v], K2d.to(j3[v]))
                rows[f"params_{v}"] = pv[v]
                rows[f"noart3d_{v}"] = net.hme.decode(without_articulation(pv[v], net.hme.layout), K,
                                                           net.cfg.image_size).joints
        B = rgb.shape[0]
        rows["occlusion"] = (torch.from_numpy(occlusion_levels(b["mask_hand"], b["mask_hand_full"]))
                             if "mask_hand" in b and "mask_hand_full" in b else torch.full((B,), float("nan")))
        rows["valid"] = b["joints_valid"].bool() if "joints_valid" in b else torch.ones(B, 21, dtype=torch.bool)
        for k, t in rows.items():
            acc.setdefault(k, []).append(t.detach().cpu())
        if n_kept < keep:
            m = min(keep - n_kept, rgb.shape[0])
            kept.setdefault("rgb", []).append(rgb[:m].cpu())
            kept.setdefault("gt2d", []).append(b["joints_2d"][:m])
            for f in dataclasses.fields(pred):
                t = getattr(pred, f.name)
                kept.setdefault(f.name, []).append((t[:, :m] if f.name == "energy" else t[:m]).cpu())
            n_kept += m
        done += rgb.shape[0]
        if progress is not None:
            progress(done, len(dataset))
    arrays = {k: torch.cat(v).double().numpy() if k != "valid" else torch.cat(v).numpy() for k, v in acc.items()}
    if not np.isfinite(arrays["occlusion"]).any():  # no masks to tell
        arrays.pop("occlusion")
    ev = evaluate_predictions(arrays["gt3d"], {v: arrays[f"pred3d_{v}"] for v in variants}, arrays["gt2d"],
                              {v: arrays[f"pred2d_{v}"] for v in variants}, occlusion=arrays.get("occlusion"),
                              valid=arrays.get("valid"), **metric_kw)
    valid = arrays.get("valid", np.ones(arrays["gt3d"].shape[:2], bool))
    # g_FPE's own 2D estimate: the sub-pixel peaks of h (x's heatmaps), the same for every variant
    peak_err = _peak_error_px(arrays["peaks2d_x"], arrays["gt2d"], valid=arrays.get("valid"))
    for v in variants:  # how far p is from any hand the data engine makes (not joint metrics)
        ev.metrics[v].update(peak_err)
        ev.metrics[v].update(parameter_spread(arrays[f"params_{v}"], net.hme.layout))
        # does the articulation help? the same hands with the mean pose's fingers, after Procrustes
        ev.metrics[v]["mpjpe_pa_no_articulation_mm"] = procrustes_error_mm(arrays[f"noart3d_{v}"], arrays["gt3d"], valid)
    examples = {k: torch.cat(v, 1 if k == "energy" else 0) for k, v in kept.items()}
    return EvalRun(evaluation=ev, arrays=arrays, examples=examples, seconds=seconds)



#: Rows of the summary table (:func:`metric_table`): (metric key, label).
SUMMARY_ROWS = (
    ("mpjpe_mm", "mean joint error (mm)"), ("mpjpe_root_mm", "root-relative error (mm)"),
    ("mpjpe_pa_mm", "Procrustes-aligned error (mm)"), ("rot_err_median_deg", "global rotation error, median (deg)"),
    ("pck3d_20mm", "3D PCK @ 20 mm"), ("pck3d_30mm", "3D PCK @ 30 mm"), ("pck3d_40mm", "3D PCK @ 40 mm"),
    ("pck3d_50mm", "3D PCK @ 50 mm"), ("auc3d_20_50", "3D AUC 20-50 mm"), ("auc3d_root_20_50", "3D AUC 20-50 mm, root-rel."),
    ("mpjpe_tips_mm", "fingertip error (mm)"), ("mpjpe_root_tips_mm", "fingertip root-rel. error (mm)"),
    ("auc3d_tips_20_50", "fingertip 3D AUC 20-50 mm"), ("err2d_px", "2D error (px)"), ("pck2d_10px", "2D PCK @ 10 px"),
    ("auc2d_0_30", "2D AUC 0-30 px"), ("err2d_tips_px", "fingertip 2D error (px)"), ("auc2d_tips_0_30", "fingertip 2D AUC 0-30 px"),
    ("err2d_heatmaps_x_px", "2D error of the heatmap peaks of x (px)"),
    ("err2d_heatmaps_x_median_px", "the same, median (px)"),
    ("mpjpe_pa_no_articulation_mm", "Procrustes-aligned error, mean-pose fingers (mm)"),
    ("param_articulation_ms", "articulation mean square (rad^2; data ~0.07)"),
    ("param_shape_ms", "shape coefficients mean square (data ~1)"),
)


def metric_table(evaluation: DAPoseEvaluation | Mapping[str, Any], rows: Sequence[tuple[str, str]] = SUMMARY_ROWS
                 ) -> tuple[list[str], list[list[Any]]]:
    """``(header, rows)`` of the summary table: one row per metric, one column per variant."""
    d = evaluation.to_dict() if isinstance(evaluation, DAPoseEvaluation) else evaluation
    variants = list(d["metrics"])
    body = [[label] + [d["metrics"][v].get(key) for v in variants] for key, label in rows
            if any(key in d["metrics"][v] for v in variants)]
    return ["metric"] + variants, body


def occlusion_table(evaluation: DAPoseEvaluation | Mapping[str, Any], key: str = "mpjpe_mm") -> tuple[list[str], list[list[Any]]]:
    """``(header, rows)``: one row per occlusion bin (count, then ``key`` per variant)."""
    d = evaluation.to_dict() if isinstance(evaluation, DAPoseEvaluation) else evaluation
    variants = list(d["metrics"])
    body = [[b["bin"], b["count"]] + [(b["metrics"] or {}).get(v, {}).get(key) for v in variants] for b in d["by_occlusion"]]
    return ["occlusion", "samples"] + [f"{v} {key}" for v in variants], body
