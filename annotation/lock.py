"""The capture lock: one ``annotate`` process per capture folder.

``CAPTURE/.annotation.lock`` holds ``{"pid", "host", "since"}`` of the process annotating it. A second
process is refused with the holder's pid and host; a lock whose process is gone (same host, pid not
alive: the process was killed) is stale and taken over. Inside the holding process all browser tabs
share one state object (see :mod:`annotation.state`).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import socket
from pathlib import Path

from .errors import CaptureLockedError

LOCK_FILE = ".annotation.lock"


class CaptureLock:
    """``CAPTURE/.annotation.lock`` holding the pid of the annotating process (stale locks are taken over)."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK_FILE
        self.held = False

    def acquire(self) -> None:
        """Create the lock file, or raise :class:`CaptureLockedError` naming the live holder."""
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder and holder.get("host") == socket.gethostname() and not _pid_alive(holder.get("pid")):
                    self.path.unlink(missing_ok=True)  # stale: its process is gone
                    continue
                who = f"process {holder.get('pid')} on {holder.get('host')}" if holder else "another process"
                raise CaptureLockedError(
                    f"{self.path.parent}: already being annotated by {who} (lock file {self.path}); "
                    "close that one, or delete the lock file if it is stale") from None
            with os.fdopen(fd, "w") as f:
                json.dump({"pid": os.getpid(), "host": socket.gethostname(),
                           "since": _dt.datetime.now().isoformat(timespec="seconds")}, f)
            self.held = True
            return

    def _holder(self) -> dict | None:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None

    def release(self) -> None:
        """Remove the lock file if this process holds it (a no-op otherwise)."""
        if self.held:
            holder = self._holder()
            if holder and holder.get("pid") == os.getpid():
                self.path.unlink(missing_ok=True)
            self.held = False


def _pid_alive(pid) -> bool:
    """Whether process ``pid`` exists on this host (one owned by another user counts as alive)."""
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
