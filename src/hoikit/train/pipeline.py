"""What a pipeline gives the training loop: modules, optimiser groups, data, a step, an evaluation.

A pipeline is any object with the methods of :class:`Pipeline` (structural typing: pipelines do
not import ``hoikit.train``). Optional methods, looked up by name:

- ``phases() -> list[Phase]``: a multi-phase schedule (default: one phase, everything trains).
- ``eval_dataset() -> Dataset | None`` and ``evaluate(loader, ctx) -> dict[str, float]``. The
  dict may also hold ``"per_sample": {name: (N,) scores}``: the trainer writes those to
  ``out_dir/eval/step_XXXXXXXX.json`` (for ``hoikit eval compare``) and logs the rest.
- ``collate(samples) -> batch``: the data loaders' ``collate_fn``.
- ``state_dict() -> dict`` / ``load_state_dict(d)``: extra state to checkpoint (an EMA, a memory).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Protocol, Sequence, runtime_checkable

import torch

__all__ = ["Pipeline", "StepContext", "Phase", "OptimizerSpec", "PhasePlan"]


@dataclass(frozen=True)
class StepContext:
    """Where the loop stands when it calls ``training_step`` or ``evaluate``.

    Attributes:
        step: the 1-based number of the step being run (the log's ``step``); in ``evaluate``, the
            number of steps done.
        epoch: 0-based epoch of the batch.
        phase: name of the current :class:`Phase`.
        optimizer: name of the optimiser this call's losses will step (``""`` in ``evaluate``).
        losses: names of the losses the phase optimises, or ``None`` for all that are returned;
            a step may skip computing the others.
        device: the device modules and batches are on.
        rank: this process's DDP rank (0 without DDP).
        world_size: number of DDP processes (1 without DDP).
    """

    step: int
    epoch: int
    phase: str
    optimizer: str
    losses: tuple[str, ...] | None
    device: torch.device
    rank: int = 0
    world_size: int = 1


@dataclass(frozen=True)
class Phase:
    """One stretch of a multi-phase schedule.

    Attributes:
        name: shown in the log and the progress bar.
        steps: how many steps the phase lasts; ``None`` for the last, open-ended phase.
        optimizers: the optimisers that step in this phase, in this order (``None``: all, in the
            order the pipeline declares them). Each gets its own ``training_step`` call per step
            on the same batch, so a GAN's discriminator and generator alternate with fresh
            forward passes (the generator's sees the discriminator just updated).
        losses: the losses summed into each optimiser's objective (``None``: every loss returned);
            the others are logged but not optimised.
    """

    name: str
    steps: int | None = None
    optimizers: tuple[str, ...] | None = None
    losses: tuple[str, ...] | None = None


@dataclass
class OptimizerSpec:
    """An optimiser group of a pipeline; the loop builds the optimiser from the config.

    Attributes:
        params: parameters, or param-group dicts (``{"params": [...], "lr": 1e-4}``).
        lr: learning rate of this optimiser (``None``: the config's ``lr``).
        weight_decay: weight decay of this optimiser (``None``: the config's).
        every: step this optimiser on every ``every``-th step only (steps ``every``, ``2 every``, ...).
    """

    params: Iterable[Any]
    lr: float | None = None
    weight_decay: float | None = None
    every: int = 1


@runtime_checkable
class Pipeline(Protocol):
    """The methods every pipeline has (the optional ones are listed in the module docstring)."""

    def modules(self) -> Mapping[str, torch.nn.Module]:
        """Named modules: moved to the device, switched train/eval, checkpointed, synchronised."""

    def optimizers(self) -> Mapping[str, OptimizerSpec | Iterable[Any]]:
        """Named optimiser groups: an :class:`OptimizerSpec` or just the parameters."""

    def train_dataset(self) -> torch.utils.data.Dataset:
        """The training set (map-style); the loop samples, batches and shards it."""

    def training_step(self, batch: Any, ctx: StepContext) -> Mapping[str, torch.Tensor]:
        """Scalar losses ``{name: () tensor}`` of one batch for optimiser ``ctx.optimizer``."""


class PhasePlan:
    """Which phase a step is in.

    Args:
        phases: the pipeline's phases (``None`` or empty: one phase ``"train"``).
        optimizer_names: the names the pipeline's ``optimizers()`` declares, in order.

    Raises:
        ValueError: an open-ended phase before the last, a non-positive length, an unknown optimiser.
    """

    def __init__(self, phases: Sequence[Phase] | None, optimizer_names: Sequence[str]):
        phases = list(phases or [Phase("train")])
        self.ends: list[float] = []
        end = 0.0
        for i, p in enumerate(phases):
            if p.steps is None and i != len(phases) - 1:
                raise ValueError(f"phase {p.name!r} has no length but is not the last phase")
            if p.steps is not None and p.steps < 1:
                raise ValueError(f"phase {p.name!r} must last >= 1 step, got {p.steps}")
            unknown = set(p.optimizers or ()) - set(optimizer_names)
            if unknown:
                raise ValueError(f"phase {p.name!r} names unknown optimisers {sorted(unknown)}; "
                                 f"the pipeline declares {list(optimizer_names)}")
            end = float("inf") if p.steps is None else end + p.steps
            self.ends.append(end)
        self.phases = phases
        self.order = {p.name: tuple(p.optimizers) if p.optimizers else tuple(optimizer_names) for p in phases}

    def at(self, done: int) -> Phase:
        """The phase of the step after ``done`` completed steps (the last phase past the schedule)."""
        for p, end in zip(self.phases, self.ends):
            if done < end:
                return p
        return self.phases[-1]
