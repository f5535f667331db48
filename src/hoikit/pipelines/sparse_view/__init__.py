"""Qu et al. (ICCV 2023): novel-view synthesis and pose estimation for hand-object interaction from sparse views.

The offline stage (neural hand and object models trained on multi-view images, with per-sample
pose refinement) is this package's trainer pipeline; ``make_pipeline`` and ``PRESETS`` register it
with the shared trainer (``hoikit.train.registry.discover``) as ``sparse_view``. The online stage
(A.6, A.7) fits hand and object poses to observed views of a frame (:func:`fit_frame`) or a video
(:func:`fit_video`) with a trained :class:`HOIScene` or the analytic :class:`AnalyticHOIScene`.
"""

from .config import _MODEL_PRESETS, SparseViewConfig
from .embedding import BoneEmbedding, bone_embedding, embedding_dim, posed_kinematics, soft_cutoff
from .fields import ColourMLP, DensityHandField, FieldOutput, HandField, ObjectField, ShapeMLP
from .offline_data import RayTable, ViewSet, cam_to_world, load_views
from .pipeline import PhaseSpec, PoseOffsets, SparseViewPipeline, build_scene, load_scene, make_pipeline
from .scene import HandPose, HOIScene, ObjectPose, RenderedViews, render_views
from .analytic import AnalyticHOIScene, AnalyticSceneConfig
from .baselines import MeshFitConfig, fit_mesh_silhouette, fit_scene_baseline
from .fit import FitConfig, FitResult, FitScene, fit_frame
from .fit_eval import contact_metrics, contact_stability, jitter_mm, novel_view_metrics, pose_errors
from .fit_detect import MultiViewDetections, ViewDetectConfig, detect_views
from .fit_init import detect_init, keypoint_init, noisy_init, triangulate
from .fit_run import FitRunConfig, run_fit
from .video import VideoFitResult, fit_video
from .views import ObservedViews, choose_fit_views, load_frame, load_sequence, sample_rays, split_views

#: Trainer presets: ``{name: TrainConfig fields}``, ``pipeline`` holding the model config.
PRESETS = {
    "cpu-tiny": dict(steps=2, batch_size=64, lr=1e-3, device="cpu", progress=False, out_dir="out/sparse_view/cpu-tiny",
                     pipeline=_MODEL_PRESETS["cpu-tiny"]()),
    # about an hour on a (shared) CPU core: ~3 s per step of 384 rays
    "cpu": dict(steps=1200, batch_size=384, lr=2e-3, schedule="cosine", min_lr_ratio=0.05, warmup_steps=100, grad_clip=1.0,
                device="cpu", eval_every=200, checkpoint_every=200, log_every=20, out_dir="out/sparse_view/cpu",
                pipeline=_MODEL_PRESETS["cpu"]()),
    "paper": dict(steps=300_000, batch_size=512, lr=5e-4, schedule="cosine", min_lr_ratio=0.05, warmup_steps=5000,
                  device="auto", eval_every=10_000, checkpoint_every=10_000, log_every=100, out_dir="out/sparse_view/paper",
                  pipeline=_MODEL_PRESETS["paper"]()),
}

from .api import load_models, read_cameras, read_pose, turntable_cameras, turntable_count

__all__ = [
    "load_models", "read_pose", "read_cameras", "turntable_cameras", "turntable_count",
    "PRESETS", "make_pipeline", "SparseViewPipeline", "SparseViewConfig", "PhaseSpec", "PoseOffsets",
    "build_scene", "load_scene",
    "BoneEmbedding", "bone_embedding", "embedding_dim", "posed_kinematics", "soft_cutoff",
    "FieldOutput", "ShapeMLP", "ColourMLP", "HandField", "ObjectField", "DensityHandField",
    "HandPose", "ObjectPose", "HOIScene", "RenderedViews", "render_views",
    "ViewSet", "load_views", "RayTable", "cam_to_world",
    "AnalyticHOIScene", "AnalyticSceneConfig",
    "FitConfig", "FitResult", "FitScene", "fit_frame", "VideoFitResult", "fit_video",
    "noisy_init", "keypoint_init", "detect_init", "triangulate", "detect_views", "ViewDetectConfig", "MultiViewDetections",
    "ObservedViews", "load_frame", "load_sequence", "split_views", "choose_fit_views", "sample_rays",
    "fit_mesh_silhouette", "fit_scene_baseline", "MeshFitConfig",
    "pose_errors", "contact_metrics", "jitter_mm", "contact_stability", "novel_view_metrics",
    "FitRunConfig", "run_fit",
]
