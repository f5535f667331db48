"""The training configuration: one dataclass, its field docs, and command-line overrides.

A run is configured by a :class:`TrainConfig` whose ``pipeline`` field holds the pipeline's own
config dataclass (defined beside the pipeline, which never imports ``hoikit.train``). Every field,
nested ones included, has a dotted name (``lr``, ``pipeline.width``) that overrides address.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import json
import textwrap
import types
import typing
from dataclasses import dataclass
from typing import Any

__all__ = [
    "TrainConfig",
    "field_docs",
    "config_to_dict",
    "flatten_config",
    "apply_overrides",
    "RESUME_FREE_FIELDS",
]

PRECISIONS = ("fp32", "bf16", "fp16")
OPTIMIZERS = ("adamw", "adam", "sgd")
SCHEDULES = ("constant", "cosine", "linear", "step")


@dataclass
class TrainConfig:
    """Everything the shared training loop needs; defaults run on a CPU in seconds."""

    seed: int = 0
    """Seed of python ``random``, numpy and torch (rank ``r`` of a DDP run trains with ``seed + r``)."""
    device: str = "auto"
    """``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``; DDP ranks use ``cuda:LOCAL_RANK``."""
    precision: str = "fp32"
    """``fp32``; ``bf16`` autocast (CPU or CUDA); ``fp16`` autocast with a gradient scaler (CUDA only)."""
    deterministic: bool = True
    """Train with torch's deterministic kernels (``torch.use_deterministic_algorithms``, warn-only),
    so two runs of one config, and a resumed run, are bit-identical on the same machine and thread
    count (without them, ops that accumulate in parallel differ from run to run). Their CPU cost is
    small (``benchmarks/bm_deterministic.py``); false: the default kernels."""
    optimizer: str = "adamw"
    """Optimiser of every optimiser group the pipeline declares: ``adamw``, ``adam`` or ``sgd``."""
    lr: float = 1e-3
    """Base learning rate (a group's own ``lr`` takes precedence)."""
    weight_decay: float = 0.0
    """Weight decay (decoupled for ``adamw``, L2 for ``adam`` and ``sgd``)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam(W) moment coefficients; on the command line ``0.9,0.99``."""
    momentum: float = 0.9
    """SGD momentum."""
    schedule: str = "constant"
    """Learning-rate shape after warm-up: ``constant``, ``cosine``, ``linear`` (to ``min_lr_ratio``) or ``step``."""
    warmup_steps: int = 0
    """Steps of linear warm-up from ``lr / warmup_steps`` to ``lr``."""
    min_lr_ratio: float = 0.0
    """Final learning rate of the ``cosine`` and ``linear`` schedules, as a fraction of ``lr``."""
    lr_milestones: tuple[int, ...] = ()
    """Steps at which the ``step`` schedule multiplies the learning rate by ``lr_gamma``."""
    lr_gamma: float = 0.1
    """Factor of the ``step`` schedule at each milestone."""
    grad_clip: float = 0.0
    """Clip each optimiser's gradients to this global L2 norm (0: no clipping)."""
    batch_size: int = 8
    """Global batch size in samples, split evenly over the DDP ranks."""
    eval_batch_size: int = 0
    """Batch size of evaluation (0: ``batch_size``)."""
    steps: int = 100
    """Optimisation steps of the whole run (0: ``epochs`` times the batches per epoch)."""
    epochs: int = 0
    """Epochs of the run when ``steps`` is 0."""
    shuffle: bool = True
    """Reshuffle the training set every epoch (seeded by ``seed`` and the epoch)."""
    num_workers: int = 0
    """Data-loader worker processes, alive for the whole run so dataset caches outlast an epoch
    (exact resume needs 0, or datasets that draw no random numbers in ``__getitem__``)."""
    eval_every: int = 0
    """Evaluate every this many steps (0: only at the end of the run)."""
    checkpoint_every: int = 0
    """Write a checkpoint every this many steps (0: only at the end or when stopped)."""
    keep_checkpoints: int = 3
    """How many of the newest step checkpoints to keep (0: keep all)."""
    log_every: int = 1
    """Write a JSONL record every this many steps (losses averaged over them)."""
    progress: bool = True
    """Draw a progress bar on stderr (rank 0)."""
    tensorboard: bool = True
    """Also write TensorBoard events when the ``tensorboard`` package is installed."""
    out_dir: str = "out/train"
    """Output folder: ``log.jsonl``, ``config.json``, ``checkpoints/``, ``tb/``, ``eval/`` (per-sample scores)."""
    resume: str = ""
    """Checkpoint to resume from: a path, or ``last`` for the newest one in ``out_dir`` (empty: fresh run).
    The run continues exactly, bit-identical to one never stopped, given ``deterministic`` (the
    default), the same thread count, and ``num_workers=0`` or datasets that draw no random numbers."""
    overwrite: bool = False
    """A fresh run into an ``out_dir`` that holds a run deletes that run's checkpoints, log, config,
    evaluations and TensorBoard events first (without it such a run is refused)."""
    branch: bool = False
    """With ``resume``: continue that checkpoint's run (weights, optimisers, data order, RNG) under
    changed settings, into a fresh ``out_dir``: an ablation branched from a shared warm-up. The
    changes are printed and logged (a ``branch`` record)."""
    pipeline: Any = None
    """The pipeline's own config dataclass (its fields are ``pipeline.<name>`` on the command line)."""

    def __post_init__(self) -> None:
        _choice("precision", self.precision, PRECISIONS)
        _choice("optimizer", self.optimizer, OPTIMIZERS)
        _choice("schedule", self.schedule, SCHEDULES)
        for name in ("batch_size", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("steps", "epochs", "eval_every", "checkpoint_every", "keep_checkpoints",
                     "warmup_steps", "num_workers", "eval_batch_size"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.steps == 0 and self.epochs == 0:
            raise ValueError("set steps or epochs (both are 0)")
        b = self.betas
        if (not isinstance(b, (tuple, list)) or len(b) != 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and 0 <= x < 1 for x in b)):
            raise ValueError(f"betas must be two numbers in [0, 1), beta1,beta2 (e.g. 0.9,0.999); got {b!r}")
        from .device import parse_device

        parse_device(self.device, "device")
        if self.lr <= 0 or self.grad_clip < 0 or not 0 <= self.min_lr_ratio <= 1:
            raise ValueError(f"expected lr > 0, grad_clip >= 0 and 0 <= min_lr_ratio <= 1; got lr={self.lr}, "
                             f"grad_clip={self.grad_clip}, min_lr_ratio={self.min_lr_ratio}")
        if self.branch and not self.resume:
            raise ValueError("branch=true needs resume=CHECKPOINT (the run to branch from)")
        if self.overwrite and self.resume and not self.branch:
            raise ValueError("overwrite=true starts afresh and deletes the run in out_dir; it cannot resume it "
                             f"(resume={self.resume!r})")
        if self.pipeline is not None and not dataclasses.is_dataclass(self.pipeline):
            raise ValueError(f"pipeline must be a dataclass instance or None, got {type(self.pipeline).__name__}")


# Fields that may differ between a checkpoint and the run that resumes it: they change where and
# how long the run goes and what it reports, not the computation of a step.
RESUME_FREE_FIELDS = frozenset({
    "device", "steps", "epochs", "eval_every", "eval_batch_size", "checkpoint_every", "keep_checkpoints",
    "log_every", "progress", "tensorboard", "out_dir", "resume", "branch", "num_workers", "deterministic",
    "overwrite",
})


def _choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass's fields (the string literal under each field).

    Args:
        cls: a dataclass type; base classes are read too.

    Returns:
        ``{field name: docstring}`` for every field whose source has one.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object:
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for a, b in zip(body, body[1:]):
            if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and isinstance(b, ast.Expr)
                    and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
                docs[a.target.id] = " ".join(b.value.value.split())
    return docs


def config_to_dict(cfg: Any) -> dict:
    """A (nested) dataclass as plain JSON-compatible dicts, with ``_class`` naming each dataclass."""
    if dataclasses.is_dataclass(cfg):
        out = {"_class": f"{type(cfg).__module__}.{type(cfg).__qualname__}"}
        out.update({f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)})
        return out
    if isinstance(cfg, (list, tuple)):
        return [config_to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {str(k): config_to_dict(v) for k, v in cfg.items()}
    return json.loads(json.dumps(cfg, default=str))


def flatten_config(d: dict, prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a :func:`config_to_dict` tree: ``{"lr": 1e-3, "pipeline.width": 16, ...}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and "_class" in v:
            out[f"{key}._class"] = v["_class"]
            out.update(flatten_config({kk: vv for kk, vv in v.items() if kk != "_class"}, key + "."))
        elif k != "_class":
            out[key] = v
    return out


def _field_names(cfg: Any, prefix: str = "") -> list[str]:
    names = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            names += _field_names(v, f"{prefix}{f.name}.")
        else:
            names.append(prefix + f.name)
    return names


def _coerce(text: Any, hint: Any, current: Any, key: str) -> Any:
    """Convert an override (a string from the command line, or a value) to the field's type."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if isinstance(text, str) and text.lower() in ("none", "null") and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        return _coerce(text, rest[0] if rest else Any, current, key)
    if not isinstance(text, str):
        return tuple(text) if origin is tuple and isinstance(text, list) else text
    try:
        if hint is bool or (hint is Any and isinstance(current, bool)):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError("expected true/false")
        if hint is int or (hint is Any and isinstance(current, int)):
            return int(text)
        if hint is float or (hint is Any and isinstance(current, float)):
            return float(text)
        if origin is tuple or (hint is Any and isinstance(current, tuple)):
            item = args[0] if args else (type(current[0]) if current else str)
            return tuple(_coerce(t.strip(), item, None, key) for t in text.split(",") if t.strip())
    except ValueError as e:
        raise ValueError(f"cannot set {key}={text!r}: expected {getattr(hint, '__name__', hint)} ({e})") from None
    return text


def apply_overrides(cfg: Any, overrides: dict[str, Any]) -> Any:
    """A copy of a config with some fields replaced.

    Args:
        cfg: a :class:`TrainConfig` (or any dataclass; nested dataclasses are addressed with dots).
        overrides: ``{dotted field name: value}``; string values are parsed to the field's type
            (``"true"``, ``"8"``, ``"0.9,0.99"``, ``"none"``). A name that is not a field of the
            config but is one of its ``pipeline`` config may be given bare (``width`` for
            ``pipeline.width``).

    Returns:
        A new config (the input is not modified); ``__post_init__`` checks run again.

    Raises:
        ValueError: an unknown field (with the closest names) or a value of the wrong type.
    """
    names = _field_names(cfg)
    groups: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        key = key.replace("-", "_")
        if key not in names and f"pipeline.{key}" in names:
            key = f"pipeline.{key}"
        if key not in names:
            leaves = {n.rpartition(".")[2]: n for n in reversed(names)}
            close = difflib.get_close_matches(key, names, n=3) or [
                leaves[m] for m in difflib.get_close_matches(key.rpartition(".")[2], list(leaves), n=3)]
            hint = f"; did you mean {', '.join(close)}?" if close else f"; fields: {', '.join(names)}"
            raise ValueError(f"unknown config field {key!r}{hint}")
        head, _, rest = key.partition(".")
        groups.setdefault(head, {})[rest] = value
    hints = typing.get_type_hints(type(cfg))
    changes = {}
    for head, sub in groups.items():
        if "" in sub:
            changes[head] = _coerce(sub[""], hints.get(head, Any), getattr(cfg, head), head)
        else:
            changes[head] = apply_overrides(getattr(cfg, head), sub)
    return dataclasses.replace(cfg, **changes)
