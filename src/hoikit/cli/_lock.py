"""Commands that write an output folder hold its lock (:class:`hoikit.jobs.FolderLock`) while they run."""

from __future__ import annotations

import functools
from typing import Callable

__all__ = ["writes_folder"]


def writes_folder(func: Callable, attr: str = "out") -> Callable:
    """``func(args)`` run while holding the lock of the folder ``args.<attr>`` (taken before
    anything is written; a second job on the folder is refused, naming this one). A path that
    cannot be a folder (an existing file, an unwritable parent) is refused first, naming the flag."""
    from ..data.checks import check_output_dir
    from ..jobs import FolderLock

    @functools.wraps(func)
    def run(args):
        folder = getattr(args, attr, None)
        if folder is None:
            return func(args)
        check_output_dir(folder, "--" + attr.replace("_", "-"))
        with FolderLock(folder):
            return func(args)

    return run
