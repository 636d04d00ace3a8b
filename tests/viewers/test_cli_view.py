"""`neural-assembler view`: prints the URL, warns on a non-local host, and stops cleanly on Ctrl+C or SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.fixtures.viser import free_port

CLI = Path(sys.executable).with_name("neural-assembler")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_view_prints_url_warns_and_stops_cleanly(dataset, sig):
    port = free_port()
    proc = subprocess.Popen([str(CLI), "view", str(dataset / "scene_000"), "--host", "0.0.0.0", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"})
    out = ""
    try:
        deadline = time.time() + 60
        while time.time() < deadline and "Ctrl+C" not in out:
            line = proc.stdout.readline()
            if not line:
                break
            out += line
        assert f":{port}" in out and "Ctrl+C to stop" in out, out
        assert "no authentication" in out
        proc.send_signal(sig)
        try:
            rest, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:  # say where it hangs: faulthandler dumps every thread on SIGABRT
            proc.send_signal(signal.SIGABRT)
            rest, _ = proc.communicate(timeout=30)
            raise AssertionError(f"view did not stop within 30 s of {sig.name}; its threads:\n{rest[-6000:]}") from None
        out += rest
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "Traceback" not in out and "stopping the inspector" in out
