"""The inspector's 3D scene: frustums, rays, predicted and true bricks, marks, labels, error lines.

Each function draws into ``scene`` (``server.scene``) and keeps its handles in ``cur.nodes``
(:class:`viewers.inspector.state.Current`) so that showing another entry removes them. Node names:

====================  =======================================================================
``/cameras/view_k``   frustum with the view's image (JPEG); click = move the browser camera there
``/rays/used``        keypoint rays of views above the threshold, coloured by confidence
``/rays/faint``       rays of views below the threshold, pale (hidden by "hide faint rays")
``/rays/selected``    rays of the selected brick, thick and yellow
``/pred/brick_i``     predicted brick i: library mesh, texture colour, predicted pose (click = select)
``/pred/wrong_i``     red wireframe around a predicted brick that is wrong
``/truth/brick_j``    true brick j as a transparent ghost
``/errors/lines``     predicted centre -> matched true centre
``/labels/brick_i``   "i shape texture" (+ "WRONG")
``/selection``        yellow wireframe around the selected brick
====================  =======================================================================

Each layer hangs under a group frame (:func:`add_layer_groups`) that the layer toggles hide.
World units and poses are the scene's (z up, OpenCV cameras).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from core_model.geometry import pixel_rays
from core_model.prediction import Prediction
from core_model.scene import Scene

from ..overlays import confidence_color
from ..viser_helpers import add_brick_mesh, add_camera_frustum, resize_to_width
from .panels import view_overlay
from .state import Current

LAYERS = ("images", "rays", "predicted", "truth", "labels", "error lines")
"""The layer toggles of the Scene tab, in order."""
LAYER_NODE = {"rays": "/rays", "predicted": "/pred", "truth": "/truth", "labels": "/labels", "error lines": "/errors"}
"""Layer toggle -> the group frame it hides ("images" instead drops the frustums' images)."""
CAMERAS = "/cameras"
FRUSTUM_IMAGE_WIDTH = 320
JPEG_QUALITY = 80
GHOST = (150, 150, 150)
WRONG_RGB = (230, 30, 30)
SELECT_RGB = (255, 212, 0)
DYNAMIC = ("/rays/", "/pred/", "/labels/", "/errors/", "/selection")
"""Node prefixes redrawn when the threshold moves."""


def add_layer_groups(scene) -> dict:
    """The group frames: ``/cameras`` and one per :data:`LAYER_NODE` value. Returns {name: frame handle}."""
    return {g: scene.add_frame(g, show_axes=False) for g in (CAMERAS, *LAYER_NODE.values())}


def initial_camera(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of the first browser camera: above the views' mean centre, looking at the origin."""
    centres = np.array([c.center for c in scene.cameras])
    target = np.zeros(3)
    eye = centres.mean(axis=0) if len(centres) > 1 else centres[0]
    eye = target + (eye - target) + np.array([0.0, 0.0, 3.0])
    if np.linalg.norm(eye[:2]) < 1e-3:
        eye = eye + np.array([8.0, 0.0, 0.0])
    return eye * 1.3, target


def draw_static(scene, cur: Current, *, show_images: bool, on_frustum_click: Callable) -> None:
    """Frustums (with their images when ``show_images``) and true bricks: they do not follow the threshold.

    ``on_frustum_click(client, k)`` is called when a browser clicks view k's frustum.
    """
    cams = cur.scene.cameras
    span = max(np.ptp(np.array([cam.center for cam in cams]), axis=0).max(), 4.0)
    for k, cam in enumerate(cams):
        h = cur.add(f"/cameras/view_{k}", add_camera_frustum(
            scene, f"/cameras/view_{k}", cam, scale=0.08 * span, thickness=0.01 * span * 0.1, color=(40, 40, 40),
            image=resize_to_width(cur.images[k], FRUSTUM_IMAGE_WIDTH) if show_images else None,
            format="jpeg", jpeg_quality=JPEG_QUALITY))
        h.on_click(lambda ev, k=k: on_frustum_click(ev.client, k))
        cur.add(f"/cameras/label_{k}", scene.add_label(
            f"/cameras/label_{k}", f"view {k}", position=cam.center, font_screen_scale=0.8))
    for j, b in enumerate(cur.scene.bricks):
        cur.add(f"/truth/brick_{j}", add_brick_mesh(
            scene, f"/truth/brick_{j}", cur.library, b.shape, color=GHOST, opacity=0.25, wireframe=False,
            cast_shadow=False, receive_shadow=False, wxyz=b.quaternion, position=b.position))


def draw_dynamic(scene, cur: Current, *, hide_faint: bool, on_brick_click: Callable[[int], None]) -> None:
    """Rays, predicted bricks, wrong marks, labels and error lines of ``cur.pred`` (replacing the old ones).

    ``on_brick_click(i)`` is called when a browser clicks predicted brick i. Call :func:`draw_selection`
    after it: the selection's nodes are removed here.
    """
    for prefix in DYNAMIC:
        cur.remove(prefix)
    pred, score, lib = cur.pred, cur.score, cur.library
    used, faint = ray_segments(pred, cur.scene)
    for name, (pts, cols), thick in (("used", used, 0.025), ("faint", faint, 0.01)):
        if len(pts):
            cur.add(f"/rays/{name}", scene.add_line_segments(
                f"/rays/{name}", pts, cols, thickness=thick, visible=name == "used" or not hide_faint))
    for i, b in enumerate(pred.bricks):
        shape = lib.shapes.get(b.shape)
        if shape is None:
            continue
        h = cur.add(f"/pred/brick_{i}", add_brick_mesh(
            scene, f"/pred/brick_{i}", lib, b.shape, texture=b.texture, wxyz=b.quaternion, position=b.position,
            flat_shading=True))
        h.on_click(lambda ev, i=i: on_brick_click(i))
        wrong = score is not None and score.correct[i] is False
        if wrong:
            cur.add(f"/pred/wrong_{i}", add_brick_mesh(
                scene, f"/pred/wrong_{i}", lib, b.shape, color=WRONG_RGB, wireframe=True, scale=1.12,
                wxyz=b.quaternion, position=b.position))
        text = f"{i} {b.shape} {b.texture}" + (" WRONG" if wrong else "") + (f" ({b.fallback})" if b.fallback else "")
        cur.add(f"/labels/brick_{i}", scene.add_label(
            f"/labels/brick_{i}", text, position=np.asarray(b.position) + np.array([0, 0, shape.size[2] / 2 + 0.2]),
            font_screen_scale=0.7))
    if score is not None and score.match:
        seg = np.array([[pred.bricks[p].position, cur.scene.bricks[t].position] for p, t in score.match.items()],
                       np.float32)
        cur.add("/errors/lines", scene.add_line_segments("/errors/lines", seg, WRONG_RGB, thickness=0.04))


def ray_segments(pred: Prediction, scene: Scene, brick: int | None = None):
    """The keypoint rays of ``pred`` (of brick ``brick`` alone when given), split into used and faint.

    Each ray runs from the camera centre through the brick's keypoint in that view to 1.15 times the
    brick's depth along it (at least 1 unit). Returns ``((points, colours) used, (points, colours) faint)``,
    each (N, 2, 3): float32 endpoints and uint8 RGB per endpoint. Used rays (views in ``views_used``) are
    coloured by confidence (:func:`viewers.overlays.confidence_color`), faint rays are that colour
    washed out 65 % towards light grey.
    """
    used_p, used_c, faint_p, faint_c = [], [], [], []
    for i, b in enumerate(pred.bricks):
        if brick is not None and i != brick:
            continue
        for k, cam in enumerate(scene.cameras):
            if not np.all(np.isfinite(b.keypoints[k])):
                continue
            o, d = pixel_rays(cam.K, cam.world_from_camera, b.keypoints[k][None])
            length = max(float(np.dot(np.asarray(b.position) - o[0], d[0])) * 1.15, 1.0)
            seg = np.stack([o[0], o[0] + length * d[0]])
            conf = float(b.confidence[k])
            if k in b.views_used:
                used_p.append(seg)
                used_c.append(np.repeat(confidence_color(conf)[None], 2, axis=0))
            else:
                faint_p.append(seg)
                col = 0.35 * confidence_color(conf).astype(np.float32) + 0.65 * 225
                faint_c.append(np.repeat(col.astype(np.uint8)[None], 2, axis=0))

    def pack(p, cl):
        return np.array(p, np.float32).reshape(-1, 2, 3), np.array(cl, np.uint8).reshape(-1, 2, 3)

    return pack(used_p, used_c), pack(faint_p, faint_c)


def draw_selection(scene, cur: Current, selected: int | None, *, show_images: bool) -> None:
    """The selected brick's yellow wireframe and rays, and its masks on the frustums' images (when
    ``show_images``); ``selected`` None removes them and puts the plain images back."""
    cur.remove("/selection")
    cur.remove("/rays/selected")
    images = cur.images
    if selected is not None:
        b = cur.pred.bricks[selected]
        if b.shape in cur.library.shapes:
            cur.add("/selection", add_brick_mesh(
                scene, "/selection", cur.library, b.shape, color=SELECT_RGB, wireframe=True, scale=1.2,
                wxyz=b.quaternion, position=b.position))
        (up, _), (fp, _) = ray_segments(cur.pred, cur.scene, selected)
        pts = np.concatenate([up, fp])
        if len(pts):
            cur.add("/rays/selected", scene.add_line_segments("/rays/selected", pts, SELECT_RGB, thickness=0.05))
        images = [view_overlay(cur.images[k], k, cur.pred, cur.scene, cur.colors, selected, masks_only=True)
                  for k in range(cur.scene.num_views)]
    if show_images:
        set_frustum_images(cur, images)


def set_frustum_images(cur: Current, images: list[np.ndarray] | None) -> None:
    """Show ``images[k]`` (scaled to :data:`FRUSTUM_IMAGE_WIDTH`) in view k's frustum; None removes them."""
    for k in range(cur.scene.num_views):
        node = cur.nodes.get(f"/cameras/view_{k}")
        if node is not None:
            node.image = None if images is None else resize_to_width(images[k], FRUSTUM_IMAGE_WIDTH)
