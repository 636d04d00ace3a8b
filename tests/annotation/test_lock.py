"""The capture lock (annotation/lock.py): one holder, atomic takeover of a stale lock by racing processes."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from annotation.errors import AnnotationError, CaptureLockedError
from annotation.lock import LOCK_FILE, CaptureLock

ROOT = Path(__file__).resolve().parents[2]
DEAD_PID = 2 ** 22 + 12345  # above Linux's pid_max: never a live process

# Each worker races for the lock of every round's folder as soon as the round's start file appears, writes
# WON or LOST to its result file, and a winner holds the lock until the round's end file appears.
WORKER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from annotation.errors import CaptureLockedError
    from annotation.lock import CaptureLock
    base, me, rounds = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    (base / f"ready_{me}").touch()
    for r in range(rounds):
        start, end = base / f"start_{r}", base / f"end_{r}"
        deadline = time.monotonic() + 60
        while not start.exists():
            if time.monotonic() > deadline:
                sys.exit("no start")
        lock = CaptureLock(base / f"cap_{r}")
        try:
            lock.acquire()
            result = "WON"
        except CaptureLockedError:
            result = "LOST"
        (base / f"tmp_{r}_{me}").write_text(result)
        os.replace(base / f"tmp_{r}_{me}", base / f"res_{r}_{me}")  # the parent never reads it half-written
        if result == "WON":
            while not end.exists():
                if time.monotonic() > deadline:
                    sys.exit("no end")
                time.sleep(0.002)
            lock.release()
""")


def _stale_lock(folder: Path) -> None:
    folder.mkdir()
    (folder / LOCK_FILE).write_text(json.dumps({"pid": DEAD_PID, "host": socket.gethostname(), "since": "x"}))


def _wait(paths, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not all(p.exists() for p in paths):
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not all within {timeout_s} s")
        time.sleep(0.005)


def test_exactly_one_of_many_processes_takes_over_a_stale_lock(tmp_path):
    """12 processes race for the stale lock of each of 40 folders; in every round exactly one wins.

    The takeover that unlinked the stale file and created a new one let two processes win in about half
    of such races (73 of 150 trials with two processes); against it, this test failed in each of 5 runs
    (in rounds 0 to 5 of 40)."""
    n, rounds = 12, 40
    for r in range(rounds):
        _stale_lock(tmp_path / f"cap_{r}")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(tmp_path), str(i), str(rounds)], env=env,
                              stderr=subprocess.PIPE, text=True) for i in range(n)]
    try:
        _wait([tmp_path / f"ready_{i}" for i in range(n)], 120, "workers started")
        for r in range(rounds):
            (tmp_path / f"start_{r}").touch()
            results = [tmp_path / f"res_{r}_{i}" for i in range(n)]
            _wait(results, 30, f"round {r}")
            got = [p.read_text() for p in results]
            (tmp_path / f"end_{r}").touch()
            assert got.count("WON") == 1 and got.count("LOST") == n - 1, (r, got)
        for p in procs:
            assert p.wait(timeout=30) == 0, p.stderr.read()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for r in range(rounds):  # every winner released: no lock file is left behind
        assert not (tmp_path / f"cap_{r}" / LOCK_FILE).exists()


def test_a_live_holder_is_named_and_its_lock_survives(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from annotation.lock import CaptureLock
        CaptureLock({str(tmp_path)!r}).acquire()
        print("HELD", flush=True)
        time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "HELD"
        before = (tmp_path / LOCK_FILE).read_text()
        with pytest.raises(CaptureLockedError, match=f"process {holder.pid} on "):
            CaptureLock(tmp_path).acquire()
        assert (tmp_path / LOCK_FILE).read_text() == before
    finally:
        holder.kill()
        holder.wait(timeout=30)
    lock = CaptureLock(tmp_path)  # killed: the kernel dropped its flock, the lock is stale now
    lock.acquire()
    assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
    lock.release()
    assert not (tmp_path / LOCK_FILE).exists()


def test_one_holder_per_process_too(tmp_path):
    a, b = CaptureLock(tmp_path), CaptureLock(tmp_path)
    a.acquire()
    with pytest.raises(CaptureLockedError, match=f"process {os.getpid()}"):
        b.acquire()
    b.release()  # not held: a no-op that leaves a's lock alone
    assert (tmp_path / LOCK_FILE).exists()
    a.release()
    b.acquire()
    b.release()


@pytest.mark.parametrize("holder", [{"pid": 1, "host": "__this_host__"}, {"pid": DEAD_PID, "host": "elsewhere"}],
                         ids=["live-pid-without-flock", "other-host"])
def test_a_lock_that_may_still_be_in_use_is_refused(tmp_path, holder):
    """A lock file nobody flocks but naming a live pid (written by hand or an older version) or another
    host cannot be proven stale: refused, and left as it is."""
    if holder["host"] == "__this_host__":
        holder = {**holder, "host": socket.gethostname()}
    (tmp_path / LOCK_FILE).write_text(json.dumps(holder))
    with pytest.raises(CaptureLockedError, match=f"process {holder['pid']} on {holder['host']}"):
        CaptureLock(tmp_path).acquire()
    assert json.loads((tmp_path / LOCK_FILE).read_text()) == holder


def test_a_linked_or_odd_lock_file_is_refused_and_untouched(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    cap = tmp_path / "cap"
    cap.mkdir()
    (cap / LOCK_FILE).symlink_to(target)
    with pytest.raises(AnnotationError, match="cannot open the lock file"):
        CaptureLock(cap).acquire()
    assert target.read_text() == "keep"
    (cap / LOCK_FILE).unlink()
    os.mkfifo(cap / LOCK_FILE)
    with pytest.raises(AnnotationError, match="not a regular file"):
        CaptureLock(cap).acquire()
