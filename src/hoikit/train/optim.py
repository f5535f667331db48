"""Optimisers built from the config, and the learning-rate schedule as a pure function of the step."""

from __future__ import annotations

import math
from typing import Any, Iterable

import torch

from .config import TrainConfig
from .pipeline import OptimizerSpec

__all__ = ["build_optimizer", "LRSchedule", "lr_factor"]


def build_optimizer(spec: OptimizerSpec | Iterable[Any], cfg: TrainConfig, name: str = "") -> tuple[torch.optim.Optimizer, OptimizerSpec]:
    """The torch optimiser of one optimiser group.

    Args:
        spec: an :class:`OptimizerSpec`, or the parameters (or param-group dicts) alone.
        cfg: supplies the optimiser type, ``lr``, ``weight_decay``, ``betas`` and ``momentum``.
        name: the group's name, for error messages.

    Returns:
        ``(optimizer, spec)`` with ``spec`` normalised to an :class:`OptimizerSpec`.

    Raises:
        ValueError: a group without parameters or a non-positive ``every``.
    """
    if not isinstance(spec, OptimizerSpec):
        spec = OptimizerSpec(params=spec)
    params = list(spec.params)
    if not params:
        raise ValueError(f"optimiser {name!r} has no parameters")
    if spec.every < 1:
        raise ValueError(f"optimiser {name!r}: every must be >= 1, got {spec.every}")
    spec.params = params
    lr = cfg.lr if spec.lr is None else spec.lr
    wd = cfg.weight_decay if spec.weight_decay is None else spec.weight_decay
    if cfg.optimizer == "adamw":
        opt = torch.optim.AdamW(params, lr=lr, betas=tuple(cfg.betas), weight_decay=wd)
    elif cfg.optimizer == "adam":
        opt = torch.optim.Adam(params, lr=lr, betas=tuple(cfg.betas), weight_decay=wd)
    else:
        opt = torch.optim.SGD(params, lr=lr, momentum=cfg.momentum, weight_decay=wd)
    return opt, spec


def lr_factor(step: int, cfg: TrainConfig, total_steps: int) -> float:
    """Multiplier of the base learning rate for the step after ``step`` completed steps.

    Linear warm-up ``(step + 1) / warmup_steps`` over the first ``warmup_steps`` steps, then
    ``constant`` (1), ``cosine`` (``r + (1 - r) (1 + cos(pi t)) / 2``), ``linear``
    (``1 - (1 - r) t``) with ``t`` the fraction of the post-warm-up steps done and
    ``r = min_lr_ratio``, or ``step`` (``lr_gamma ** milestones passed``).
    """
    w = cfg.warmup_steps
    if step < w:
        return (step + 1) / w
    if cfg.schedule == "constant":
        return 1.0
    if cfg.schedule == "step":
        return cfg.lr_gamma ** sum(step >= m for m in cfg.lr_milestones)
    t = min(1.0, (step - w) / max(1, total_steps - w))
    r = cfg.min_lr_ratio
    if cfg.schedule == "cosine":
        return r + (1 - r) * 0.5 * (1 + math.cos(math.pi * t))
    return 1.0 - (1 - r) * t


class LRSchedule:
    """Sets an optimiser's learning rates from the global step (so a resumed run needs no replay).

    Args:
        optimizer: the optimiser; its current group learning rates are the base rates.
        cfg: the schedule's settings.
        total_steps: the run's length in steps.
    """

    def __init__(self, optimizer: torch.optim.Optimizer, cfg: TrainConfig, total_steps: int):
        self.optimizer, self.cfg, self.total_steps = optimizer, cfg, total_steps
        self.base_lrs = [g["lr"] for g in optimizer.param_groups]

    def apply(self, step: int) -> list[float]:
        """Set the learning rates for the step after ``step`` completed ones; returns them."""
        f = lr_factor(step, self.cfg, self.total_steps)
        lrs = [b * f for b in self.base_lrs]
        for g, lr in zip(self.optimizer.param_groups, lrs):
            g["lr"] = lr
        return lrs

    def state_dict(self) -> dict:
        return {"base_lrs": list(self.base_lrs)}

    def load_state_dict(self, state: dict) -> None:
        if len(state["base_lrs"]) != len(self.base_lrs):
            raise ValueError(f"schedule has {len(self.base_lrs)} param groups, the checkpoint {len(state['base_lrs'])}")
        self.base_lrs = list(state["base_lrs"])
