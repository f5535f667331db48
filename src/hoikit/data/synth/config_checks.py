"""Checks of :class:`~hoikit.data.synth.scene.DataConfig` values (types and ranges), run when a
config is made: each error names the field (``--set NAME=VALUE`` of ``hoikit data generate``), what
it expects and the fix, before any sample is drawn."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .grasp import SCENE_HAND_POSE_KINDS
from .objects import FAMILIES

__all__ = ["check_data_config", "MAX_IMAGE_SIZE", "MEMORY_BYTES_PER_PIXEL", "DISK_BYTES_PER_PIXEL"]

#: Largest image side, pixels (the presets use 128-256).
MAX_IMAGE_SIZE = 4096
#: Generation memory per pixel and view of a ``paired`` sample (peak over the engine's baseline;
#: measured 341 MB at 2048x2048).
MEMORY_BYTES_PER_PIXEL = 85
#: Shard bytes per pixel and view of a ``paired`` sample (measured 70 MB at 2048x2048).
DISK_BYTES_PER_PIXEL = 17


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


def _int(name: str, v: Any, lo: int, example: int) -> None:
    if not _is_int(v) or v < lo:
        raise ValueError(f"{name}={v!r}: expected an integer >= {lo}; fix: e.g. {name}={example}")


def _num(name: str, v: Any, lo: float, hi: float | None, example: float, lo_open: bool = False) -> None:
    ok = _is_num(v) and (v > lo if lo_open else v >= lo) and (hi is None or v <= hi)
    if not ok:
        rng = f"{'(' if lo_open else '['}{lo:g}, {'inf)' if hi is None else f'{hi:g}]'}"
        raise ValueError(f"{name}={v!r}: expected a finite number in {rng}; fix: e.g. {name}={example:g}")


def _range(name: str, v: Any, lo: float, hi: float | None, example: tuple[float, float]) -> None:
    ex = f"{name}=[{example[0]:g},{example[1]:g}]"
    if not isinstance(v, (tuple, list)) or len(v) != 2 or not all(_is_num(x) for x in v):
        raise ValueError(f"{name}={v!r}: expected two finite numbers [low, high]; fix: e.g. {ex}")
    a, b = v
    if a > b:
        raise ValueError(f"{name}={list(v)}: the range is reversed (low > high); fix: {name}=[{b:g},{a:g}]")
    if a <= lo or (hi is not None and b > hi):
        raise ValueError(f"{name}={list(v)}: expected {lo:g} < low <= high{'' if hi is None else f' <= {hi:g}'}; "
                         f"fix: e.g. {ex}")


def _names(name: str, v: Any, known: tuple[str, ...]) -> None:
    if not isinstance(v, (tuple, list)) or not v or not all(isinstance(x, str) for x in v):
        raise ValueError(f"{name}={v!r}: expected a name or a non-empty list of names of {list(known)}; "
                         f"fix: e.g. {name}={known[0]} or {name}=[\"{known[0]}\",\"{known[1]}\"]")


def _size(nbytes: float) -> str:
    for unit, k in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if nbytes >= k:
            return f"{nbytes / k:.3g} {unit}"
    return f"{nbytes / 2**10:.3g} KiB"


def check_data_config(cfg) -> None:
    """Raise a ``ValueError`` naming the first field of ``cfg`` with a wrong type or value.

    ``families`` and ``hand_poses`` must already be sequences (a single name is made a one-element
    tuple by :class:`DataConfig` before this runs).
    """
    if not isinstance(cfg.preset, str):
        raise ValueError(f"preset={cfg.preset!r}: expected a preset name")
    if cfg.content not in ("hoi", "hand", "object"):
        raise ValueError(f"content must be 'hoi', 'hand' or 'object', got {cfg.content!r}")
    for name in ("paired", "depth_noise", "sdf", "world_lights"):
        v = getattr(cfg, name)
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{name}={v!r}: expected true or false; fix: {name}=true or {name}=false")
    _int("num_views", cfg.num_views, 1, 8)
    s = cfg.image_size
    if not _is_int(s):
        raise ValueError(f"image_size={s!r}: expected an integer number of pixels; fix: e.g. image_size=128")
    if s < 16:
        raise ValueError(f"image_size must be >= 16, got {s}")
    if s > MAX_IMAGE_SIZE:
        px = float(s) ** 2 * cfg.num_views
        raise ValueError(f"image_size={s}: too large, one sample of {cfg.num_views} view(s) would need about "
                         f"{_size(MEMORY_BYTES_PER_PIXEL * px)} of memory and {_size(DISK_BYTES_PER_PIXEL * px)} of disk; "
                         f"fix: use 16..{MAX_IMAGE_SIZE} (the presets use 128-256)")
    for name in ("sdf_inside", "sdf_outside", "sdf_uniform"):
        _int(name, getattr(cfg, name), 1, 500)
    _num("rig_radius", cfg.rig_radius, 0.0, None, 0.55, lo_open=True)
    _int("sequence_length", cfg.sequence_length, 0, 16)
    _int("num_objects", cfg.num_objects, 1, 64)
    _int("object_seed", cfg.object_seed, 0, 0)
    _names("families", cfg.families, FAMILIES)
    bad = [f for f in cfg.families if f not in FAMILIES]
    if bad:
        raise ValueError(f"families={list(cfg.families)}: unknown object families {bad}; fix: choose from {list(FAMILIES)}")
    _num("left_prob", cfg.left_prob, 0.0, 1.0, 0.5)
    _names("hand_poses", cfg.hand_poses, SCENE_HAND_POSE_KINDS)
    bad = [k for k in cfg.hand_poses if k not in SCENE_HAND_POSE_KINDS]
    if bad:
        raise ValueError(f"hand_poses={list(cfg.hand_poses)}: unknown kind(s) {bad}; fix: choose from {list(SCENE_HAND_POSE_KINDS)}")
    _range("distance", cfg.distance, 0.0, None, (0.35, 0.7))
    _range("fill", cfg.fill, 0.0, 1.0, (0.55, 0.85))
    _num("crop_shift", cfg.crop_shift, 0.0, 0.5, 0.05)
    if cfg.background_dir is not None and not isinstance(cfg.background_dir, (str, os.PathLike)):
        raise ValueError(f"background_dir={cfg.background_dir!r}: expected a folder path or null")
    _num("occlusion_mm", cfg.occlusion_mm, 0.0, None, 30.0)
    _num("penetration_tol", cfg.penetration_tol, 0.0, None, 0.002)
    _int("max_object_tries", cfg.max_object_tries, 1, 8)
    for name in ("min_occlusion", "max_occlusion"):
        _num(name, getattr(cfg, name), 0.0, 1.0, 0.85 if name == "max_occlusion" else 0.0)
    if not cfg.min_occlusion <= cfg.max_occlusion or not _is_int(cfg.view_tries) or cfg.view_tries < 1:
        raise ValueError(f"need 0 <= min_occlusion <= max_occlusion <= 1 and view_tries >= 1, got "
                         f"min_occlusion={cfg.min_occlusion}, max_occlusion={cfg.max_occlusion}, view_tries={cfg.view_tries}")
