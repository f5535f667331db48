"""What a long-running job needs from the operating system: an exclusive lock on each output folder,
a clean end on SIGINT / SIGTERM, and worker processes that end with their parent. Standard library
only; the lowest layer (every package may import it)."""

from .lock import LOCK_NAME, FolderLock, FolderLockedError, lock_folder
from .signals import JobStopped, StopRequest, raise_on_signals, signal_name
from .workers import die_with_parent

__all__ = ["LOCK_NAME", "FolderLock", "FolderLockedError", "lock_folder",
           "JobStopped", "StopRequest", "raise_on_signals", "signal_name", "die_with_parent"]
