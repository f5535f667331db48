"""The synthetic hand-object data engine: procedural objects (and user mesh files), grasps, scenes,
SDF samples, and the generator that fills a dataset store."""

from .camera import crop_intrinsics_for, look_at, ring_rig, sample_view
from .generate import generate
from .grasp import (GRASP_TYPES, HAND_POSE_KINDS, SCENE_HAND_POSE_KINDS, Grasp, GraspConfig, GraspStats, GraspType, grasp_hand_vertices,
                    mirror_grasp, random_hand_pose, synthesize_grasp)
from .objects import APPEARANCES, FAMILIES, SynthObject, box_corners, load_object_file, make_object, random_object
from .presets import PRESETS
from .scene import DataConfig, SynthSampleMaker, preset_config, preset_fields, transform_hand
from .sdf import SDFSampleConfig, SDFSamples, mesh_sdf, sdf_samples

__all__ = [
    "APPEARANCES", "FAMILIES", "SynthObject", "box_corners", "load_object_file", "make_object", "random_object",
    "GRASP_TYPES", "HAND_POSE_KINDS", "SCENE_HAND_POSE_KINDS", "Grasp", "GraspConfig", "GraspStats", "GraspType", "grasp_hand_vertices",
    "mirror_grasp", "random_hand_pose", "synthesize_grasp",
    "PRESETS", "DataConfig", "SynthSampleMaker", "preset_config", "preset_fields", "transform_hand",
    "SDFSampleConfig", "SDFSamples", "mesh_sdf", "sdf_samples",
    "crop_intrinsics_for", "look_at", "ring_rig", "sample_view", "generate",
]
