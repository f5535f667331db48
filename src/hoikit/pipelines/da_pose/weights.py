"""Shipped and exported da_pose weights: a training checkpoint slimmed to the config and ``g``'s
weights (no optimiser state, no discriminators), small enough to ship inside the package.

``hoikit eval|predict da-pose --ckpt shipped`` (the default) uses :data:`SHIPPED`, trained with the
command in ``docs/results.md`` ("The shipped model"); ``export_weights`` makes such a file from any
checkpoint of ``hoikit train da-pose``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .. import _weights

__all__ = ["WEIGHTS_FORMAT", "SHIPPED", "export_weights", "read_weights", "resolve_checkpoint"]

WEIGHTS_FORMAT = "hoikit-da-pose-weights-1"
#: The weights trained on the ``cpu`` preset that ship with hoikit.
SHIPPED = Path(__file__).with_name("shipped") / "da_pose_cpu.pt"


def export_weights(checkpoint: str | Path, out: str | Path, meta: dict | None = None,
                   pipeline_changes: dict | None = None) -> Path:
    """Write the slim weights file of a ``hoikit train da-pose`` checkpoint (atomically).

    Args:
        checkpoint: the training checkpoint.
        out: the weights file to write.
        meta: facts to store, fields of :data:`hoikit.pipelines._weights.META_FIELDS`.
        pipeline_changes: :class:`DAPoseConfig` fields to store instead of the run's, e.g.
            ``REFINEMENTS["adam"]`` for a run trained before that recipe existed.
    """
    return _weights.export_weights(checkpoint, out, WEIGHTS_FORMAT, ("net",), meta, "hoikit train da-pose",
                                   pipeline_changes)


def read_weights(path: str | Path) -> dict[str, Any] | None:
    """The contents of a weights file, or None when ``path`` is another kind of file (e.g. a full
    training checkpoint, which ``hoikit.train.load_checkpoint`` reads)."""
    return _weights.read_weights(path, WEIGHTS_FORMAT)


def resolve_checkpoint(spec: str | Path) -> Path:
    """``"shipped"`` -> :data:`SHIPPED` (with a clear error when this install lacks it); else the path."""
    return _weights.resolve_shipped(spec, SHIPPED, "da-pose")
