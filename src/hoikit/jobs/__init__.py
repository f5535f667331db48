"""What a long-running job needs: an exclusive lock on each output folder, a clean end on SIGINT /
SIGTERM, worker processes that end with their parent, a progress bar and atomic file writes. Standard library only;
the lowest layer (every package may import it)."""

from .files import atomic_write_bytes, atomic_write_json
from .lock import LOCK_NAME, FolderLock, FolderLockedError, lock_folder
from .progress import ProgressBar, format_duration
from .signals import JobStopped, StopRequest, raise_on_signals, signal_name
from .workers import die_with_parent

__all__ = ["LOCK_NAME", "FolderLock", "FolderLockedError", "lock_folder",
           "JobStopped", "StopRequest", "raise_on_signals", "signal_name", "die_with_parent",
           "ProgressBar", "format_duration", "atomic_write_bytes", "atomic_write_json"]
