"""The hand: hoikit's open parametric hand model (MANO-compatible API), MANO loader, joints, limits."""

from .fitting import KeypointFitConfig, HandFit, fit_to_keypoints
from .joints import (
    FINGERTIPS, KEYPOINT_NAMES, KEYPOINT_ORDERS, KEYPOINT_PARENTS, SKELETON_NAMES, SKELETON_PARENTS,
    SKELETON_TO_KEYPOINT, from_hoikit, join_two_hands, split_two_hands, to_hoikit,
)
from .kinematics import (
    SPARSE_VIEW_CUTOFF, KinematicsOutput, canonical_params, forward_kinematics, global_transform,
    joints_to_params, local_transforms, param_limit_penalty,
)
from .limits import JOINT_LIMITS_DEG, anatomical_frames, clamp_to_limits, joint_limits, limit_penalty, local_to_pose, pose_to_local
from .model import PART_NAMES, HandModel, HandOutput
from .poses import NAMED_POSES, named_pose

__all__ = [
    "HandModel", "HandOutput", "PART_NAMES",
    "KEYPOINT_NAMES", "KEYPOINT_PARENTS", "SKELETON_NAMES", "SKELETON_PARENTS", "SKELETON_TO_KEYPOINT",
    "JOINT_LIMITS_DEG", "anatomical_frames", "clamp_to_limits", "joint_limits", "limit_penalty", "local_to_pose", "pose_to_local",
    "NAMED_POSES", "named_pose",
    "KeypointFitConfig", "HandFit", "fit_to_keypoints",
    "FINGERTIPS", "KEYPOINT_ORDERS", "from_hoikit", "to_hoikit", "split_two_hands", "join_two_hands",
    "SPARSE_VIEW_CUTOFF", "KinematicsOutput", "canonical_params", "forward_kinematics", "global_transform",
    "joints_to_params", "local_transforms", "param_limit_penalty",
]
