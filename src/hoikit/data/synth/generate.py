"""Fill a dataset directory with synthetic samples (the engine behind ``hoikit data generate``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TextIO

from ..checks import check_output_dir
from ..store import MANIFEST, StoreWriter, shard_size_for, write_dataset
from .scene import DataConfig, SynthSampleMaker, preset_config, preset_fields

__all__ = ["generate", "default_shard_size"]


def default_shard_size(cfg: DataConfig) -> int:
    """Samples per shard: ~20-60 MB shards (fewer for multi-view samples)."""
    if cfg.sequence_length:
        return cfg.sequence_length  # one sequence per shard: its grasp is synthesised once
    return max(8, 256 // cfg.num_views)


def _resumed_shard_size(out: Path, num: int, cfg: DataConfig) -> int | None:
    """The shard size of the ``num``-sample dataset already in ``out`` (a resume keeps it whatever
    ``workers`` is)."""
    try:
        m = json.loads((Path(out) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    ss = m.get("shard_size") if isinstance(m, dict) and m.get("num_samples") == num else None
    if not isinstance(ss, int) or ss < 1 or (cfg.sequence_length and ss % cfg.sequence_length):
        return None
    return ss


def _stats_line(st: dict) -> str:
    n = st.get("samples", 0)
    bits = []
    if st.get("grasp_attempts"):
        bits.append(f"grasp acc {st.get('grasps', 0) / st['grasp_attempts']:.0%}")
    if st.get("occlusion_n"):
        bits.append(f"occl {st['occlusion'] / st['occlusion_n']:.2f}")
    if n:
        parts = [(k[:-2], st[k] / n * 1000) for k in ("grasp_s", "render_s", "sdf_s") if st.get(k)]
        bits.append(" ".join(f"{k} {v:.0f}ms" for k, v in parts))
    return " | ".join(bits)


def generate(out: str | Path, num: int, preset: str = "paired", seed: int = 0, shards: tuple[int, int] | None = None,
             workers: int = 1, shard_size: int | None = None, config: DataConfig | None = None, progress: bool = True,
             compress: bool = False, stream: TextIO | None = None, **overrides) -> StoreWriter:
    """Generate (or resume) ``num`` samples of a preset into ``out``.

    Args:
        out: dataset directory.
        num: number of samples.
        preset: a name of :data:`hoikit.data.synth.scene.PRESETS` (ignored when ``config`` is given).
        seed: the dataset's seed; sample ``i`` depends only on ``(seed, i)`` and the config.
        shards: ``(k, n)``: write only slice ``k`` of ``n`` (a cluster array job).
        workers: local processes (at least 1).
        shard_size: samples per shard (at least 1; default :func:`default_shard_size`, split so that
            there are at least ``workers`` shards; a resume keeps the shard size of the dataset in ``out``).
        config: a full :class:`DataConfig` instead of ``preset`` + ``overrides``.
        progress: draw the progress bar (samples/s, grasp acceptance, time split, ETA).
        compress: deflate shard members.
        overrides: :class:`DataConfig` fields changed from the preset.

    Returns:
        the :class:`hoikit.data.StoreWriter`; ``.stats`` holds the summed statistics.

    Raises:
        ValueError: a bad config value (naming the field), ``num``, ``workers`` or ``shard_size``,
            or an ``out`` that is a file or not writable; all before anything is written.
    """
    cfg = config if config is not None else preset_config(preset, **overrides)
    if num < 1:
        raise ValueError(f"--num {num}: expected at least 1 sample; fix: give a positive number")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers {workers}: expected at least 1 worker process; fix: --workers 1 (or the CPU count)")
    if shard_size is not None and (isinstance(shard_size, bool) or not isinstance(shard_size, int) or shard_size < 1):
        raise ValueError(f"--shard-size {shard_size}: expected at least 1 sample per shard; fix: leave it out (the "
                         f"preset's default, {default_shard_size(cfg)}) or give a positive number")
    check_output_dir(out, "--out")
    ss = shard_size or _resumed_shard_size(out, num, cfg) or shard_size_for(num, default_shard_size(cfg), workers,
                                                                       cfg.sequence_length or 1)
    if cfg.sequence_length and ss % cfg.sequence_length:
        raise ValueError(f"shard_size {ss} must be a multiple of sequence_length {cfg.sequence_length}")
    meta = {"source": "synth", "preset": cfg.preset, "seed": int(seed), "config": cfg.to_dict(), "fields": preset_fields(cfg)}
    maker = SynthSampleMaker(cfg, seed)
    return write_dataset(out, num, maker, shard_size=ss, meta=meta, shards=shards, workers=workers, compress=compress,
                         progress=progress, stats_line=_stats_line, stream=stream)
