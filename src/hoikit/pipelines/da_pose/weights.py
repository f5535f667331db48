"""Shipped and exported da_pose weights: a training checkpoint slimmed to the config and ``g``'s
weights (no optimiser state, no discriminators), small enough to ship inside the package.

``hoikit eval|predict da-pose --ckpt shipped`` (the default) uses :data:`SHIPPED`, trained with the
command in ``docs/reproduction.md``; ``export_weights`` makes such a file from any checkpoint of
``hoikit train da-pose``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

__all__ = ["WEIGHTS_FORMAT", "SHIPPED", "export_weights", "read_weights", "resolve_checkpoint"]

WEIGHTS_FORMAT = "hoikit-da-pose-weights-1"
#: The weights trained on the ``cpu`` preset that ship with hoikit.
SHIPPED = Path(__file__).with_name("shipped") / "da_pose_cpu.pt"


def export_weights(checkpoint: str | Path, out: str | Path, meta: dict | None = None) -> Path:
    """Write the slim weights file of a ``hoikit train da-pose`` checkpoint (atomically).

    Args:
        checkpoint: the training checkpoint.
        out: the weights file to write.
        meta: extra JSON-able facts to store (data, seed, metrics).
    """
    from ...train import load_checkpoint

    ck = load_checkpoint(checkpoint)
    if "net" not in (ck.get("modules") or {}):
        raise ValueError(f"{checkpoint} has no 'net' module: not a checkpoint of `hoikit train da-pose`")
    doc = {"format": WEIGHTS_FORMAT, "config": ck["config"], "step": int(ck["step"]),
           "modules": {"net": ck["modules"]["net"]}, "meta": dict(meta or {})}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    torch.save(doc, tmp)
    os.replace(tmp, out)
    return out


def read_weights(path: str | Path) -> dict[str, Any] | None:
    """The contents of a weights file, or None when ``path`` is another kind of file (e.g. a full
    training checkpoint, which ``hoikit.train.load_checkpoint`` reads)."""
    try:
        d = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - not ours: the caller tries the training-checkpoint reader
        return None
    return d if isinstance(d, dict) and d.get("format") == WEIGHTS_FORMAT else None


def resolve_checkpoint(spec: str | Path) -> Path:
    """``"shipped"`` -> :data:`SHIPPED` (with a clear error when this install lacks it); else the path."""
    if str(spec) == "shipped":
        if not SHIPPED.is_file():
            raise FileNotFoundError(f"the shipped da_pose weights are missing ({SHIPPED}); reinstall hoikit or pass "
                                    "--ckpt with a checkpoint of `hoikit train da-pose`")
        return SHIPPED
    return Path(spec)
