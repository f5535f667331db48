"""Exports to animation tools: BVH skeleton animations and animated glTF meshes.

* :mod:`.bvh`: write / read BVH (Biovision Hierarchy) files; forward kinematics of a read file.
* :mod:`.gltf`: a mesh sequence as an animated glTF 2.0 / GLB (one morph target per frame).
* :mod:`.hand`: HandModel sequences: the 16 joints' local rotations, :func:`write_hand_bvh`,
  :func:`write_hand_gltf`.

Layering: imports ``geometry``, ``hand`` and ``jobs``.
"""

from .bvh import (
    POSITION_CHANNELS, ROTATION_CHANNELS, BVHFormatError, BVHMotion, BVHPose, bvh_forward_kinematics,
    bvh_from_rotations, check_tree, read_bvh, write_bvh,
)
from .gltf import GLTFFormatError, GLTFSequence, read_gltf_sequence, vertex_normals_np, write_gltf_sequence
from .hand import TIP_PARENTS, hand_bvh_motion, hand_rest_skeleton, local_quaternions, local_rotations, write_hand_bvh, write_hand_gltf

__all__ = [
    "BVHMotion", "BVHPose", "BVHFormatError", "ROTATION_CHANNELS", "POSITION_CHANNELS",
    "bvh_from_rotations", "write_bvh", "read_bvh", "bvh_forward_kinematics", "check_tree",
    "write_gltf_sequence", "read_gltf_sequence", "GLTFSequence", "GLTFFormatError", "vertex_normals_np",
    "local_rotations", "local_quaternions", "hand_rest_skeleton", "hand_bvh_motion", "write_hand_bvh", "write_hand_gltf",
    "TIP_PARENTS",
]
