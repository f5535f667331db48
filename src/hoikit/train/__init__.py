"""The shared training loop of every pipeline: exact resume, logging, and DDP through torchrun.

A pipeline provides named modules, optimiser groups, a training set, ``training_step(batch, ctx)
-> {loss name: scalar}`` and optionally phases, an evaluation set with ``evaluate(loader, ctx)``,
``collate`` and extra state (see :mod:`hoikit.train.pipeline`). :class:`Trainer` runs it as a
:class:`TrainConfig` says::

    cfg = TrainConfig(steps=200, batch_size=16, lr=1e-3, eval_every=50, checkpoint_every=50,
                      out_dir="out/run", pipeline=MyPipelineConfig(width=32))
    result = Trainer(cfg, make_my_pipeline).fit()        # make_my_pipeline(cfg) -> pipeline
    # later, after a crash or to continue: same config, resume="last"
    Trainer(dataclasses.replace(cfg, resume="last"), make_my_pipeline).fit()

Under ``torchrun --nproc_per_node N`` the same code runs data-parallel (gloo on CPU, NCCL on
CUDA); ``batch_size`` stays the global batch.
"""

from .checkpoint import CheckpointError, find_latest, load_checkpoint, save_checkpoint
from .config import TrainConfig, apply_overrides, config_to_dict, field_docs
from .data import move_to
from .device import parse_device, resolve_device
from .distributed import DistInfo, setup_distributed
from .logs import JsonlLogger, ProgressBar, read_jsonl
from .optim import lr_factor
from .pipeline import OptimizerSpec, Phase, Pipeline, StepContext
from .registry import PipelineEntry, get_pipeline, list_pipelines, register_pipeline, resolve_config, unregister_pipeline
from .step import NonFiniteLossError
from .trainer import Trainer, TrainResult, seed_everything

__all__ = [
    "CheckpointError",
    "DistInfo",
    "JsonlLogger",
    "NonFiniteLossError",
    "OptimizerSpec",
    "Phase",
    "Pipeline",
    "PipelineEntry",
    "ProgressBar",
    "StepContext",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "apply_overrides",
    "config_to_dict",
    "field_docs",
    "find_latest",
    "get_pipeline",
    "list_pipelines",
    "load_checkpoint",
    "lr_factor",
    "move_to",
    "parse_device",
    "read_jsonl",
    "register_pipeline",
    "resolve_config",
    "resolve_device",
    "save_checkpoint",
    "seed_everything",
    "setup_distributed",
    "unregister_pipeline",
]
