"""Shipped and exported sparse_view models: a training checkpoint slimmed to the config and the
scene's weights (no optimiser state, no per-sample pose offsets), with the facts of
:data:`hoikit.pipelines._weights.META_FIELDS`. :func:`~hoikit.pipelines.sparse_view.load_scene`
reads both these files and full checkpoints of ``hoikit train sparse-view``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .. import _weights

__all__ = ["WEIGHTS_FORMAT", "export_weights", "read_weights"]

WEIGHTS_FORMAT = "hoikit-sparse-view-weights-1"


def export_weights(checkpoint: str | Path, out: str | Path, meta: dict | None = None) -> Path:
    """Write the slim weights file of a ``hoikit train sparse-view`` checkpoint (atomically).

    Args:
        checkpoint: the training checkpoint.
        out: the weights file to write.
        meta: facts to store, fields of :data:`hoikit.pipelines._weights.META_FIELDS`.
    """
    return _weights.export_weights(checkpoint, out, WEIGHTS_FORMAT, ("scene",), meta, "hoikit train sparse-view")


def read_weights(path: str | Path) -> dict[str, Any] | None:
    """The contents of a weights file, or None when ``path`` is another kind of file."""
    return _weights.read_weights(path, WEIGHTS_FORMAT)
