"""The pipelines' training phases: :class:`PhaseSpec`, read by the shared trainer.

Pipelines do not import ``hoikit.train`` (the trainer imports them through its registry), so
each pipeline's ``phases()`` returns these structural twins of ``hoikit.train.Phase``: the
trainer reads their four attributes. Shared by the pipelines; not a pipeline itself.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PhaseSpec"]


@dataclass(frozen=True)
class PhaseSpec:
    """A phase of a training schedule, with the fields of ``hoikit.train.Phase``.

    Attributes:
        name: the phase's name (logged with every step).
        steps: its length in steps (None: to the end of training).
        optimizers: names of the optimisers that step in it (None: all).
        losses: names of the loss terms summed into its objective (None: all).
    """

    name: str
    steps: int | None = None
    optimizers: tuple[str, ...] | None = None
    losses: tuple[str, ...] | None = None
