"""Evaluation of the online fitting (Qu et al., ICCV 2023, Tables 1-3, 7, Fig. F; supplement B.1, B.4).

- Hand pose: MPJPE in mm (:func:`hoikit.metrics.mpjpe`, no alignment: the fit is in world space).
- Object pose: geodesic rotation error (degrees), translation error (mm) and the mean distance of
  the object's vertices under the two poses (mm, the ADD measure of Hinterstoisser et al. 2012).
- Contact (Qu et al.'s interaction analysis, measures of :mod:`hoikit.metrics.contact`): hand and
  object meshes extracted from the scene's SDFs by marching cubes (Lorensen & Cline 1987,
  scikit-image), then contact (yes/no), penetration depth (cm) and intersection volume (cm^3).
- Videos (Fig. F): jitter = mean norm of the joints' (or object vertices') second differences,
  mm / frame^2; contact-region stability = mean IoU of the sets of object vertices in contact
  (hand SDF below a threshold) in consecutive frames, and the drift of the contact region's
  centroid in object coordinates (mm / frame; sliding).
- Novel views (B.4): PSNR (dB) and SSIM of renders of the held-out views against the observed
  images, both over a black background (observed pixels outside the hand and object masks set to 0).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ...geometry.rotations import rotation_6d_to_matrix
from ...metrics import in_contact, intersection_volume_cm3, mpjpe, penetration_depth_cm, psnr, ssim
from .scene import HandPose, ObjectPose, render_views
from .views import ObservedViews

__all__ = [
    "hand_mpjpe_mm", "object_pose_error", "pose_errors", "extract_mesh", "scene_meshes", "contact_metrics",
    "jitter_mm", "contact_stability", "novel_view_metrics",
]


def hand_mpjpe_mm(joints: Tensor, gt_joints: Tensor) -> float:
    """Mean per-joint position error, mm, of (21, 3) or (T, 21, 3) joints (metres)."""
    return float(mpjpe(joints.detach().double(), gt_joints.detach().double()))


def object_pose_error(R: Tensor, t: Tensor, R_gt: Tensor, t_gt: Tensor, vertices_local: Tensor) -> dict:
    """Errors of an object pose (object to world).

    Args:
        R, t: (3, 3), (3,) estimate. R_gt, t_gt: ground truth. vertices_local: (N, 3) object frame.

    Returns:
        ``{"rotation_deg", "translation_mm", "vertex_mm"}``: ``acos((tr(R^T R_gt) - 1) / 2)``,
        ``|t - t_gt|`` and ``mean_v |R v + t - (R_gt v + t_gt)|``.
    """
    R, t, Rg, tg, V = (x.detach().double() for x in (R, t, R_gt, t_gt, vertices_local))
    c = ((torch.trace(R.T @ Rg) - 1.0) / 2.0).clamp(-1.0, 1.0)
    verts = ((V @ R.T + t) - (V @ Rg.T + tg)).norm(dim=-1).mean()
    return {"rotation_deg": float(torch.rad2deg(torch.arccos(c))), "translation_mm": float((t - tg).norm() * 1000.0),
            "vertex_mm": float(verts * 1000.0)}


def pose_errors(joints: Tensor, object_pose: ObjectPose, gt) -> dict:
    """Hand MPJPE and object pose errors of a fitted frame against a :class:`.views.FrameGroundTruth`."""
    R = rotation_6d_to_matrix(object_pose.rot6d.detach()[None])[0]
    out = {"hand_mpjpe_mm": hand_mpjpe_mm(joints, gt.joints)}
    out.update({f"object_{k}": v for k, v in object_pose_error(R, object_pose.T, gt.object_R, gt.object_t,
                                                                gt.object_vertices_local).items()})
    return out


def extract_mesh(sdf_fn, lo, hi, resolution: int = 64, chunk: int = 65536) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of an SDF over a box by marching cubes, outward-facing, closed.

    Args:
        sdf_fn: ``(M, 3) tensor -> (M,)`` signed distance, negative inside.
        lo, hi: (3,) corners of the box, metres (the surface should lie inside it).
        resolution: grid points per axis.
        chunk: points per SDF call.

    Returns:
        ``(vertices (V, 3) float64, faces (F, 3) int64)``; empty arrays when the level set is empty.
    """
    from skimage.measure import marching_cubes

    lo = np.asarray(torch.as_tensor(lo).detach().cpu(), np.float64)
    hi = np.asarray(torch.as_tensor(hi).detach().cpu(), np.float64)
    ax = [np.linspace(lo[i], hi[i], resolution) for i in range(3)]
    pts = torch.as_tensor(np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3))
    with torch.no_grad():
        vals = torch.cat([sdf_fn(pts[i:i + chunk].float()).double() for i in range(0, len(pts), chunk)])
    vol = np.pad(vals.reshape(resolution, resolution, resolution).numpy(), 1, constant_values=1.0)
    if vol.min() >= 0 or vol.max() <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    step = (hi - lo) / (resolution - 1)
    v, f, _, _ = marching_cubes(vol, level=0.0, spacing=tuple(step))
    v = v + lo - step  # the padding shifted the grid by one cell
    f = f.astype(np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:  # signed volume: orient outwards
        f = f[:, [0, 2, 1]]
    return v, f


def scene_meshes(scene, hand_pose: HandPose, object_pose: ObjectPose, resolution: int = 64, margin: float = 0.03):
    """Hand and object meshes (world frame) of a scene's SDFs under poses, by :func:`extract_mesh`.

    The hand's box is its joints' box grown by ``margin``; the object's is the box of its
    ``object_points`` (or a 12 cm cube) moved by the pose, grown by ``margin``.

    Returns:
        ``((hand_vertices, hand_faces), (object_vertices, object_faces))`` numpy arrays.
    """
    from .fit import object_points_of

    J = hand_pose.joints().detach()
    hand = extract_mesh(lambda x: scene.hand_sdf(x, hand_pose), J.amin(0) - margin, J.amax(0) + margin, resolution)
    R = rotation_6d_to_matrix(object_pose.rot6d.detach()[None])[0]
    pts = object_points_of(scene, J.dtype) @ R.T + object_pose.T.detach()
    obj = extract_mesh(lambda x: scene.object_sdf(x, object_pose), pts.amin(0) - margin, pts.amax(0) + margin, resolution)
    return hand, obj


def contact_metrics(hand_mesh, object_mesh, voxel_cm: float = 0.2) -> dict:
    """``{"in_contact", "penetration_depth_cm", "intersection_volume_cm3"}`` of two (vertices, faces) meshes."""
    hv, hf = hand_mesh
    ov, of = object_mesh
    if len(hf) == 0 or len(of) == 0:
        raise ValueError("contact metrics need two non-empty meshes")
    return {"in_contact": bool(in_contact(hv, (ov, of), allow_open=True)),
            "penetration_depth_cm": penetration_depth_cm(hv, (ov, of), allow_open=True),
            "intersection_volume_cm3": intersection_volume_cm3((hv, hf), (ov, of), voxel_cm=voxel_cm, allow_open=True)}


def jitter_mm(points: Tensor) -> float:
    """Mean acceleration ``mean_t mean_j |x_{t+1} - 2 x_t + x_{t-1}|`` of (T >= 3, N, 3) trajectories,
    mm / frame^2 (Fig. F(a))."""
    if points.dim() != 3 or points.shape[0] < 3 or points.shape[2] != 3:
        raise ValueError(f"points must have shape (T >= 3, N, 3), got {tuple(points.shape)}")
    p = points.detach().double()
    return float((p[2:] - 2 * p[1:-1] + p[:-2]).norm(dim=-1).mean() * 1000.0)


def contact_stability(scene, hand_poses, object_poses, object_points: Tensor, threshold: float = 0.005) -> dict:
    """Stability of the contact region on the object over a sequence (Fig. F(b)).

    Args:
        scene: anything with ``hand_sdf(x, hand_pose)``.
        hand_poses, object_poses: T poses each.
        object_points: (P, 3) object vertices, object frame.
        threshold: a vertex is in contact when the hand SDF there is below this, metres.

    Returns:
        ``{"contact_iou", "contact_drift_mm", "contact_frames"}``: the mean IoU of consecutive frames'
        contact sets (over pairs where either is non-empty; 1 = no change), the mean distance
        between consecutive contact centroids in object coordinates (pairs where both are
        non-empty), and the number of frames with contact.
    """
    sets = []
    P = object_points.detach()
    with torch.no_grad():
        for hp, op in zip(hand_poses, object_poses):
            R = rotation_6d_to_matrix(op.rot6d.detach()[None])[0]
            sets.append(scene.hand_sdf(P @ R.T + op.T.detach(), hp) < threshold)
    ious, drift = [], []
    for a, b in zip(sets[:-1], sets[1:]):
        union = (a | b).sum()
        if union > 0:
            ious.append(float((a & b).sum() / union))
        if a.any() and b.any():
            drift.append(float((P[a].double().mean(0) - P[b].double().mean(0)).norm() * 1000.0))
    return {"contact_iou": float(np.mean(ious)) if ious else float("nan"),
            "contact_drift_mm": float(np.mean(drift)) if drift else float("nan"),
            "contact_frames": int(sum(bool(s.any()) for s in sets))}


def novel_view_metrics(scene, views: ObservedViews, hand_pose: HandPose, object_pose: ObjectPose, on_view=None,
                       **render_kw) -> dict:
    """PSNR / SSIM of renders of ``views`` (e.g. the held-out ones) against the observed images.

    Both images have a black background: the observed pixels outside the hand and object masks are
    set to 0, and the scene is rendered over black. ``on_view`` (no arguments) is called after each
    view is rendered (progress).

    Returns:
        ``{"psnr", "ssim"}`` means over the views, ``"psnr_views"``, ``"ssim_views"`` lists and
        ``"rendered"`` (V, 3, H, W), ``"observed"`` (V, 3, H, W) tensors.
    """
    H, W = views.image_size
    r = render_views(scene, hand_pose, object_pose, views.K, views.cam_to_world(), H, W, background=0.0, on_view=on_view,
                     **render_kw)
    obs = views.rgb * views.mask
    p = psnr(r.rgb.clamp(0, 1), obs)
    s = ssim(r.rgb.clamp(0, 1), obs) if min(H, W) >= 11 else torch.full_like(p, float("nan"))
    return {"psnr": float(p.mean()), "ssim": float(s.mean()), "psnr_views": p.tolist(), "ssim_views": s.tolist(),
            "rendered": r.rgb, "observed": obs}
