"""Slim weights files: a ``hoikit.train`` checkpoint cut to its config and the modules inference
needs (no optimiser state), small enough to ship inside the package. Shared by the pipelines'
``weights`` modules; not a pipeline itself."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import torch

__all__ = ["META_FIELDS", "REQUIRED_META", "check_meta", "export_weights", "read_weights", "resolve_shipped"]

#: What a weights file records about itself (``meta``), the same fields for every pipeline.
META_FIELDS: dict[str, str] = {
    "command": "the training command (str)",
    "data": "the commands that generated its training and evaluation data ({name: command})",
    "seed": "the training seed (int)",
    "steps": "the optimiser steps trained (int)",
    "trained": "when, on what machine, and how long (str)",
    "metrics": "held-out results ({set name: {metric: value}})",
    "evaluation": "the command that gave ``metrics`` (str)",
    "notes": "anything else a user should know (str)",
}
#: The fields every shipped weights file has.
REQUIRED_META = ("command", "data", "seed", "steps", "metrics", "evaluation")


def check_meta(meta: dict | None, required: tuple[str, ...] = ()) -> dict:
    """``meta`` as a dict of :data:`META_FIELDS` only.

    Raises:
        ValueError: a field outside :data:`META_FIELDS`, or one of ``required`` missing.
    """
    meta = dict(meta or {})
    unknown = sorted(set(meta) - set(META_FIELDS))
    if unknown:
        raise ValueError(f"weights meta: unknown fields {unknown}; the fields are {sorted(META_FIELDS)}")
    missing = [k for k in required if k not in meta]
    if missing:
        raise ValueError(f"weights meta: missing {missing} (required: {list(required)})")
    return meta


def export_weights(checkpoint: str | Path, out: str | Path, fmt: str, modules: Sequence[str] = ("net",),
                   meta: dict | None = None, command: str = "hoikit train",
                   pipeline_changes: dict | None = None) -> Path:
    """Write the weights file of a training checkpoint (atomically) and return its path.

    Args:
        checkpoint: a checkpoint of ``hoikit train``.
        out: the weights file to write.
        fmt: the format tag stored in the file (what :func:`read_weights` checks).
        modules: the checkpoint's modules to keep.
        meta: JSON-able facts to store, fields of :data:`META_FIELDS` (command, data, seed, metrics, ...).
        command: the training command named in the error for a checkpoint lacking a module.
        pipeline_changes: fields of the stored pipeline config to replace, e.g. a test-time setting
            that differs from the training run's; each must already be in the config.

    Raises:
        ValueError: the checkpoint lacks one of ``modules``, ``pipeline_changes`` names a field
            its pipeline config does not have, or ``meta`` a field outside :data:`META_FIELDS`.
    """
    from ..train import load_checkpoint

    meta = check_meta(meta)
    ck = load_checkpoint(checkpoint)
    have = ck.get("modules") or {}
    lacking = [m for m in modules if m not in have]
    if lacking:
        raise ValueError(f"{checkpoint} has no {lacking} module(s) (it has {sorted(have)}): not a checkpoint of `{command}`")
    config = ck["config"]
    if pipeline_changes:
        import json

        cfg = json.loads(config) if isinstance(config, str) else dict(config)
        pc = dict(cfg.get("pipeline") or {})
        # configs saved before a field existed lack it: only fields the pipeline class has are allowed
        known = set(pc) | _config_fields(pc.get("_class", ""))
        unknown = sorted(set(pipeline_changes) - known)
        if unknown:
            raise ValueError(f"pipeline_changes names {unknown}, which the checkpoint's pipeline config "
                             f"({pc.get('_class', '?')}) does not have")
        pc.update(pipeline_changes)
        cfg["pipeline"] = pc
        config = json.dumps(cfg) if isinstance(config, str) else cfg
    doc = {"format": fmt, "config": config, "step": int(ck["step"]),
           "modules": {m: have[m] for m in modules}, "meta": meta}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    torch.save(doc, tmp)
    os.replace(tmp, out)
    return out


def _config_fields(class_path: str) -> set[str]:
    """The dataclass fields of the config class named ``module.Class`` (empty when it cannot be imported)."""
    import dataclasses
    import importlib

    mod, _, name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError, ValueError):
        return set()
    return {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()


def read_weights(path: str | Path, fmt: str) -> dict[str, Any] | None:
    """The contents of a weights file of format ``fmt``, or None when ``path`` is another kind of
    file (e.g. a full training checkpoint, which ``hoikit.train.load_checkpoint`` reads)."""
    try:
        d = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - not ours: the caller tries the training-checkpoint reader
        return None
    return d if isinstance(d, dict) and d.get("format") == fmt else None


def resolve_shipped(spec: str | Path, shipped: Path, pipeline: str) -> Path:
    """``"shipped"`` -> ``shipped`` (with a clear error when this install lacks it); else the path.

    Raises:
        FileNotFoundError: ``"shipped"`` asked for and the file is missing.
    """
    if str(spec) == "shipped":
        if not shipped.is_file():
            raise FileNotFoundError(f"the shipped {pipeline} weights are missing ({shipped}); reinstall hoikit or pass "
                                    f"--ckpt with a checkpoint of `hoikit train {pipeline}`")
        return shipped
    return Path(spec)
