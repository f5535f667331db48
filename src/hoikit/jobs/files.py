"""Atomic file writes: a reader sees the old file or the whole new one, never a partial write."""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_json"]


def atomic_write_bytes(path: str | Path, data: bytes, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, fsync, then
    ``os.replace``, so a reader sees the old file or the whole new one, never a partial write.

    Args:
        path: destination; its folder must exist.
        data: the file's bytes.
        fsync: flush the bytes to the disk before the rename (survives a power cut, not only a
            killed process); off for many small files that are cheap to rewrite.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: the destination folder does not exist or ``path`` is a folder.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"path's folder {path.parent} does not exist; create it first (mkdir -p)")
    if path.is_dir():
        raise ValueError(f"path {path} is a folder; pass a file name")
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_json(path: str | Path, obj, fsync: bool = False) -> Path:
    """:func:`atomic_write_bytes` of ``json.dumps(obj, indent=1)``."""
    return atomic_write_bytes(path, json.dumps(obj, indent=1).encode("utf-8"), fsync=fsync)
