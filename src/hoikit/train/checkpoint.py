"""Checkpoints: atomic writes, validated reads, RNG state capture, and the config check of a resume.

A checkpoint is a ``torch.save`` dict (readable with ``torch.load(weights_only=True)``)::

    format      "hoikit.train/1"
    step, epoch, position      steps done, epoch and batch position of the data stream
    config      the run's config as JSON (see ``config_to_dict``)
    modules, optimizers, schedulers      {name: state_dict}
    scaler      the fp16 gradient scaler's state_dict, or None
    pipeline    the pipeline's own ``state_dict()``, or None
    rng         one entry per rank: {"python", "numpy", "torch", "cuda"}
    world_size, metrics, torch_version
    digest      BLAKE2 of all the above (bit flips are caught on load)
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import os
import pickle
import random
import re
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch

from .config import RESUME_FREE_FIELDS, config_to_dict, flatten_config

__all__ = [
    "FORMAT",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "find_latest",
    "checkpoint_path",
    "prune_checkpoints",
    "rng_state",
    "set_rng_state",
    "preserve_rng",
    "config_mismatches",
]

FORMAT = "hoikit.train/1"
_REQUIRED = ("step", "epoch", "position", "config", "modules", "optimizers", "schedulers", "rng")
_NAME = re.compile(r"^step_(\d+)\.pt$")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: corrupt, not a hoikit checkpoint, or from another config."""


def checkpoint_path(out_dir: str | Path, step: int) -> Path:
    """``<out_dir>/checkpoints/step_<step:08d>.pt``."""
    return Path(out_dir) / "checkpoints" / f"step_{step:08d}.pt"


def _step_files(out_dir: str | Path) -> list[tuple[int, Path]]:
    d = Path(out_dir) / "checkpoints"
    found = [(int(m.group(1)), p) for p in d.glob("step_*.pt") if (m := _NAME.match(p.name))] if d.is_dir() else []
    return sorted(found)


def find_latest(out_dir: str | Path) -> Path | None:
    """The checkpoint with the most steps under ``out_dir``, or ``None``."""
    files = _step_files(out_dir)
    return files[-1][1] if files else None


def prune_checkpoints(out_dir: str | Path, keep: int) -> None:
    """Delete all but the ``keep`` newest step checkpoints (``keep=0``: keep all)."""
    if keep > 0:
        for _, p in _step_files(out_dir)[:-keep]:
            p.unlink(missing_ok=True)


def _digest(obj: Any, h=None) -> str:
    """A BLAKE2 digest of a checkpoint's contents: every tensor's dtype, shape and bytes, every value."""
    top = h is None
    h = h or hashlib.blake2b(digest_size=16)
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, dict):
        h.update(b"{")
        for k in sorted(obj, key=str):
            h.update(repr(k).encode())
            _digest(obj[k], h)
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(b"[")
        for v in obj:
            _digest(v, h)
        h.update(b"]")
    else:
        h.update(repr(obj).encode())
    return h.hexdigest() if top else ""


def save_checkpoint(payload: dict, path: str | Path) -> Path:
    """Write a checkpoint atomically: to a temporary file in the same folder, fsync, then ``os.replace``.

    A crash mid-write leaves the previous file (if any) untouched and no partial file at ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            body = {"format": FORMAT, **payload}
            torch.save({**body, "digest": _digest(body)}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_checkpoint(path: str | Path) -> dict:
    """Read and validate a checkpoint (on the CPU).

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: a truncated or corrupt file, or one that is not a hoikit training
            checkpoint (wrong format tag or missing entries); the message names the path and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError,
            KeyError, IndexError, TypeError, UnicodeDecodeError) as e:
        if zipfile.is_zipfile(path) and isinstance(e, pickle.UnpicklingError) and "Weights only" in str(e):
            why = next((ln.strip() for ln in str(e).splitlines() if "Unsupported global" in ln), "")
            raise CheckpointError(f"{path} is not a hoikit training checkpoint: it pickles objects other than "
                                  f"tensors and plain data ({why[:200]})") from e
        size = path.stat().st_size
        raise CheckpointError(f"checkpoint {path} is corrupt or truncated ({size} bytes): "
                              f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        got = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path} is not a hoikit training checkpoint (format {got!r}, expected {FORMAT!r})")
    missing = [k for k in _REQUIRED if k not in ckpt]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks {', '.join(missing)} (an incomplete {FORMAT} file)")
    digest = ckpt.pop("digest", None)
    if digest != _digest(ckpt):
        raise CheckpointError(f"checkpoint {path} is corrupt: its contents do not match the digest stored with "
                              f"them ({'no digest' if digest is None else 'checksum mismatch'})")
    try:
        json.loads(ckpt["config"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {path} holds an unreadable config ({e})") from e
    return ckpt


def _show(v: Any) -> str:
    s = json.dumps(v)
    return s if len(s) <= 60 else s[:57] + "..."


_NO_DEFAULT = object()


def _field_default(flat: dict[str, Any], key: str) -> Any:
    """The dataclass default of the dotted ``key`` of a flattened config, as JSON; ``_NO_DEFAULT``
    when the owning class cannot be imported or the field has no default."""
    parent, _, name = key.rpartition(".")
    cls_path = flat.get(f"{parent}._class" if parent else "_class")
    if not isinstance(cls_path, str) or "." not in cls_path:
        return _NO_DEFAULT
    module, _, qual = cls_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), qual)
    except (ImportError, AttributeError):
        return _NO_DEFAULT
    field = next((f for f in dataclasses.fields(cls) if f.name == name), None) if dataclasses.is_dataclass(cls) else None
    if field is None:
        return _NO_DEFAULT
    if field.default is not dataclasses.MISSING:
        value = field.default
    elif field.default_factory is not dataclasses.MISSING:
        value = field.default_factory()
    else:
        return _NO_DEFAULT
    return config_to_dict(value)


def _is_default(flat: dict[str, Any], key: str) -> bool:
    d = _field_default(flat, key)
    return d is not _NO_DEFAULT and json.dumps(d) == json.dumps(flat[key])


def config_mismatches(saved: dict, current: dict) -> list[str]:
    """The differences that forbid a resume, as ``"lr: 0.001 (checkpoint) != 0.01 (now)"`` lines.

    Args:
        saved, current: configs as :func:`~hoikit.train.config.config_to_dict` trees. Fields in
            ``RESUME_FREE_FIELDS`` (length, intervals, output, device) may differ. A field the
            checkpoint lacks is no mismatch when it is at its dataclass default now: the checkpoint
            predates the field, and new fields default to the behaviour that came before them.
    """
    a, b = flatten_config(saved), flatten_config(current)
    classes = {**b, "_class": current.get("_class")}
    out = []
    for k in sorted(set(a) | set(b)):
        if k in RESUME_FREE_FIELDS:
            continue
        if k not in a:
            if _is_default(classes, k):
                continue
            out.append(f"{k}: absent (checkpoint) != {_show(b[k])} (now)")
        elif k not in b:
            out.append(f"{k}: {_show(a[k])} (checkpoint) != absent (now)")
        elif json.dumps(a[k]) != json.dumps(b[k]):
            out.append(f"{k}: {_show(a[k])} (checkpoint) != {_show(b[k])} (now)")
    return out


def rng_state() -> dict:
    """This process's python, numpy, torch and CUDA RNG states (plain types and tensors only)."""
    version, internal, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": [version, list(internal), gauss],
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)],
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_state(state: dict) -> None:
    """Restore the states of :func:`rng_state` (CUDA states only when the device count matches)."""
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"])
    cuda = state.get("cuda") or []
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda)


@contextmanager
def preserve_rng() -> Iterator[None]:
    """Run a block (an evaluation) without moving any RNG of the training run."""
    state = rng_state()
    try:
        yield
    finally:
        set_rng_state(state)
