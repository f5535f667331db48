"""Hand joint names, kinematic tree and keypoint orders.

Two orders matter:

* the **skeleton order** of MANO (16 joints: wrist, then index, middle, little, ring, thumb with
  three joints each, proximal first), used by pose vectors ``(B, 48)`` and transforms
  ``(B, 16, 4, 4)`` for compatibility with MANO files and code;
* the **keypoint order** of hoikit (21 keypoints, FreiHAND/OpenPose order): wrist, then thumb
  (CMC, MCP, IP, tip), index (MCP, PIP, DIP, tip), middle, ring, little. Every ``joints (B, 21, 3)``
  tensor in hoikit uses it.
"""

from __future__ import annotations

__all__ = [
    "SKELETON_NAMES",
    "SKELETON_PARENTS",
    "KEYPOINT_NAMES",
    "KEYPOINT_PARENTS",
    "FINGERS",
    "SKELETON_TO_KEYPOINT",
    "FINGER_OF_SKELETON_JOINT",
]

#: MANO's 16 skeleton joints, in MANO's order.
SKELETON_NAMES: tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "little1", "little2", "little3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)
#: Parent of each skeleton joint (-1 for the root), MANO's kintree.
SKELETON_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

#: Finger names in keypoint order.
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

#: hoikit's 21 keypoints (FreiHAND / OpenPose order).
KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)
#: Parent of each keypoint in the 21-joint tree.
KEYPOINT_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)

#: ``keypoints = cat([skeleton_joints (16), tips (thumb, index, middle, ring, little)])[:, SKELETON_TO_KEYPOINT]``
SKELETON_TO_KEYPOINT: tuple[int, ...] = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)

#: Finger (index into FINGERS) of each skeleton joint, -1 for the wrist.
FINGER_OF_SKELETON_JOINT: tuple[int, ...] = (-1, 1, 1, 1, 2, 2, 2, 4, 4, 4, 3, 3, 3, 0, 0, 0)
