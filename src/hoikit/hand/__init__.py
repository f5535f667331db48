"""The hand: hoikit's open parametric hand model (MANO-compatible API), MANO loader, joints, limits."""

from .joints import KEYPOINT_NAMES, KEYPOINT_PARENTS, SKELETON_NAMES, SKELETON_PARENTS, SKELETON_TO_KEYPOINT
from .limits import JOINT_LIMITS_DEG, anatomical_frames, clamp_to_limits, joint_limits, limit_penalty, local_to_pose, pose_to_local
from .model import PART_NAMES, HandModel, HandOutput
from .poses import NAMED_POSES, named_pose

__all__ = [
    "HandModel", "HandOutput", "PART_NAMES",
    "KEYPOINT_NAMES", "KEYPOINT_PARENTS", "SKELETON_NAMES", "SKELETON_PARENTS", "SKELETON_TO_KEYPOINT",
    "JOINT_LIMITS_DEG", "anatomical_frames", "clamp_to_limits", "joint_limits", "limit_penalty", "local_to_pose", "pose_to_local",
    "NAMED_POSES", "named_pose",
]
