"""File-system helpers shared by the tests."""

from pathlib import Path


def can_write(folder: Path) -> bool:
    """Whether this process can create a file in ``folder`` (a superuser writes even where the
    permissions say no, except in /sys)."""
    try:
        (folder / ".probe").write_text("")
    except OSError:
        return False
    (folder / ".probe").unlink()
    return True
