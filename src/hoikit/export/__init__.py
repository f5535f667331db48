"""Exports to animation tools.

* :mod:`.bvh`: write / read BVH (Biovision Hierarchy) files; forward kinematics of a read file.

Layering: imports ``geometry`` and ``hand``.
"""

from .bvh import (
    POSITION_CHANNELS, ROTATION_CHANNELS, BVHFormatError, BVHMotion, BVHPose, bvh_forward_kinematics,
    bvh_from_rotations, check_tree, read_bvh, write_bvh,
)

__all__ = [
    "BVHMotion", "BVHPose", "BVHFormatError", "ROTATION_CHANNELS", "POSITION_CHANNELS",
    "bvh_from_rotations", "write_bvh", "read_bvh", "bvh_forward_kinematics", "check_tree",
]
