"""Run a viser-based UI until the user stops it (shared by the inspector and the annotation UI)."""

from __future__ import annotations

import signal
import threading
from typing import Callable


def serve_until_interrupted(stop: Callable[[], None], *, started: str, stopping: str) -> None:
    """Print ``started``, block until Ctrl+C (SIGINT) or SIGTERM, print ``stopping`` and call ``stop``.

    SIGTERM is handled like Ctrl+C (when called from the main thread), so a process manager or
    ``kill`` also stops the server cleanly instead of leaving the port half-closed.
    """
    done = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        print(started, flush=True)
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        print(stopping, flush=True)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        stop()
