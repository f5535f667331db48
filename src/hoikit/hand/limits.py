"""Anatomical joint limits of the hand, a clamp and a differentiable limit penalty.

Each finger joint's rotation is read in its anatomical frame ``A_j`` (columns: flexion axis,
abduction axis, twist axis = the bone; see ``hoikit.hand.template.skeleton.Skeleton.frames``):
``local = A_j^T aa_j`` where ``aa_j`` is the joint's axis-angle in the (world-aligned) parent frame
of MANO's pose layout. Positive flexion curls a segment towards the palm; positive abduction moves
a finger towards the thumb (radially) on the right hand; twist turns a segment about itself.

The ranges follow active ranges of motion reported in the hand-biomechanics literature (e.g.
Hume et al. 1990 for MCP/PIP/DIP flexion; Cobos et al. 2008 and Li & Tang 2007 as used by
MANO-based grasp synthesis), slightly narrowed for the coupled DIP. Angles in degrees, converted
to radians where used.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from ..geometry.transforms import unit

__all__ = ["anatomical_frames", "JOINT_LIMITS_DEG", "joint_limits", "pose_to_local", "local_to_pose", "clamp_to_limits", "limit_penalty"]

_MCP = ((-25.0, 90.0), (-20.0, 20.0), (-10.0, 10.0))
_PIP = ((-5.0, 105.0), (-5.0, 5.0), (-5.0, 5.0))
_DIP = ((-10.0, 80.0), (-5.0, 5.0), (-5.0, 5.0))
_MCP_LITTLE = ((-25.0, 90.0), (-30.0, 20.0), (-12.0, 12.0))
_CMC = ((-25.0, 50.0), (-40.0, 50.0), (-35.0, 35.0))
_TMCP = ((-15.0, 60.0), (-10.0, 10.0), (-10.0, 10.0))
_TIP = ((-20.0, 80.0), (-5.0, 5.0), (-5.0, 5.0))

#: (15, 3, 2): for each finger joint in MANO order (index1..3, middle1..3, little1..3, ring1..3,
#: thumb1..3), the (low, high) limits of (flexion, abduction, twist), degrees.
JOINT_LIMITS_DEG = (
    _MCP, _PIP, _DIP,          # index
    _MCP, _PIP, _DIP,          # middle
    _MCP_LITTLE, _PIP, _DIP,   # little
    _MCP, _PIP, _DIP,          # ring
    _CMC, _TMCP, _TIP,         # thumb
)


def anatomical_frames(joints: np.ndarray, tips: np.ndarray, right: bool = True) -> np.ndarray:
    """Per-joint anatomical frames from a rest-pose skeleton.

    Args:
        joints: (16, 3) rest skeleton joints, MANO order.
        tips: (5, 3) rest fingertips (thumb, index, middle, ring, little).
        right: True for a right hand. A left hand's frames are those of the mirrored right hand
            composed with the mirror (``-M A``), so the same angles describe mirrored poses and one
            table of limits serves both sides.

    Returns:
        (16, 3, 3) frames, columns (flexion axis, abduction axis, twist axis); identity at the wrist.
        twist = bone direction, flexion = twist x palmar (a positive angle curls towards the palm),
        abduction = twist x flexion (positive: radially, towards the thumb, on the right hand).
    """
    from .joints import SKELETON_PARENTS

    J = np.asarray(joints, dtype=np.float64)
    T = np.asarray(tips, dtype=np.float64)
    wrist, index, middle, little = J[0], J[1], J[4], J[7]
    palmar = unit(np.cross(index - wrist, little - wrist))
    if not right:
        palmar = -palmar
    lateral = unit(little - index)
    forward = unit(middle - wrist)
    thumb_palmar = unit(0.55 * palmar + 0.80 * lateral + 0.25 * forward)
    tip_of = {3: 1, 6: 2, 9: 4, 12: 3, 15: 0}
    A = np.tile(np.eye(3), (16, 1, 1))
    for j in range(1, 16):
        children = [c for c, p in enumerate(SKELETON_PARENTS) if p == j]
        end = J[children[0]] if children else T[tip_of[j]]
        d = unit(end - J[j])
        n = thumb_palmar if j >= 13 else palmar
        n = unit(n - np.dot(n, d) * d)
        f = np.cross(d, n)
        a = np.cross(d, f)
        A[j] = np.stack([f, a, d], axis=1)
        if not right:
            A[j][:, 1:] *= -1.0
    return A


def joint_limits(dtype=torch.float32, device=None) -> Tensor:
    """Limits (15, 3, 2) in radians, (low, high) of (flexion, abduction, twist) per finger joint."""
    return torch.deg2rad(torch.tensor(JOINT_LIMITS_DEG, dtype=torch.float64)).to(dtype=dtype, device=device)


def _check(pose: Tensor, frames: Tensor) -> None:
    if pose.dim() != 2 or pose.shape[-1] not in (45, 48):
        raise ValueError(f"pose must be (B, 48) or finger-only (B, 45) axis-angle, got {tuple(pose.shape)}")
    if frames.shape != (16, 3, 3):
        raise ValueError(f"frames must be (16, 3, 3), got {tuple(frames.shape)}")


def pose_to_local(pose: Tensor, frames: Tensor) -> Tensor:
    """Finger-joint angles in anatomical frames.

    Args:
        pose: (B, 48) (global first) or (B, 45) axis-angle pose.
        frames: (16, 3, 3) anatomical frames of the model (``HandModel.joint_frames``).

    Returns:
        (B, 15, 3) (flexion, abduction, twist) in radians, as axis-angle components.
    """
    _check(pose, frames)
    aa = pose[:, -45:].reshape(-1, 15, 3)
    return torch.einsum("jba,njb->nja", frames[1:].to(aa), aa)


def local_to_pose(local: Tensor, frames: Tensor, global_orient: Tensor | None = None) -> Tensor:
    """Inverse of :func:`pose_to_local`: (B, 15, 3) anatomical angles -> (B, 48) axis-angle pose."""
    if local.dim() != 3 or local.shape[1:] != (15, 3):
        raise ValueError(f"local must be (B, 15, 3), got {tuple(local.shape)}")
    aa = torch.einsum("jab,njb->nja", frames[1:].to(local), local).reshape(-1, 45)
    g = torch.zeros_like(aa[:, :3]) if global_orient is None else global_orient
    return torch.cat([g, aa], 1)


def clamp_to_limits(pose: Tensor, frames: Tensor) -> Tensor:
    """Project each finger joint's anatomical angles into the limits (the global rotation is kept).

    Args:
        pose: (B, 48) axis-angle pose.
        frames: (16, 3, 3) anatomical frames.

    Returns:
        (B, 48) pose whose finger joints lie inside :data:`JOINT_LIMITS_DEG`.
    """
    _check(pose, frames)
    lim = joint_limits(pose.dtype, pose.device)
    local = pose_to_local(pose, frames)
    local = torch.maximum(torch.minimum(local, lim[..., 1]), lim[..., 0])
    return local_to_pose(local, frames, pose[:, :3] if pose.shape[-1] == 48 else None)


def limit_penalty(pose: Tensor, frames: Tensor) -> Tensor:
    """Differentiable penalty ``sum_j,k relu(lo - x)^2 + relu(x - hi)^2`` per sample (radians^2).

    Zero inside the limits; used by grasp synthesis and keypoint fitting.

    Returns:
        (B,) penalty.
    """
    lim = joint_limits(pose.dtype, pose.device)
    local = pose_to_local(pose, frames)
    lo = torch.relu(lim[..., 0] - local)
    hi = torch.relu(local - lim[..., 1])
    return (lo * lo + hi * hi).sum(dim=(1, 2))
