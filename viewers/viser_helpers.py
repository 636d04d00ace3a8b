"""What every viser UI of the project does the same way: the inspector (:mod:`viewers.inspector`), its
Playback tab (:mod:`viewers.playback_tab`) and the annotation UI (:mod:`annotation.ui`).

Cameras are :class:`core_model.scene.Camera` (OpenCV: x right, y down, z forward; ``K`` in pixels), which
is viser's frustum convention too, so a frustum takes the camera's pose unchanged. Bricks are drawn from
their library: the shape's mesh (brick-centred, library units) in the texture's flat colour
(:func:`core_model.palette.texture_rgb`)::

    from viewers.viser_helpers import add_brick_mesh, add_camera_frustum, warn_if_exposed
    warn_if_exposed(host, "inspector UI")
    add_camera_frustum(server.scene, "/cameras/view_0", scene.cameras[0], scale=0.5,
                       image=resize_to_width(scene.image(0), 320), format="jpeg")
    add_brick_mesh(server.scene, "/pred/brick_0", library, "cube", texture="red", position=p, wxyz=q)

Importing this module installs :mod:`viewers.origin_guard` (every UI imports it before it starts its
``viser.ViserServer``): from then on a viser server of this process answers only its own page (same
``Origin`` and ``Host``), so no other web page the user visits can read or drive a UI.
"""

from __future__ import annotations

import math
import signal
import threading
import warnings
from typing import Callable

import numpy as np

from core_model.geometry import matrix_to_quat
from core_model.palette import UNKNOWN_TEXTURE_RGB, texture_rgb

from . import origin_guard

origin_guard.install()  # before any UI of the project starts its server (see the module docstring)

LOOPBACK_HOSTS = tuple(sorted(origin_guard.LOOPBACK_NAMES))
"""Hosts a UI may bind without a warning: only this machine can reach them."""


# ----------------------------------------------------------------------------- serving


def warn_if_exposed(host: str, ui: str) -> None:
    """Warn (UserWarning, attributed to the caller of the UI's constructor) when ``host`` is not loopback.

    The UIs have no authentication: anyone who can reach the port sees (and, for the annotation UI,
    edits) the data. ``ui`` names the UI in the message, e.g. ``"inspector UI"``.
    """
    if host not in LOOPBACK_HOSTS:
        warnings.warn(f"binding {host}: the {ui} has no authentication; anyone who can reach this port "
                      f"can see the data", stacklevel=3)


def server_url(server) -> str:
    """The URL to open for a running ``viser.ViserServer``: ``localhost`` for 0.0.0.0 and 127.0.0.1."""
    host = server.get_host()
    if host in ("0.0.0.0", "127.0.0.1"):
        host = "localhost"
    elif ":" in host:
        host = f"[{host}]"  # an IPv6 literal
    return f"http://{host}:{server.get_port()}"


def serve_until_interrupted(stop: Callable[[], None], *, started: str, stopping: str) -> None:
    """Print ``started``, block until Ctrl+C (SIGINT) or SIGTERM, print ``stopping`` and call ``stop``.

    Ctrl+C and SIGTERM take the same path (when called from the main thread): a handler sets an event and
    the loop returns, so no KeyboardInterrupt is raised at whatever line the main thread is on, and a process
    manager or ``kill`` stops the server as cleanly as Ctrl+C, instead of leaving the port half-closed.
    """
    done = threading.Event()
    previous: dict = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: done.set())
    try:
        print(started, flush=True)
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:  # off the main thread, or a Ctrl+C before the handler was installed
        pass
    finally:
        print(stopping, flush=True)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop()


# ----------------------------------------------------------------------------- images


def resize_to_width(img: np.ndarray, width: int) -> np.ndarray:
    """``img`` (H, W, C) scaled down to ``width`` pixels wide, aspect kept (area filter); narrower images
    are returned as they are (never enlarged). Sending small images keeps the websocket light."""
    import cv2

    h, w = img.shape[:2]
    if w <= width:
        return img
    return cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)


# ----------------------------------------------------------------------------- cameras


def vertical_fov(cam) -> float:
    """Vertical field of view of ``cam`` in radians, from its intrinsics: ``2 atan(height / (2 fy))``."""
    return 2.0 * math.atan(cam.height / (2.0 * float(cam.K[1, 1])))


def add_camera_frustum(scene, name: str, cam, *, scale: float, image: np.ndarray | None = None, **kwargs):
    """Add ``cam`` as a frustum node ``name`` at its pose, with its fov and aspect; returns viser's handle.

    Args:
        scene: ``server.scene``.
        cam: a :class:`core_model.scene.Camera`.
        scale: frustum depth in world units; viser draws ``image`` on the camera-frame plane z = ``scale``.
        image: (H, W, 3) uint8 shown in the frustum, or None.
        kwargs: passed to ``scene.add_camera_frustum`` (``color``, ``thickness``, ``format``, ...).
    """
    return scene.add_camera_frustum(name, fov=vertical_fov(cam), aspect=cam.width / cam.height, scale=scale,
                                    image=image, wxyz=matrix_to_quat(cam.world_from_camera[:3, :3]),
                                    position=cam.center, **kwargs)


def look_through(client, cam) -> None:
    """Move one browser client's camera onto ``cam``: its centre, optical axis, up = -y, vertical fov."""
    R, t = cam.world_from_camera[:3, :3], cam.center
    with client.atomic():
        client.camera.fov = vertical_fov(cam)
        client.camera.up_direction = -R[:, 1]
        client.camera.position = t
        client.camera.look_at = t + R[:, 2] * float(np.linalg.norm(t))


# ----------------------------------------------------------------------------- bricks


def mesh_arrays(library, shape: str) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float32 vertices and (F, 3) uint32 faces of ``shape``'s library mesh (KeyError if unknown)."""
    mesh = library.shapes[shape].mesh
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def add_brick_mesh(scene, name: str, library, shape: str, *, texture: str | None = None,
                   color: tuple[int, int, int] | None = None, **kwargs):
    """Add brick ``shape`` from ``library`` as mesh node ``name``; returns viser's handle.

    The colour is ``color`` when given (ghosts, wireframe marks), else the texture's flat colour
    (:func:`core_model.palette.texture_rgb`; grey for an unknown texture). ``kwargs`` go to
    ``scene.add_mesh_simple`` (``position``, ``wxyz``, ``opacity``, ``wireframe``, ``scale``, ...).
    KeyError when the library has no such shape.
    """
    v, f = mesh_arrays(library, shape)
    if color is None:
        color = texture_rgb(library, texture) if texture is not None else UNKNOWN_TEXTURE_RGB
    return scene.add_mesh_simple(name, vertices=v, faces=f, color=color, **kwargs)


class RealTimePacer:
    """Paces an animation loop at ``speed`` x real time: call :meth:`wait` once per simulated frame of
    ``frame_dt`` seconds; it sleeps until that frame is due, or, when the loop has fallen behind, starts
    the clock again from now (so a slow frame is not followed by a burst of un-paced ones)."""

    def __init__(self) -> None:
        import time

        self._now = time.perf_counter
        self._sleep = time.sleep
        self.due = self._now()

    def wait(self, frame_dt: float, speed: float) -> None:
        self.due += frame_dt / max(float(speed), 1e-3)
        delay = self.due - self._now()
        if delay > 0:
            self._sleep(delay)
        else:
            self.due = self._now()
