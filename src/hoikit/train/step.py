"""One optimiser update: autocast forward, backward, DDP gradient mean, non-finite check, clip, step."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import torch

from .distributed import DistInfo, all_reduce_mean_
from .pipeline import StepContext

__all__ = ["NonFiniteLossError", "UpdateResult", "autocast_context", "make_scaler", "run_update"]


class NonFiniteLossError(RuntimeError):
    """Training stopped on a NaN or infinite loss (or gradient norm), before the poisoned update.

    Attributes:
        step: 1-based number of the step whose loss was not finite.
        loss: the loss's name (``grad_norm/<optimizer>`` for a non-finite gradient norm).
        value: the value (nan, inf or -inf).
        phase: the phase the step was in.
        optimizer: the optimiser the loss was for.
        checkpoint: the last checkpoint written (all finite), or ``None`` if none was.
    """

    def __init__(self, step: int, loss: str, value: float, phase: str, optimizer: str, checkpoint: Path | None):
        self.step, self.loss, self.value = step, loss, value
        self.phase, self.optimizer, self.checkpoint = phase, optimizer, checkpoint
        last = f"last good checkpoint: {checkpoint}" if checkpoint else "no checkpoint was written before it"
        super().__init__(f"loss {loss!r} is {value} at step {step} (phase {phase!r}, optimizer {optimizer!r}); "
                         f"training stopped before the update, no checkpoint written for it; {last}")


@dataclass
class UpdateResult:
    """What one optimiser update reports.

    Attributes:
        losses: every returned loss, averaged over the ranks (float).
        grad_norm: the gradient norm before clipping, or ``None`` without clipping.
    """

    losses: dict[str, float]
    grad_norm: float | None


def autocast_context(precision: str, device: torch.device):
    """``torch.autocast`` for ``bf16``/``fp16`` on the device's type, a null context for ``fp32``.

    Raises:
        ValueError: ``fp16`` on a CPU (use ``bf16`` there).
    """
    if precision == "fp32":
        return contextlib.nullcontext()
    if precision == "fp16" and device.type != "cuda":
        raise ValueError(f"precision fp16 needs a CUDA device (got {device}); use bf16 on the CPU")
    dtype = torch.bfloat16 if precision == "bf16" else torch.float16
    return torch.autocast(device_type=device.type, dtype=dtype)


def make_scaler(precision: str, device: torch.device) -> torch.amp.GradScaler | None:
    """A gradient scaler for ``fp16`` (CUDA), else ``None``."""
    return torch.amp.GradScaler(device.type) if precision == "fp16" else None


def _check_losses(out: Any, ctx: StepContext) -> dict[str, torch.Tensor]:
    if not (isinstance(out, dict) or isinstance(out, Mapping)) or not out:
        raise ValueError(f"training_step must return a non-empty dict of scalar losses (optimizer {ctx.optimizer!r}, "
                         f"step {ctx.step}); got {type(out).__name__}")
    for k, v in out.items():
        if not isinstance(v, torch.Tensor) or v.numel() != 1:
            shape = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
            raise ValueError(f"loss {k!r} of training_step must be a scalar tensor, got {shape}")
    return dict(out)


def run_update(pipeline: Any, batch: Any, ctx: StepContext, optimizer: torch.optim.Optimizer, params: list[torch.Tensor],
               dist_info: DistInfo, precision: str, scaler: torch.amp.GradScaler | None, grad_clip: float,
               last_checkpoint: Path | None) -> UpdateResult:
    """Run ``training_step`` for one optimiser and step it on the sum of the phase's losses.

    Args:
        pipeline: the pipeline.
        batch: this rank's batch, on the device.
        ctx: the step's context (its ``optimizer`` and ``losses`` select what is optimised).
        optimizer: the optimiser to step.
        params: its parameters (the gradients averaged over ranks and clipped).
        dist_info: the DDP layout.
        precision: ``fp32``, ``bf16`` or ``fp16``.
        scaler: the fp16 gradient scaler, or ``None``.
        grad_clip: max gradient norm (0: no clipping).
        last_checkpoint: named by the error when a loss is not finite.

    Returns:
        The :class:`UpdateResult`.

    Raises:
        NonFiniteLossError: a returned loss (on any rank) or the gradient norm is NaN or infinite;
            the optimiser has not stepped.
        ValueError: ``training_step`` returned no losses, non-scalars, or none that the phase optimises.
    """
    with autocast_context(precision, ctx.device):
        losses = _check_losses(pipeline.training_step(batch, ctx), ctx)
    active = [v for k, v in losses.items() if ctx.losses is None or k in ctx.losses]
    if not active:
        raise ValueError(f"optimizer {ctx.optimizer!r} has no loss to step on in phase {ctx.phase!r}: training_step "
                         f"returned {sorted(losses)}, the phase optimises {sorted(ctx.losses or ())}")
    total = active[0] if len(active) == 1 else torch.stack([v.float().reshape(()) for v in active]).sum()
    optimizer.zero_grad(set_to_none=True)
    (scaler.scale(total) if scaler is not None else total).backward()
    if dist_info.distributed:
        values = torch.stack([v.detach().float().reshape(()) for v in losses.values()])
        has = torch.tensor([p.grad is not None for p in params], dtype=torch.float32, device=values.device)
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        extra = torch.cat([values, has])
        all_reduce_mean_(grads + [extra], dist_info.world_size)
        values = extra[:len(losses)]
        for p, g, h in zip(params, grads, extra[len(losses):].tolist()):
            if p.grad is None and h > 0:
                p.grad = g
        floats = values.tolist()
    elif len(losses) == 1 or ctx.device.type == "cpu":
        floats = [v.item() for v in losses.values()]  # no device sync to save on a CPU
    else:
        floats = torch.stack([v.detach().float().reshape(()) for v in losses.values()]).tolist()  # one sync
    for (name, _), v in zip(losses.items(), floats):
        if not math.isfinite(v):
            raise NonFiniteLossError(ctx.step, name, v, ctx.phase, ctx.optimizer, last_checkpoint)
    norm = None
    if scaler is not None:
        scaler.unscale_(optimizer)
    if grad_clip > 0:
        norm = float(torch.nn.utils.clip_grad_norm_([p for p in params if p.grad is not None], grad_clip))
        if scaler is None and not math.isfinite(norm):
            raise NonFiniteLossError(ctx.step, f"grad_norm/{ctx.optimizer}", norm, ctx.phase, ctx.optimizer, last_checkpoint)
    if scaler is not None:
        scaler.step(optimizer)
    else:
        optimizer.step()
    return UpdateResult(dict(zip(losses, floats)), norm)
