"""Sensors 2026: RGB-D hand-object reconstruction with adaptive fusion, graph convolutions, mutual attention and SDF decoders.

The Sensors 2026 RGB-D paper, "Graph-based and multi-stage constraints for hand–object
reconstruction from a single RGB-D image": an RGB-D crop goes through adaptive feature fusion, 2D/3D
sparse node estimation with a physical optimisation GCN, sparse-to-dense hand and object meshes with
dense mutual attention, and hand / object SDF decoders. ``make_pipeline`` and ``PRESETS`` register
it with the shared trainer (``hoikit.train.registry.discover``) as ``rgbd-recon``.
"""

from .batch import FIELDS, RGBDBatch, RGBDDataset, augment, collate, color_jitter, object_occluded_joints, prepare_batch, rotate_batch
from .controls import MeanHand, mean_articulation_control, mean_hand, palm_rotation_error_deg, pose_on_palm
from .canonical import canonical_object_box, canonical_object_labels, object_view_frame
from .config import _MODEL_PRESETS, INPUT_MODES, OCCLUSION_LABELS, OCCLUSION_MASKS, RGBDReconConfig
from .evaluate import (
    Reconstruction, ReconMetrics, evaluate_reconstructions, ground_truth_from_sample, metric_table, mesh_sdf,
    reconstructions_from_output, sample_metrics,
)
from .flops import ComplexityReport, count_macs, count_parameters
from .graphs import MeshHierarchy, hand_hierarchy, normalized_adjacency, object_hierarchy, shrink_wrap
from .fusion import AdaptiveFusion, FusionOutput, normalize_depth, occlusion_weight, pixel_occlusion_weight, reference_depth, sample_at
from .losses import (
    INTERACTION_TERMS, LOSS_WEIGHTS, RGBDLosses, clamped_sdf_l1, contact_loss, dense_losses, edge_length_loss, interpenetration,
    masked_mean, normal_loss, sparse_losses, surface_losses, total_loss, vertex_l1,
)
from .mam import PALM_JOINTS, DenseMeshNet, MeshStages, box_trilinear
from .model import RGBDReconNet, RGBDReconOutput, SDFValues
from .pipeline import PhaseSpec, RGBDReconPipeline, compute_losses, make_pipeline, resolve_dataset
from .refine import (
    DEPTH_REFINEMENTS, DepthRefineConfig, DepthRefinement, backproject_depth, refine_reconstruction, refine_to_depth,
    resolve_depth_refinement, split_depth_points,
)
from .pom import NUM_CORNERS, NUM_HAND, NUM_NODES, SparsePose, SparsePoseNet, soft_argmax, sparse_edges
from .scm import FoldedSDF, SDFContext, SDFDecoder, SurfaceConstraintModule, hand_point_features, object_point_features

#: Trainer presets: ``{name: TrainConfig fields}``, ``pipeline`` holding the model config.
PRESETS = {
    "cpu-tiny": dict(steps=2, batch_size=2, lr=1e-3, optimizer="adam", device="cpu", progress=False,
                     out_dir="out/rgbd_recon/cpu-tiny", pipeline=_MODEL_PRESETS["cpu-tiny"]()),
    "cpu": dict(steps=8000, batch_size=8, lr=5e-4, optimizer="adam", schedule="cosine", min_lr_ratio=0.05,
                grad_clip=10.0, device="cpu", num_workers=1, eval_every=1000, checkpoint_every=250, log_every=20,
                out_dir="out/rgbd_recon/cpu", pipeline=_MODEL_PRESETS["cpu"]()),
    "paper": dict(steps=200000, batch_size=32, lr=1e-4, optimizer="adam", schedule="step", lr_milestones=(150000,),
                  lr_gamma=0.5, grad_clip=10.0, device="auto", eval_every=5000, checkpoint_every=5000, log_every=50,
                  out_dir="out/rgbd_recon/paper", pipeline=_MODEL_PRESETS["paper"]()),
}

from .api import RGBDPrediction, RGBDReconModel, check_inputs, load, load_depth, load_net, load_rgb, prepare_inputs

__all__ = [
    "PRESETS", "make_pipeline", "RGBDReconPipeline", "PhaseSpec", "resolve_dataset", "compute_losses",
    "RGBDReconConfig", "INPUT_MODES", "OCCLUSION_MASKS", "OCCLUSION_LABELS",
    "RGBDReconNet", "RGBDReconOutput", "SDFValues",
    "AdaptiveFusion", "FusionOutput", "occlusion_weight", "pixel_occlusion_weight", "reference_depth", "normalize_depth", "sample_at",
    "SparsePoseNet", "SparsePose", "sparse_edges", "soft_argmax", "NUM_HAND", "NUM_CORNERS", "NUM_NODES",
    "DenseMeshNet", "MeshStages", "box_trilinear", "PALM_JOINTS",
    "SurfaceConstraintModule", "SDFDecoder", "SDFContext", "FoldedSDF", "hand_point_features", "object_point_features",
    "RGBDDataset", "RGBDBatch", "object_occluded_joints", "collate", "prepare_batch", "augment", "rotate_batch", "color_jitter",
    "FIELDS", "canonical_object_box", "canonical_object_labels", "object_view_frame",
    "LOSS_WEIGHTS", "INTERACTION_TERMS", "RGBDLosses", "masked_mean", "clamped_sdf_l1", "interpenetration", "contact_loss", "normal_loss",
    "edge_length_loss", "vertex_l1", "sparse_losses", "dense_losses", "surface_losses", "total_loss",
    "ComplexityReport", "count_macs", "count_parameters",
    "MeshHierarchy", "hand_hierarchy", "object_hierarchy", "shrink_wrap", "normalized_adjacency",
    "Reconstruction", "ReconMetrics", "sample_metrics", "evaluate_reconstructions", "metric_table",
    "ground_truth_from_sample", "mesh_sdf", "reconstructions_from_output",
    "DepthRefineConfig", "DepthRefinement", "DEPTH_REFINEMENTS", "refine_to_depth", "refine_reconstruction",
    "resolve_depth_refinement", "backproject_depth", "split_depth_points",
    "MeanHand", "mean_hand", "pose_on_palm", "palm_rotation_error_deg", "mean_articulation_control",
    "load", "load_net", "RGBDReconModel", "RGBDPrediction", "load_rgb", "load_depth", "check_inputs", "prepare_inputs",
]
