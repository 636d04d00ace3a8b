"""No foreign web page drives a UI: viser servers accept only their own page (viewers/origin_guard.py).

Each UI (`view`, `demo`, `annotate`) is started as the user starts it, and probed with a websocket client
as a foreign page's browser would connect: another ``Origin``, or a DNS-rebinding ``Host``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import viser
import websockets.asyncio.server
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from tests.fixtures.scenes import SAMPLES, capture_from_scene
from tests.fixtures.viser import free_port, wait_http, wait_until
from viewers import origin_guard
from viewers.origin_guard import refusal, served_names

CLI = Path(sys.executable).with_name("neural-assembler")
SUBPROTOCOL = f"viser-v{viser.__version__}"
LOCAL = served_names("127.0.0.1")


@pytest.mark.parametrize("host, origin, why", [
    ("127.0.0.1:8090", None, None),                               # not a browser (no Origin)
    ("127.0.0.1:8090", "http://127.0.0.1:8090", None),
    ("localhost:8090", "http://localhost:8090", None),
    ("LOCALHOST:8090", "http://localhost:8090", None),            # host names are case-insensitive
    ("[::1]:8090", "http://[::1]:8090", None),
    ("localhost:8090", "http://127.0.0.1:8090", None),            # both name this server
    ("127.0.0.1:8090", "http://evil.example", "Origin"),
    ("127.0.0.1:8090", "http://evil.example:8090", "Origin"),
    ("127.0.0.1:8090", "http://localhost:3000", "Origin"),        # another local page
    ("127.0.0.1:8090", "https://localhost:8090", "Origin"),       # this server speaks no TLS
    ("127.0.0.1:8090", "null", "Origin"),                         # sandboxed frame, file:// page
    ("127.0.0.1:8090", "http://user@localhost:8090", "Origin"),
    ("evil.example:8090", "http://evil.example:8090", "Host"),    # DNS rebinding
    ("127.0.0.1:9999", "http://127.0.0.1:9999", "Host"),          # another port
    ("127.0.0.1", None, "Host"),                                  # port 80 implied
    ("127.0.0.1:notaport", None, "Host"),
])
def test_only_the_servers_own_page_is_accepted(host, origin, why):
    got = refusal([host], [origin] if origin else [], port=8090, names=LOCAL)
    assert (got is None) if why is None else (got is not None and got.startswith(why)), got


def test_header_counts_and_served_names():
    assert refusal([], [], port=8090, names=LOCAL).startswith("0 Host headers")
    assert refusal(["localhost:8090"] * 2, [], port=8090, names=LOCAL).startswith("2 Host headers")
    two = ["http://localhost:8090", "http://evil.example"]
    assert refusal(["localhost:8090"], two, port=8090, names=LOCAL).startswith("2 Origin headers")
    assert served_names("192.168.1.5") == {"127.0.0.1", "localhost", "::1", "192.168.1.5"}
    assert "fe80::1" in served_names("[FE80::1]")
    wild = served_names("0.0.0.0", "::ffff:10.0.0.7")
    assert {"10.0.0.7", socket.gethostname().lower()} <= wild and "evil.example" not in wild
    assert served_names("127.0.0.1", "10.0.0.7") == LOCAL  # the arrival address counts for a wildcard bind only


def _probe(port: int) -> None:
    """Foreign Origin and rebinding Host get HTTP 403; the UI's own page (either loopback name) connects."""
    url = f"ws://127.0.0.1:{port}"
    for origin in ("http://evil.example", f"http://evil.example:{port}", "null"):
        with pytest.raises(InvalidStatus) as e:
            connect(url, origin=origin, subprotocols=[SUBPROTOCOL], open_timeout=20)
        assert e.value.response.status_code == 403, origin
    with socket.create_connection(("127.0.0.1", port), timeout=20) as sock, pytest.raises(InvalidStatus) as e:
        connect(f"ws://evil.example:{port}", sock=sock, origin=f"http://evil.example:{port}",
                subprotocols=[SUBPROTOCOL], open_timeout=20)
    assert e.value.response.status_code == 403
    for name in ("127.0.0.1", "localhost"):
        with connect(f"ws://{name}:{port}", origin=f"http://{name}:{port}", subprotocols=[SUBPROTOCOL],
                     open_timeout=20) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            assert isinstance(ws.recv(timeout=30), bytes)  # the scene's messages arrive


@pytest.fixture
def started(tmp_path):
    """start(*args) -> port: `neural-assembler ARGS --port P` running until the test ends."""
    procs = []

    def start(*args) -> int:
        port = free_port()
        p = subprocess.Popen([str(CLI), *map(str, args), "--port", str(port)], stdout=subprocess.DEVNULL,
                             stderr=open(tmp_path / f"stderr_{port}.txt", "w"), env={**os.environ})
        procs.append(p)
        assert wait_http(f"http://127.0.0.1:{port}/", timeout_s=180, alive=lambda: p.poll() is None) == 200
        return port

    yield start
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_view_demo_and_annotate_refuse_foreign_pages(started, dataset, tmp_path):
    cap = capture_from_scene(SAMPLES / "clevr" / "scene_000000", tmp_path / "cap")
    revision = (cap / "annotation.json").read_text()
    for args in (("view", dataset), ("demo",), ("annotate", cap)):
        port = started(*args)
        _probe(port)
        refused = (tmp_path / f"stderr_{port}.txt").read_text()
        assert "refused a request" in refused and "evil.example" in refused, refused
    assert (cap / "annotation.json").read_text() == revision


def test_a_refused_page_never_becomes_a_connection(inspector):
    """In process: the refused handshake never reaches viser's connection handler; the accepted one does."""
    port, live = inspector.server.get_port(), inspector.server._websock_server._live_connections
    with pytest.raises(InvalidStatus):
        connect(f"ws://127.0.0.1:{port}", origin="http://evil.example", subprotocols=[SUBPROTOCOL])
    assert live == {}
    with connect(f"ws://127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]):
        wait_until(lambda: len(live) == 1, what="viser to take the connection")


def test_install_is_idempotent_and_leaves_other_servers_alone():
    origin_guard.install()
    serve = websockets.asyncio.server.serve
    origin_guard.install()
    assert websockets.asyncio.server.serve is serve and serve._origin_guarded

    async def echo(ws):  # not viser's handler: no guard
        await ws.send("hi")

    import asyncio

    async def main():
        async with serve(echo, "127.0.0.1", 0) as server:
            port = server.sockets[0].getsockname()[1]
            return await asyncio.to_thread(_recv_foreign, port)

    from concurrent.futures import ThreadPoolExecutor

    # a thread of its own: an earlier test (playwright's sync API) may leave an event loop running here
    with ThreadPoolExecutor(1) as pool:
        assert pool.submit(asyncio.run, main()).result(timeout=30) == "hi"


def _recv_foreign(port: int) -> str:
    with connect(f"ws://127.0.0.1:{port}", origin="http://evil.example") as ws:
        return ws.recv(timeout=10)
