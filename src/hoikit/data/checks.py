"""Checks of user-given output paths and sample indices, shared by the functions behind the
command line: they run before any work and raise a one-line ``ValueError`` that names the option
(``what``, e.g. ``"--out"``) and the fix. Nothing is created: a folder that does not exist yet
is checked through its nearest existing parent.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["check_output_dir", "check_output_file", "resolve_index"]


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p.parent != p:
        p = p.parent
    return p


def _cannot_write(folder: Path) -> str | None:
    """None when a file can be made in ``folder``, else the reason (the permission bits alone do
    not tell: a superuser, a read-only mount, a kernel file system)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".hoikit-write-check-", dir=folder)
    except OSError as e:
        return e.strerror or type(e).__name__
    os.close(fd)
    os.unlink(name)
    return None


def _check_parent(p: Path, folder: Path, what: str) -> None:
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise ValueError(f"{what} {p}: {base} is a file, so no folder can be made there; fix: give a path under a folder")
    why = _cannot_write(base)
    if why:
        raise ValueError(f"{what} {p}: cannot write in {base} ({why}); fix: choose a folder you can write to")


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a :class:`Path` when it is a writable folder or one that can be made.

    Raises:
        ValueError: ``path`` is an existing file, lies under a file, or its folder (or nearest
            existing parent) is not writable.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{what} {p}: is an existing file, not a folder; fix: give a folder path (or move the file)")
    _check_parent(p, p, what)
    return p


def check_output_file(path: str | Path, what: str = "--out", suffixes: Sequence[str] | None = None) -> Path:
    """``path`` as a :class:`Path` when a file can be written there.

    Args:
        path: the file to write.
        what: the option that named it, for the message.
        suffixes: accepted lower-case suffixes (``(".png", ".jpg")``); None accepts any.

    Raises:
        ValueError: ``path`` is a folder, has another suffix, lies under a file, or its folder
            is not writable.
    """
    p = Path(path)
    if p.is_dir():
        example = p / ("out" + (suffixes[0] if suffixes else ""))
        raise ValueError(f"{what} {p}: is a folder; fix: give a file path, e.g. {example}")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise ValueError(f"{what} {p}: cannot write a {p.suffix or 'suffix-less'} file; fix: end the name in "
                         f"{', '.join(suffixes)}")
    _check_parent(p, p.parent, what)
    return p


def resolve_index(index, n: int, what: str = "--index", where: str = "the dataset") -> int:
    """A sample index in ``[0, n)``; negative indices count from the end (-1: the last), as in Python.

    Raises:
        ValueError: not an integer, or outside ``[-n, n)``.
    """
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise ValueError(f"{what} {index!r}: not an integer sample index; fix: give an integer")
    if n < 1:
        raise ValueError(f"{what} {index}: {where} holds no samples; fix: give a dataset with samples")
    if not -n <= index < n:
        raise ValueError(f"{what} {index}: out of range, {where} has {n} sample(s); fix: use 0..{n - 1} "
                         f"(or -{n}..-1, counted from the end)")
    return int(index) % n
