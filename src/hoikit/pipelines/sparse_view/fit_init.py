"""Initial poses for the online fitting (Qu et al., ICCV 2023, A.6): noisy ground truth, or keypoints from photos.

Qu et al. initialise the hand from a keypoint estimator (LT, or MediaPipe on their own dataset, A.1)
and the object from CosyPose, then fits. Here:

- :func:`noisy_init` (synthetic data): ground-truth joints with i.i.d. Gaussian noise of
  ``joint_noise_mm`` per coordinate, turned into theta by :func:`hoikit.hand.kinematics.
  joints_to_params`; the bone lengths stay the ground truth's (they are fixed per hand from the
  offline stage, A.4); the object rotated by exactly ``obj_rot_deg`` about a random axis through
  its origin and moved by exactly ``obj_trans_mm`` in a random direction.
- :func:`detect_init`: MediaPipe in every view, with boxes from the rig's geometry and from the
  other views (:mod:`.fit_detect`), then the triangulation below.
- :func:`keypoint_init` (real photos): hand detections of several calibrated views
  (:func:`hoikit.detect.reconstruct_hand` results) -> 3D joints by linear triangulation of the
  detected 2D keypoints (DLT, Hartley & Zisserman, Multiple View Geometry, Sec. 12.2) when two or
  more views see the hand (the monocular 3D of one view otherwise) -> theta, L.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ...geometry.rotations import axis_angle_to_matrix, matrix_to_rotation_6d
from ...hand.kinematics import BONE_PARENT_JOINT, joints_to_params
from .scene import HandPose, ObjectPose
from .views import FrameGroundTruth, ObservedViews

__all__ = ["noisy_init", "bone_lengths", "triangulate", "keypoint_init", "detect_init", "object_pose_from_Rt"]


def bone_lengths(joints: Tensor) -> Tensor:
    """(20,) bone lengths of (21, 3) joints, metres (bone c - 1 ends at joint c)."""
    if joints.shape != (21, 3):
        raise ValueError(f"joints must have shape (21, 3), got {tuple(joints.shape)}")
    return (joints[1:] - joints[list(BONE_PARENT_JOINT)]).norm(dim=-1)


def object_pose_from_Rt(R: Tensor, t: Tensor) -> ObjectPose:
    """:class:`ObjectPose` of an object-to-world rotation (3, 3) and translation (3,)."""
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"expected R (3, 3) and t (3,), got {tuple(R.shape)} and {tuple(t.shape)}")
    return ObjectPose(rot6d=matrix_to_rotation_6d(R[None])[0], T=t.clone())


def _random_unit(g: torch.Generator, dtype) -> Tensor:
    v = torch.randn(3, generator=g, dtype=torch.float64)
    return (v / v.norm()).to(dtype)


def noisy_init(gt, joint_noise_mm: float = 10.0, obj_rot_deg: float = 10.0, obj_trans_mm: float = 10.0,
               seed: int = 0, L: Tensor | None = None) -> tuple[HandPose, ObjectPose]:
    """A noisy initialisation from ground truth (see the module docstring).

    Args:
        gt: a :class:`.views.FrameGroundTruth` or a tuple ``(joints (21, 3), object_R (3, 3), object_t (3,))``.
        joint_noise_mm: standard deviation of the joint noise per coordinate, mm.
        obj_rot_deg: rotation error of the object, degrees (exact).
        obj_trans_mm: translation error of the object, mm (exact).
        seed: seed of the noise.
        L: (20,) bone lengths to use (default: the ground truth's).

    Returns:
        ``(HandPose, ObjectPose)``.
    """
    if isinstance(gt, FrameGroundTruth):
        J, R, t = gt.joints, gt.object_R, gt.object_t
    else:
        J, R, t = gt
    if J.shape != (21, 3) or R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"gt must give joints (21, 3), object_R (3, 3), object_t (3,), got {tuple(J.shape)}, "
                         f"{tuple(R.shape)}, {tuple(t.shape)}")
    for name, v in (("joint_noise_mm", joint_noise_mm), ("obj_rot_deg", obj_rot_deg), ("obj_trans_mm", obj_trans_mm)):
        if not v >= 0:
            raise ValueError(f"{name} must be >= 0, got {v}")
    dt = J.dtype
    g = torch.Generator().manual_seed(int(seed))
    noise = torch.randn(21, 3, generator=g, dtype=torch.float64).to(dt) * (joint_noise_mm / 1000.0)
    theta, _ = joints_to_params((J + noise)[None].to(torch.float64))
    Lh = bone_lengths(J) if L is None else L
    axis = _random_unit(g, torch.float64)
    dR = axis_angle_to_matrix(axis * math.radians(obj_rot_deg)).to(dt)
    dt_ = _random_unit(g, dt) * (obj_trans_mm / 1000.0)
    hand = HandPose(theta=theta[0].to(dt), L=Lh.to(dt))
    return hand, object_pose_from_Rt(dR @ R, t + dt_)


def triangulate(uv: Tensor, K: Tensor, cam_R: Tensor, cam_t: Tensor, weights: Tensor | None = None) -> Tensor:
    """Linear (DLT) triangulation of points seen in several calibrated views.

    Args:
        uv: (V, N, 2) pixels of N points in V views. K: (V, 3, 3). cam_R: (V, 3, 3), cam_t: (V, 3)
            world-to-camera extrinsics.
        weights: optional (V, N) confidences (0 drops a view for a point).

    Returns:
        (N, 3) world points, metres (float64 inside, returned in ``uv``'s dtype).
    """
    V, N = uv.shape[:2]
    if uv.shape != (V, N, 2) or K.shape != (V, 3, 3) or cam_R.shape != (V, 3, 3) or cam_t.shape != (V, 3):
        raise ValueError(f"expected uv (V, N, 2), K (V, 3, 3), cam_R (V, 3, 3), cam_t (V, 3); got {tuple(uv.shape)}, "
                         f"{tuple(K.shape)}, {tuple(cam_R.shape)}, {tuple(cam_t.shape)}")
    if V < 2:
        raise ValueError(f"triangulation needs at least 2 views, got {V}")
    P = K.double() @ torch.cat([cam_R.double(), cam_t.double()[..., None]], -1)  # (V, 3, 4)
    u = uv.double()
    w = torch.ones(V, N, dtype=torch.float64) if weights is None else weights.double()
    rows = torch.stack([u[..., 0:1] * P[:, None, 2] - P[:, None, 0], u[..., 1:2] * P[:, None, 2] - P[:, None, 1]], 1)
    A = (rows * w[:, None, :, None]).permute(2, 0, 1, 3).reshape(N, 2 * V, 4)  # (N, 2V, 4)
    X = torch.linalg.svd(A).Vh[:, -1]
    return (X[:, :3] / X[:, 3:]).to(uv.dtype)


def keypoint_init(reconstructions, views: ObservedViews, L: Tensor | None = None) -> HandPose:
    """Initial hand pose from per-view hand reconstructions (:func:`hoikit.detect.reconstruct_hand`).

    Args:
        reconstructions: one entry per view of ``views``: a ``HandReconstruction`` (camera frame)
            or None where no hand was found.
        views: the calibrated views the reconstructions come from.
        L: optional (20,) bone lengths (the hand's, from the offline stage); default: those of
            the joints.

    Returns:
        :class:`HandPose` (world frame).

    Raises:
        ValueError: no view has a reconstruction, or their number differs from the views'.
    """
    recs = list(reconstructions)
    if len(recs) != views.num_views:
        raise ValueError(f"expected one reconstruction (or None) per view ({views.num_views}), got {len(recs)}")
    have = [i for i, r in enumerate(recs) if r is not None]
    if not have:
        raise ValueError("no view has a hand reconstruction; cannot initialise the hand")
    dt = views.K.dtype
    if len(have) >= 2:
        uv = torch.stack([torch.as_tensor(recs[i].detection.keypoints_2d).to(dt) for i in have])
        J = triangulate(uv, views.K[have], views.cam_R[have], views.cam_t[have])
    else:
        i = have[0]
        Jc = torch.as_tensor(recs[i].joints_3d).to(dt)
        J = (Jc - views.cam_t[i]) @ views.cam_R[i]
    theta, Lj = joints_to_params(J[None].double())
    return HandPose(theta=theta[0].to(dt), L=(Lj[0].to(dt) if L is None else L.to(dt)))


def detect_init(views: ObservedViews, L: Tensor | None = None, side: str = "right", centre: Tensor | None = None,
                hand_size: float | None = None, config=None, detections=None) -> HandPose:
    """The hand from MediaPipe keypoints of every view (Qu et al.'s initialisation from a keypoint
    estimator): :func:`.fit_detect.detect_views` (the whole view, then boxes from the rig's
    geometry and from the other views' detections), triangulated, -> theta, L.

    Args:
        views: the calibrated views to detect in.
        L: optional (20,) bone lengths; default: those of the detected joints. (MediaPipe's keypoints
            of a small hand triangulate short; the true lengths on their angles move the fingertips
            farther off.)
        side: the hand's side (a detection labelled with the other side is kept as this hand).
        centre: optional (3,) world point the hand is near (the object's position), metres.
        hand_size: optional summed bone length of the hand, metres (rejects implausible triangulations).
        config: :class:`.fit_detect.ViewDetectConfig`.
        detections: :class:`.fit_detect.MultiViewDetections` of ``views`` already made (skips detection).

    Returns:
        :class:`HandPose` (world frame).

    Raises:
        hoikit.detect.MediaPipeUnavailable: MediaPipe is not installed.
        ValueError: no view shows a hand (the message lists the views and boxes tried).
    """
    from .fit_detect import detect_views

    d = detections if detections is not None else detect_views(views, side, centre, hand_size, config)
    if len(d.views) != views.num_views:
        raise ValueError(f"detections hold {len(d.views)} views, the views {views.num_views}")
    if d.joints is None:
        H, W = views.image_size
        raise ValueError(f"no view yields a hand: MediaPipe found none in the {views.num_views} views "
                         f"({H}x{W} px), tried with these boxes (x, y, w, h):\n{d.describe()}\n"
                         "fix: detect in more views (--detect-views all), or initialise from noisy ground "
                         "truth (--init noisy)")
    dt = views.K.dtype
    theta, Lj = joints_to_params(d.joints[None].double())
    return HandPose(theta=theta[0].to(dt), L=(Lj[0].to(dt) if L is None else L.to(dt)))
