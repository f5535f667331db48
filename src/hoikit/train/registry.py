"""Pipelines and their named presets, by name, for the ``hoikit train`` command.

Pipelines never import ``hoikit.train``; they are registered from above (the CLI, a plugin module
given to ``hoikit train --import``, a test), or found by :func:`discover`: a subpackage
``hoikit.pipelines.<name>`` that exposes ``make_pipeline(cfg)`` and ``PRESETS`` (``{preset:
dict of TrainConfig fields, "pipeline" holding the pipeline's config dataclass}``) is registered as
``<name>`` with underscores written as hyphens (``da_pose`` -> ``da-pose``; lookups accept both).
"""

from __future__ import annotations

import copy
import difflib
import importlib
import pkgutil
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from .config import TrainConfig, apply_overrides

__all__ = ["PipelineEntry", "register_pipeline", "unregister_pipeline", "get_pipeline", "list_pipelines",
           "resolve_config", "discover"]


@dataclass(frozen=True)
class PipelineEntry:
    """A registered pipeline.

    Attributes:
        name: the name on the command line.
        factory: ``TrainConfig -> pipeline``.
        presets: ``{preset name: TrainConfig}`` (or a zero-argument callable returning one).
        description: one line for ``hoikit train --list``.
    """

    name: str
    factory: Callable[[TrainConfig], Any]
    presets: Mapping[str, TrainConfig | Callable[[], TrainConfig]]
    description: str = ""

    def preset(self, name: str) -> TrainConfig:
        """A fresh copy of a preset's config.

        Raises:
            ValueError: an unknown preset (with the known ones).
        """
        if name not in self.presets:
            raise ValueError(f"pipeline {self.name!r} has no preset {name!r}; presets: {', '.join(self.presets)}")
        p = self.presets[name]
        cfg = p() if callable(p) and not isinstance(p, TrainConfig) else p
        if not isinstance(cfg, TrainConfig):
            raise ValueError(f"preset {name!r} of {self.name!r} is a {type(cfg).__name__}, expected a TrainConfig")
        return copy.deepcopy(cfg)


_REGISTRY: dict[str, PipelineEntry] = {}
_discovered = False


def register_pipeline(name: str, factory: Callable[[TrainConfig], Any],
                      presets: Mapping[str, TrainConfig | Callable[[], TrainConfig] | dict],
                      description: str = "", replace: bool = False) -> PipelineEntry:
    """Register a pipeline under ``name``.

    Args:
        name: the command-line name.
        factory: builds the pipeline from the resolved config.
        presets: ``{preset name: TrainConfig, a callable returning one, or a dict of its fields}``.
        description: one line for the listing.
        replace: allow replacing an existing registration.

    Returns:
        The :class:`PipelineEntry`.

    Raises:
        ValueError: the name is taken (and ``replace`` is false), or there is no preset.
    """
    if name in _REGISTRY and not replace:
        raise ValueError(f"a pipeline named {name!r} is already registered (pass replace=True)")
    if not presets:
        raise ValueError(f"pipeline {name!r} needs at least one preset")
    fixed = {k: (TrainConfig(**v) if isinstance(v, dict) else v) for k, v in presets.items()}
    entry = PipelineEntry(name, factory, fixed, description)
    _REGISTRY[name] = entry
    return entry


def unregister_pipeline(name: str) -> None:
    """Forget a registration (no error if absent)."""
    _REGISTRY.pop(name, None)


def discover() -> None:
    """Register the built-in pipelines of ``hoikit.pipelines`` that follow the convention above (once)."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    try:
        pkg = importlib.import_module("hoikit.pipelines")
    except ImportError:
        return
    for info in pkgutil.iter_modules(getattr(pkg, "__path__", [])):
        name = info.name.replace("_", "-")  # the command-line spelling: da_pose -> da-pose
        if name in _REGISTRY:
            continue
        mod = importlib.import_module(f"hoikit.pipelines.{info.name}")
        make, presets = getattr(mod, "make_pipeline", None), getattr(mod, "PRESETS", None)
        if callable(make) and presets:
            doc = (mod.__doc__ or "").strip().splitlines()
            register_pipeline(name, make, presets, doc[0] if doc else "")


def list_pipelines() -> list[PipelineEntry]:
    """Every registered pipeline (built-ins discovered first), sorted by name."""
    discover()
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]


def get_pipeline(name: str) -> PipelineEntry:
    """The registered pipeline ``name``.

    Raises:
        ValueError: an unknown name (with the registered ones).
    """
    discover()
    if name not in _REGISTRY and name.replace("_", "-") in _REGISTRY:  # da_pose is da-pose
        name = name.replace("_", "-")
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"no pipeline named {name!r}{hint} (registered: {', '.join(sorted(_REGISTRY)) or 'none'})")
    return _REGISTRY[name]


def resolve_config(name: str, preset: str, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """A pipeline's preset with overrides applied (see :func:`~hoikit.train.config.apply_overrides`)."""
    return apply_overrides(get_pipeline(name).preset(preset), dict(overrides or {}))
