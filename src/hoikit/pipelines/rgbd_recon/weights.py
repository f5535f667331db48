"""Shipped and exported rgbd_recon weights: a training checkpoint slimmed to the config and the
network's weights (no optimiser state), small enough to ship inside the package.

``hoikit eval|predict rgbd-recon --ckpt shipped`` (the default) uses :data:`SHIPPED`, trained with
the command in ``docs/results.md`` (the Sensors 2026 RGB-D method, "The shipped model");
``export_weights`` makes such a file from any checkpoint of ``hoikit train rgbd-recon``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .. import _weights

__all__ = ["WEIGHTS_FORMAT", "SHIPPED", "export_weights", "read_weights", "resolve_checkpoint"]

WEIGHTS_FORMAT = "hoikit-rgbd-recon-weights-1"
#: The weights trained on the ``cpu`` preset that ship with hoikit.
SHIPPED = Path(__file__).with_name("shipped") / "rgbd_recon_cpu.pt"


def export_weights(checkpoint: str | Path, out: str | Path, meta: dict | None = None) -> Path:
    """Write the slim weights file of a ``hoikit train rgbd-recon`` checkpoint (atomically).

    Args:
        checkpoint: the training checkpoint.
        out: the weights file to write.
        meta: facts to store, fields of :data:`hoikit.pipelines._weights.META_FIELDS`.
    """
    return _weights.export_weights(checkpoint, out, WEIGHTS_FORMAT, ("net",), meta, "hoikit train rgbd-recon")


def read_weights(path: str | Path) -> dict[str, Any] | None:
    """The contents of a weights file, or None for another kind of file (e.g. a training checkpoint)."""
    return _weights.read_weights(path, WEIGHTS_FORMAT)


def resolve_checkpoint(spec: str | Path) -> Path:
    """``"shipped"`` -> :data:`SHIPPED` (with a clear error when this install lacks it); else the path."""
    return _weights.resolve_shipped(spec, SHIPPED, "rgbd-recon")
