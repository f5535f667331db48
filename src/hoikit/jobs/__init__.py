"""What a long-running job needs: an exclusive lock on each output folder, a clean end on SIGINT /
SIGTERM, worker processes that end with their parent, and a progress bar. Standard library only;
the lowest layer (every package may import it)."""

from .lock import LOCK_NAME, FolderLock, FolderLockedError, lock_folder
from .progress import ProgressBar, format_duration
from .signals import JobStopped, StopRequest, raise_on_signals, signal_name
from .workers import die_with_parent

__all__ = ["LOCK_NAME", "FolderLock", "FolderLockedError", "lock_folder",
           "JobStopped", "StopRequest", "raise_on_signals", "signal_name", "die_with_parent",
           "ProgressBar", "format_duration"]
