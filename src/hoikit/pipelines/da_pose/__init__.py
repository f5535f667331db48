"""Baek et al. (CVPR 2020): weakly-supervised domain adaptation (GAN + mesh renderer) for 3D hand pose under object occlusion.

Baek, Kim and Kim, "Weakly-supervised Domain Adaptation via GAN and Mesh Model for Estimating 3D
Hand Poses Interacting Objects" (CVPR 2020). ``make_pipeline`` and ``PRESETS`` register it with the
shared trainer (``hoikit.train.registry.discover``) as ``da_pose``.
"""

from .batch import HAND, HOI, PAIRED, DABatch, collate, prepare_batch, to_sample
from .config import _MODEL_PRESETS, CPU_OCCLUDE_STEPS, CPU_STEPS, MEAN_ORIENTATION, DAPoseConfig
from .losses import (
    DiscriminatorLosses, GeneratorLosses, discriminator_losses, discriminator_terms, generator_adversarial,
    aligned_pose_loss, generator_losses, heatmap_loss, heatmap_targets, image_l1, masked_mean, pose_loss, silhouette_terms,
    twin_loss, param_prior,
)
from .model import (
    DAPoseNet, DAPoseOutput, HandImageGenerator, HandMesh, HandMeshEstimator, NeuralRenderer, ParamLayout,
    TextureEstimator, build_discriminators,
)
from .pipeline import DAPosePipeline, PhaseSpec, make_pipeline, resolve_dataset
from .refine import (
    REFINE_OPTIMIZERS, REFINEMENTS, DAPosePrediction, RefineResult, infer, refine_params, refine_to_heatmaps, refine_weights,
    reprojection_energy,
)
from .synthetic import RandomHOIDataset, random_hand_params
from .data import DomainDataset, fit_hand_extent, implied_hand_extent, mixed_dataset, parse_data_spec
from .evaluate import evaluate_predictions, joint_metrics, net_from_checkpoint, run_evaluation
from .api import (
    DEFAULT_CONTEXT, DAPoseModel, PhotoPrediction, implausible_hand, load, load_net, photo_box, predict_photo,
)

#: Steps at which the ``cpu-joint`` preset stops (its joint phase starts after ``cpu-occlude``'s
#: CPU_OCCLUDE_STEPS).
CPU_JOINT_STEPS = 22000

#: Trainer presets: ``{name: TrainConfig fields}``, ``pipeline`` holding the model config.
PRESETS = {
    "cpu-tiny": dict(steps=2, batch_size=4, lr=1e-3, device="cpu", progress=False, out_dir="out/da_pose/cpu-tiny",
                     pipeline=_MODEL_PRESETS["cpu-tiny"]().replace(train_data="random:8", pretrain_steps=1)),
    # the hand-only warm-up: 16000 steps of batch 16, bf16 (with cpu-occlude: the paper's baseline estimator)
    "cpu": dict(steps=CPU_STEPS, batch_size=16, lr=1e-3, schedule="cosine", min_lr_ratio=0.05, warmup_steps=300,
                grad_clip=10.0, precision="bf16", device="cpu", eval_every=2000, checkpoint_every=1000, log_every=50,
                out_dir="out/da_pose/cpu", pipeline=_MODEL_PRESETS["cpu"]()),
    # the occluder stage: hoikit train da-pose --preset cpu-occlude --resume CPU_RUN/checkpoints/step_00016000.pt --branch
    "cpu-occlude": dict(steps=CPU_OCCLUDE_STEPS, batch_size=16, lr=2e-4, schedule="constant", grad_clip=10.0,
                        precision="bf16", device="cpu", eval_every=0, checkpoint_every=500, log_every=50,
                        out_dir="out/da_pose/cpu-occlude", pipeline=_MODEL_PRESETS["cpu-occlude"]()),
    # the joint phase: hoikit train da-pose --preset cpu-joint --resume OCCLUDE_RUN/checkpoints/step_00020000.pt --branch
    "cpu-joint": dict(steps=CPU_JOINT_STEPS, batch_size=8, lr=2e-4, schedule="constant", grad_clip=10.0, precision="bf16",
                      device="cpu", eval_every=0, checkpoint_every=100, keep_checkpoints=50, log_every=10,
                      out_dir="out/da_pose/cpu-joint", pipeline=_MODEL_PRESETS["cpu-joint"]()),
    "paper": dict(steps=150000, batch_size=32, lr=1e-4, schedule="step", lr_milestones=(100000,), grad_clip=10.0,
                  device="auto", eval_every=5000, checkpoint_every=5000, log_every=50, out_dir="out/da_pose/paper",
                  pipeline=_MODEL_PRESETS["paper"]()),
}

__all__ = [
    "PRESETS", "CPU_STEPS", "CPU_OCCLUDE_STEPS", "CPU_JOINT_STEPS", "make_pipeline", "DAPosePipeline", "PhaseSpec", "resolve_dataset",
    "DAPoseConfig", "MEAN_ORIENTATION",
    "DAPoseNet", "DAPoseOutput", "HandMesh", "HandMeshEstimator", "TextureEstimator", "NeuralRenderer",
    "HandImageGenerator", "ParamLayout", "build_discriminators",
    "HAND", "HOI", "PAIRED", "DABatch", "prepare_batch", "collate", "to_sample",
    "masked_mean", "heatmap_targets", "heatmap_loss", "pose_loss", "aligned_pose_loss", "image_l1", "silhouette_terms", "twin_loss", "param_prior",
    "generator_adversarial", "discriminator_terms", "discriminator_losses", "generator_losses", "GeneratorLosses", "DiscriminatorLosses",
    "infer", "refine_params", "reprojection_energy", "DAPosePrediction", "RefineResult", "REFINE_OPTIMIZERS", "REFINEMENTS",
    "refine_to_heatmaps", "refine_weights",
    "RandomHOIDataset", "random_hand_params", "DomainDataset", "mixed_dataset", "parse_data_spec",
    "implied_hand_extent", "fit_hand_extent",
    "evaluate_predictions", "joint_metrics", "run_evaluation", "net_from_checkpoint",
    "load", "load_net", "DAPoseModel", "PhotoPrediction", "predict_photo", "photo_box", "implausible_hand",
    "DEFAULT_CONTEXT",
]
