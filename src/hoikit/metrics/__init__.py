"""Benchmark metrics with their units: pose (mm, PCK/AUC), mesh (cm, cm^2, F-score), contact
(%, cm, cm^3), image (dB, SSIM, LPIPS), the protocols that combine them, and paired bootstrap
comparisons of two methods."""

from .contact import contact_ratio, in_contact, intersection_volume_cm3, penetration_depth_cm, signed_distance
from .image import LPIPS, lpips, psnr, ssim
from .mesh import (
    FREIHAND_THRESHOLDS_MM, HAND_THRESHOLDS_CM, OBJECT_THRESHOLDS_CM, FScore, SurfaceMetrics, box_corner_error_cm,
    chamfer_cm2, freihand_vertex_fscore, fscore, joint_error_cm, object_center_error_cm, surface_metrics,
)
from .pose import (
    ALIGNMENTS, FINGERTIP_JOINTS, THRESHOLDS_2D_0_30_PX, THRESHOLDS_3D_0_50_MM, THRESHOLDS_3D_20_50_MM, align_prediction,
    auc, mpjpe, pck_curve, per_joint_errors, procrustes_align, rotation_error_deg,
)
from .protocols import PROTOCOLS, evaluate
from .stats import (
    AblationRow, AblationTable, Comparison, PairedDifference, ScoreComparison, ablation_table, check_bootstrap,
    compare_per_sample, paired_difference, per_sample_scores, sample_mask,
)

__all__ = [
    "contact_ratio", "in_contact", "intersection_volume_cm3", "penetration_depth_cm", "signed_distance",
    "LPIPS", "lpips", "psnr", "ssim",
    "FREIHAND_THRESHOLDS_MM", "HAND_THRESHOLDS_CM", "OBJECT_THRESHOLDS_CM", "FScore", "SurfaceMetrics",
    "box_corner_error_cm", "chamfer_cm2", "freihand_vertex_fscore", "fscore", "joint_error_cm",
    "object_center_error_cm", "surface_metrics",
    "ALIGNMENTS", "FINGERTIP_JOINTS", "THRESHOLDS_2D_0_30_PX", "THRESHOLDS_3D_0_50_MM", "THRESHOLDS_3D_20_50_MM",
    "align_prediction", "auc", "mpjpe", "pck_curve", "per_joint_errors", "procrustes_align", "rotation_error_deg",
    "PROTOCOLS", "evaluate", "PairedDifference", "paired_difference", "per_sample_scores", "sample_mask",
    "ScoreComparison", "Comparison", "compare_per_sample", "AblationRow", "AblationTable", "ablation_table",
    "check_bootstrap",
]
