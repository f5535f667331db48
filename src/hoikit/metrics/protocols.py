"""Benchmark protocols: which metrics, alignments and thresholds each benchmark reports.

:func:`evaluate` takes predictions and ground truth as dicts of arrays (metres, hoikit's keypoint
order) and returns the numbers the benchmark's paper tables use, plus the PCK curves behind the AUCs.

Keys (all optional except ``joints``; a metric is reported when its keys are present on both sides):

* ``joints`` (N, 21, 3); ``visible`` (N, 21) in the ground truth;
* ``vertices`` (N, V, 3) and ``faces`` (F, 3): hand meshes;
* ``object_vertices`` (N, Vo, 3) and ``object_faces`` (Fo, 3): object meshes (one topology);
* ``object_center`` (N, 3), ``object_corners`` (N, 8, 3);
* ``joints_2d`` (N, 21, 2), pixels (``rhd``, ``do``, ``ed``).

Protocols:

* ``freihand`` (Zimmermann et al. 2019): Procrustes-aligned joint and vertex errors (PA-MPJPE,
  PA-MPVPE, mm) with reflections allowed as the official script does, AUC over 0..50 mm (100
  thresholds), vertex F-scores at 5 and 15 mm after similarity alignment.
* ``ho3d`` (Hampali et al. 2020): the FreiHAND set plus the scale-translation aligned joint error
  (ST-MPJPE) and its AUC.
* ``dexycb`` (Chao et al. 2021): root-relative and Procrustes joint errors with 0..50 mm AUCs; with
  meshes, the surface and contact metrics of the Sensors 2026 RGB-D paper below.
* ``stb`` (Zhang et al. 2017, as Zimmermann & Brox 2017 evaluate it; Baek et al., CVPR 2020, Fig. 4): root-relative
  joint error and the AUC over 20..50 mm.
* ``obman`` (Hasson et al. 2019; the AlignSDF/gSDF protocol of the Sensors 2026 RGB-D paper's Tables 2-4): hand joint
  error Eh (cm), hand Chamfer (cm^2) and F-scores Fh@1/Fh@5, object Chamfer and Fo@5/Fo@10, object
  centre error Eo and box-corner error (cm), contact ratio Cr (%), penetration depth Pd (cm),
  intersection volume Iv (cm^3).
* ``rhd`` (Zimmermann & Brox 2017, their RHD evaluation): root-relative joint error (mean and
  median, mm) and AUC over 20..50 mm on the joints RHD marks visible (``visible`` in ``gt``); with
  ``joints_2d`` (N, 21, 2) pixels on both sides, the 2D error (px) and the 2D PCK AUC over 0..30 px.
  The root is keypoint 0 (the wrist in hoikit's order; Zimmermann & Brox used the palm centre).
* ``do`` (Dexter+Object, Sridhar et al. 2016) and ``ed`` (EgoDexter, Mueller et al. 2017), the
  fingertip benchmarks of Baek et al.'s Fig. 4: only the five fingertips are annotated (``visible``
  marks the annotated ones, as ``hoikit.data.adapters`` writes them). 3D PCK over 0..100 mm and
  its AUC on the camera-space fingertip error (``tip_*``; GANerated / Iqbal et al. report absolute
  3D), the same after translating the prediction onto the annotated fingertips' centroid
  (``tip_ca_*``, for root-relative predictors), and with ``joints_2d`` the fingertip 2D error and
  2D PCK AUC over 0..30 px (``tip_*2d*``; Baek et al.'s Fig. 4(c) shows the 2D PCK on ED).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import contact as C
from . import mesh as M
from . import pose as P

__all__ = ["PROTOCOLS", "evaluate", "THRESHOLDS_3D_0_100_MM"]

PROTOCOLS: tuple[str, ...] = ("freihand", "ho3d", "dexycb", "stb", "obman", "rhd", "do", "ed")

#: 3D PCK thresholds of the fingertip benchmarks (DO, ED): 0..100 mm in 1 mm steps.
THRESHOLDS_3D_0_100_MM: np.ndarray = np.linspace(0.0, 100.0, 101)
THRESHOLDS_3D_0_100_MM.setflags(write=False)


def _get(d: dict, key: str):
    v = d.get(key)
    return None if v is None else np.asarray(v)


def _pose_block(out: dict, curves: dict, pred, gt, vis, align: str, name: str, thresholds, reflection: bool):
    err = P.per_joint_errors(pred, gt, align=align, visible=vis, allow_reflection=reflection)
    finite = np.isfinite(err)
    out[f"{name}_mm"] = float(np.mean(err[finite]))
    pck = P.pck_curve(np.nan_to_num(err, nan=0.0), thresholds, visible=finite)
    out[f"{name}_auc"] = P.auc(pck, thresholds)
    curves[name] = (np.asarray(thresholds, dtype=float), np.asarray(pck, dtype=float))


def _error_block(out: dict, curves: dict, err: np.ndarray, name: str, unit: str, thresholds,
                 median: bool = False) -> None:
    """Mean (and median) error and PCK AUC of (N, J) errors with NaN at the joints not evaluated."""
    finite = np.isfinite(err)
    if not finite.any():
        raise ValueError(f"no annotated joint to evaluate for {name!r} (every entry of `visible` is False)")
    out[f"{name}_{unit}"] = float(np.mean(err[finite]))
    if median:
        out[f"{name}_median_{unit}"] = float(np.median(err[finite]))
    pck = P.pck_curve(np.nan_to_num(err, nan=0.0), thresholds, visible=finite)
    out[f"{name}_auc"] = P.auc(pck, thresholds)
    curves[name] = (np.asarray(thresholds, dtype=float), np.asarray(pck, dtype=float))


def _mask_errors(err: np.ndarray, vis) -> np.ndarray:
    err = np.asarray(err, dtype=np.float64).copy()
    if vis is not None:
        err[~vis] = np.nan
    return err


def _joints_2d(pred: dict, gt: dict):
    p2, g2 = _get(pred, "joints_2d"), _get(gt, "joints_2d")
    if p2 is None or g2 is None:
        return None, None
    p2, g2 = p2.astype(np.float64), g2.astype(np.float64)
    if p2.shape != g2.shape or p2.ndim != 3 or p2.shape[1:] != (21, 2):
        raise ValueError(f"pred and gt 'joints_2d' must both be (N, 21, 2) pixels, got {p2.shape} and {g2.shape}")
    return p2, g2


def _rhd(out: dict, curves: dict, pj, gj, vis, pred: dict, gt: dict) -> None:
    # Root-relative with the ground-truth root whatever its visibility (its 3D label exists), errors
    # kept on the visible joints (Zimmermann & Brox's EvalUtil with the keypoint visibility mask).
    err = _mask_errors(P.per_joint_errors(pj, gj, align="root"), vis)
    _error_block(out, curves, err, "rr_mpjpe", "mm", P.THRESHOLDS_3D_20_50_MM, median=True)
    p2, g2 = _joints_2d(pred, gt)
    if p2 is not None:
        err2 = _mask_errors(P.per_joint_errors(p2, g2, unit_scale=1.0), vis)
        _error_block(out, curves, err2, "epe2d", "px", P.THRESHOLDS_2D_0_30_PX, median=True)


def _fingertips(out: dict, curves: dict, pj, gj, vis, pred: dict, gt: dict) -> None:
    # the other protocols' rule (hoikit.metrics.pose): NaN / inf only at joints `visible` marks False
    P.per_joint_errors(pj, gj, visible=vis)
    tips = list(P.FINGERTIP_JOINTS)
    tv = np.ones((len(pj), len(tips)), dtype=bool) if vis is None else vis[:, tips]
    p, g = pj[:, tips], gj[:, tips]
    err = np.where(tv, np.linalg.norm(p - g, axis=-1) * 1000.0, np.nan)
    _error_block(out, curves, err, "tip_mpjpe", "mm", THRESHOLDS_3D_0_100_MM)
    w = tv[..., None].astype(np.float64)
    n = np.maximum(w.sum(1, keepdims=True), 1.0)
    shift = ((g - p) * w).sum(1, keepdims=True) / n  # centroid of the annotated tips
    err_ca = np.where(tv, np.linalg.norm(p + shift - g, axis=-1) * 1000.0, np.nan)
    _error_block(out, curves, err_ca, "tip_ca_mpjpe", "mm", THRESHOLDS_3D_0_100_MM)
    p2, g2 = _joints_2d(pred, gt)
    if p2 is not None:
        P.per_joint_errors(p2, g2, visible=vis, unit_scale=1.0)
        err2 = np.where(tv, np.linalg.norm(p2[:, tips] - g2[:, tips], axis=-1), np.nan)
        _error_block(out, curves, err2, "tip_epe2d", "px", P.THRESHOLDS_2D_0_30_PX)


def _surface_block(out: dict, prefix: str, pv, pf, gv, gf, thresholds_cm, n_samples: int, seed: int) -> None:
    """Mean Chamfer (cm^2) and F-scores (named in mm) of paired meshes (N, V, 3) with faces (F, 3)."""
    cds, fs = [], {t: [] for t in thresholds_cm}
    for a, b in zip(pv, gv):
        s = M.surface_metrics((a, pf), (b, gf), thresholds_cm, n=n_samples, seed=seed)
        cds.append(s.chamfer_cm2)
        for t in thresholds_cm:
            fs[t].append(s.fscore[t])
    out[f"{prefix}_chamfer_cm2"] = float(np.mean(cds))
    for t in thresholds_cm:
        out[f"{prefix}_fscore_{round(t * 10)}mm"] = float(np.mean(fs[t]))


def _mesh_block(out: dict, pred: dict, gt: dict, allow_open: bool, n_samples: int, seed: int) -> None:
    pv, gv = _get(pred, "vertices"), _get(gt, "vertices")
    pf, gf = _get(pred, "faces"), _get(gt, "faces")
    pf = gf if pf is None else pf
    gf = pf if gf is None else gf
    if pv is not None and gv is not None and pf is not None:
        _surface_block(out, "hand", pv, pf, gv, gf, M.HAND_THRESHOLDS_CM, n_samples, seed)
    pov, gov = _get(pred, "object_vertices"), _get(gt, "object_vertices")
    pof, gof = _get(pred, "object_faces"), _get(gt, "object_faces")
    if pov is not None and gov is not None and pof is not None and gof is not None:
        _surface_block(out, "object", pov, pof, gov, gof, M.OBJECT_THRESHOLDS_CM, n_samples, seed)
    if _get(pred, "object_center") is not None and _get(gt, "object_center") is not None:
        out["object_center_error_cm"] = M.object_center_error_cm(pred["object_center"], gt["object_center"])
    if _get(pred, "object_corners") is not None and _get(gt, "object_corners") is not None:
        out["object_corner_error_cm"] = M.box_corner_error_cm(pred["object_corners"], gt["object_corners"])
    # Contact metrics of the predicted hand against the predicted object (Table 4 of the Sensors 2026 RGB-D paper).
    if pv is not None and pf is not None and pov is not None and pof is not None:
        objs = [(o, pof) for o in pov]
        out["contact_ratio_pct"] = C.contact_ratio(list(pv), objs, allow_open=allow_open)
        out["penetration_depth_cm"] = float(np.mean([C.penetration_depth_cm(h, o, allow_open=allow_open) for h, o in zip(pv, objs)]))
        # gSDF's contact evaluation: Iv only for a sample in contact (some hand vertex inside), else 0
        out["intersection_volume_cm3"] = float(np.mean([
            C.intersection_volume_cm3((h, pf), o, allow_open=allow_open) if C.in_contact(h, o, allow_open) else 0.0
            for h, o in zip(pv, objs)
        ]))


def evaluate(pred: dict[str, Any], gt: dict[str, Any], protocol: str, allow_open: bool = False,
             n_samples: int = 30000, seed: int = 0) -> tuple[dict[str, float], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Score predictions with a benchmark's protocol.

    Args:
        pred: predicted arrays (see the module docstring), metres.
        gt: ground-truth arrays, metres.
        protocol: one of :data:`PROTOCOLS`.
        allow_open: accept open meshes (e.g. MANO's, open at the wrist) in the contact metrics, with
            winding-number inside tests.
        n_samples: surface samples per mesh for Chamfer and F-scores.
        seed: sampling seed.

    Returns:
        ``(metrics, curves)``: metric name -> value (units in the names; AUCs are fractions) and
        curve name -> (thresholds, PCK) for plotting.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose one of {list(PROTOCOLS)}")
    if "joints" not in pred or "joints" not in gt:
        raise ValueError("pred and gt need 'joints' (N, 21, 3) arrays in metres")
    pj, gj = np.asarray(pred["joints"], dtype=np.float64), np.asarray(gt["joints"], dtype=np.float64)
    if pj.shape != gj.shape or pj.ndim != 3 or pj.shape[1:] != (21, 3):
        raise ValueError(f"pred and gt 'joints' must both be (N, 21, 3), got {pj.shape} and {gj.shape}")
    vis = _get(gt, "visible")
    vis = None if vis is None else vis.astype(bool)
    out: dict[str, float] = {"samples": float(len(pj))}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    t050 = P.THRESHOLDS_3D_0_50_MM
    if protocol in ("freihand", "ho3d"):
        _pose_block(out, curves, pj, gj, vis, "procrustes", "pa_mpjpe", t050, reflection=True)
        if protocol == "ho3d":
            _pose_block(out, curves, pj, gj, vis, "scale_translation", "st_mpjpe", t050, reflection=True)
        pv, gv = _get(pred, "vertices"), _get(gt, "vertices")
        if pv is not None and gv is not None:
            _pose_block(out, curves, pv, gv, None, "procrustes", "pa_mpvpe", t050, reflection=True)
            f = M.freihand_vertex_fscore(pv, gv, (5.0, 15.0), align=True)
            out["vertex_fscore_5mm"] = f[5.0]
            out["vertex_fscore_15mm"] = f[15.0]
    elif protocol == "dexycb":
        _pose_block(out, curves, pj, gj, vis, "root", "rr_mpjpe", t050, reflection=False)
        _pose_block(out, curves, pj, gj, vis, "procrustes", "pa_mpjpe", t050, reflection=False)
        _mesh_block(out, pred, gt, allow_open, n_samples, seed)
    elif protocol == "stb":
        _pose_block(out, curves, pj, gj, vis, "root", "rr_mpjpe", P.THRESHOLDS_3D_20_50_MM, reflection=False)
    elif protocol == "obman":
        out["hand_joint_error_cm"] = M.joint_error_cm(pj, gj)
        _mesh_block(out, pred, gt, allow_open, n_samples, seed)
    elif protocol == "rhd":
        _rhd(out, curves, pj, gj, vis, pred, gt)
    elif protocol in ("do", "ed"):
        _fingertips(out, curves, pj, gj, vis, pred, gt)
    return out, curves
