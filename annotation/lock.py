"""The capture lock: one ``annotate`` process per capture folder.

``CAPTURE/.annotation.lock`` holds ``{"pid", "host", "since"}`` of the process annotating it, and that
process keeps the file open with an exclusive ``flock`` for as long as it holds the lock. A second
process is refused with the holder's pid and host. A lock file that nobody holds (its process was
killed: the kernel drops a dead process's ``flock``) is stale and taken over, if it names this host and a
pid that is gone; one naming another host, or a live pid that holds no ``flock`` (a lock written by
hand or by an older version), is refused, since this process cannot tell whether it is still in use.

The takeover is atomic: whoever opens the file first takes its ``flock`` (non-blocking, so exactly one
of any number of processes racing for a stale lock wins, the others are refused), and the winner then
checks that the path still names the file it locked (a holder that releases unlinks the file while
still holding it, so a process that locked the unlinked file starts again). No process ever deletes
a lock file it does not hold. Inside the holding process all browser tabs share one state object
(see :mod:`annotation.state`). POSIX only (``fcntl``), like the rest of the tool's file handling.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import socket
import stat
from pathlib import Path

from .errors import AnnotationError, CaptureLockedError

LOCK_FILE = ".annotation.lock"
_ATTEMPTS = 20  # a release unlinking the file between our open and our flock restarts the attempt


class CaptureLock:
    """``CAPTURE/.annotation.lock``: held through an open, ``flock``-ed file; stale locks are taken over."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK_FILE
        self.held = False
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`CaptureLockedError` naming the holder (see the module docstring)."""
        if self.held:
            return
        for _ in range(_ATTEMPTS):
            fd = self._open()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:  # a live process holds it (or is taking it over right now)
                os.close(fd)
                raise self._refusal(self._holder()) from None
            except BaseException:
                os.close(fd)
                raise
            try:
                if not _same_file(fd, self.path):  # released (unlinked) between our open and our flock
                    os.close(fd)
                    continue
                holder = _read_holder(fd)
                if holder is not None and not _stale(holder):
                    raise self._refusal(holder)
                data = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                   "since": _dt.datetime.now().isoformat(timespec="seconds")}).encode()
                os.ftruncate(fd, 0)
                os.pwrite(fd, data, 0)
                os.fsync(fd)
            except BaseException:
                os.close(fd)
                raise
            self._fd, self.held = fd, True
            return
        raise CaptureLockedError(f"{self.path}: the lock file keeps being replaced by other processes; try again")

    def _open(self) -> int:
        """The lock file opened read-write (created if missing); never through a link, never a non-file."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
        except OSError as e:
            raise AnnotationError(f"{self.path}: cannot open the lock file ({e.strerror or e})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise AnnotationError(f"{self.path}: the lock file is not a regular file; remove it")
        return fd

    def _refusal(self, holder: dict | None) -> CaptureLockedError:
        if holder and not _stale(holder):
            who = f"process {holder.get('pid')} on {holder.get('host')}"
        else:  # unreadable, or it still names the dead process that another one is taking over from
            who = "another process"
        return CaptureLockedError(
            f"{self.path.parent}: already being annotated by {who} (lock file {self.path}); "
            "close that one, or delete the lock file if it is stale")

    def _holder(self) -> dict | None:
        try:
            return _parse(self.path.read_bytes())
        except OSError:
            return None

    def release(self) -> None:
        """Remove the lock file and drop the ``flock`` if this object holds it (a no-op otherwise)."""
        if not self.held:
            return
        fd, self._fd, self.held = self._fd, None, False
        try:
            if _same_file(fd, self.path):  # unlink while still holding it: see the module docstring
                self.path.unlink(missing_ok=True)
        finally:
            os.close(fd)


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` names the file open as ``fd`` (False when it is gone or is another file now)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _read_holder(fd: int) -> dict | None:
    """The holder recorded in the open lock file; None when it is empty (just created) or unreadable."""
    size = os.fstat(fd).st_size
    return _parse(os.pread(fd, min(size, 1 << 16), 0)) if size else None


def _parse(raw: bytes) -> dict | None:
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _stale(holder: dict) -> bool:
    """Whether an un-``flock``-ed lock file's holder is certainly gone: this host, and its pid is not alive."""
    return holder.get("host") == socket.gethostname() and not _pid_alive(holder.get("pid"))


def _pid_alive(pid) -> bool:
    """Whether process ``pid`` exists on this host (one owned by another user counts as alive)."""
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True
