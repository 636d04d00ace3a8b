"""Robot tab: frames per second streamed while the arm builds a bundled 7-brick CLEVR sample, counted on
the server (the tab's own figure, shown in its status line) and as received by a websocket client connected
to the viser server, at speed 1 (real time, what a user sees) and at the top speed. The requirement is at
least 20 frames/s at speed 1. Run with ``make bench`` or
``.venv/bin/python -m pytest tests/benchmarks/test_robot_tab_bench.py --benchmark-enable -s``.
Figures: docs/inspector.md ("Robot").
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from tests.fixtures.viser import free_port, wait_until

SCENE = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr" / "scene_000004"


class _Client:
    """A websocket client of the viser server counting the messages it receives, with their times."""

    def __init__(self, port: int):
        from websockets.sync.client import connect

        self.times: list[float] = []
        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["viser-v" + __import__("viser").__version__],
                          max_size=None)
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            for _ in self.ws:
                self.times.append(time.perf_counter())
        except Exception:  # noqa: BLE001 - the server closing the socket ends the count
            pass

    def rate(self, t0: float, t1: float) -> float:
        n = sum(t0 <= t <= t1 for t in self.times)
        return n / (t1 - t0)

    def close(self) -> None:
        self.ws.close()


def stream_fps() -> dict:
    import viser

    from core_model.library import load_library
    from core_model.scene import load_scene
    from viewers.robot_tab import RobotTab

    scene = load_scene(SCENE)
    lib = load_library(scene.library)
    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    tab = RobotTab(server, lambda: (scene, None, lib))
    client = _Client(port)
    out = {"scene": SCENE.name, "bricks": len(scene.bricks)}
    try:
        wait_until(lambda: client.times, what="the client receiving the scene")
        tab.goto(0)
        tab.wait()
        for label, speed in (("speed_1", 1.0), ("top_speed", 8.0)):
            tab.gui_speed.value = speed
            time.sleep(0.5)  # let the client drain what came before
            t0 = time.perf_counter()
            tab.next()
            tab.wait()
            t1 = time.perf_counter()
            ft = tab.frame_times
            out[label] = {"seconds": t1 - t0, "frames": len(ft), "server_frames_per_s": tab.fps(last=10_000),
                          "client_messages_per_s": client.rate(ft[0], ft[-1]), "ok": tab.cell.verdicts[-1].ok}
    finally:
        client.close()
        tab.stop()
        server.stop()
    return out


def test_robot_tab_streams_at_least_20_frames_per_second(benchmark):
    out = benchmark.pedantic(stream_fps, rounds=1, iterations=1)
    benchmark.extra_info.update({k: out[k] for k in ("speed_1", "top_speed")})
    print(out)
    s1 = out["speed_1"]
    assert s1["ok"] and s1["frames"] > 20
    assert s1["server_frames_per_s"] >= 20.0, s1
    assert s1["client_messages_per_s"] >= 20.0, s1  # what reached the client, not only what was sent
