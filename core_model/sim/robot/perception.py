"""Perception in the robot cell: the wrist camera takes 4 views of the target, the model reads them.

As in the paper's appendix, the arm carries an RGB camera on its wrist and looks at the target model in the
Detection Area from 4 viewpoints. The viewpoints are the scene's own cameras (the generator's camera
distribution: azimuths 45 + 90 k +- 30 degrees, elevation 45 +- 15, distance 12 +- 1.5 units), shifted to
the Detection Area, with the scene's intrinsics and image size. The camera is mounted
:data:`CAMERA_AHEAD_M` in front of the fingertips on the grasp axis, its optical axis along the grasp
frame's z, its x and y along the grasp frame's (OpenCV: x right, y down, z forward), so the hand never
appears in its images.

Where the arm cannot put the camera at a viewpoint (the null-space IK of
:meth:`~core_model.sim.robot.panda.Panda.solve`, from four seeds, misses it), the camera is moved towards the target along the
same line of sight, 10 % of the distance at a time down to half of it; a view that is still out of reach is
not taken. Each view's record says the distance it was taken from. The arm moves between viewpoints in joint
space under physics; each image is rendered by the brick world's renderer (TinyRenderer) from the camera
pose the arm actually reached (forward kinematics), and that pose, in scene coordinates, is the camera the
model is given.

``--sequence predicted`` then runs the model (the bundled checkpoint of the scene's library by default) on
the views (``core_model.checkpoint.LoadedModel.run`` and ``core_model.predict.predict_scene``, as
``neural-assembler predict`` does), refines it by synthesis with ``--refine`` (``core_model.sim.synthesis``,
as ``predict --refine``), and turns the prediction into instructions in its predicted order
(:func:`core_model.sim.player.predicted_sequence`).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from core_model.geometry import matrix_to_quat, quat_to_matrix
from core_model.io import write_png
from core_model.library import BrickLibrary
from core_model.scene import Camera, Scene

from ..player import Item, predicted_sequence, settled_prediction

CAMERA_AHEAD_M = 0.02
"""The wrist camera's optical centre lies this far beyond the grasp point (metres)."""


def bundled_model(scene: Scene, library: BrickLibrary):
    """The bundled checkpoint of ``scene``'s library, loaded for inference on the CPU."""
    from core_model.checkpoint import load_model

    return load_model(None, "cpu", library=scene.library)


def grasp_pose_for_camera(world_from_camera: np.ndarray, ahead: float) -> tuple[np.ndarray, np.ndarray]:
    """Grasp-frame (position (3,), wxyz (4,)) that puts the wrist camera at ``world_from_camera`` (4x4, OpenCV)."""
    R = world_from_camera[:3, :3]
    return world_from_camera[:3, 3] - ahead * R[:, 2], matrix_to_quat(R)


def camera_from_grasp(position: np.ndarray, quaternion: np.ndarray, ahead: float) -> np.ndarray:
    """4x4 world_from_camera (OpenCV) of the wrist camera for a grasp-frame pose."""
    R = quat_to_matrix(quaternion)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(position) + ahead * R[:, 2]
    return T


def move_joints(cell, target: np.ndarray, phase: str, on_frame=None, speed: float = 1.5) -> None:
    """Drive the arm to ``target`` (9,) joints along a straight line in joint space (``speed`` rad/s on the
    joint that moves most), then let it come to rest (20 ticks)."""
    p = cell.params
    start = cell.arm.joints()
    tick = p.control_every * p.time_step
    n = max(1, math.ceil(float(np.abs(target[:7] - start[:7]).max()) / (speed * tick)))
    for k in range(1, n + 1):
        s = 0.5 - 0.5 * math.cos(math.pi * k / n)
        cell.tick(start + (target - start) * s, None, phase, on_frame)
    for _ in range(20):
        cell.tick(target, None, phase, on_frame)


def _solve_view(arm, position: np.ndarray, quaternion: np.ndarray):
    """Null-space IK for a viewpoint from four seeds: the rest pose, and the rest pose with the base joint
    turned towards the viewpoint (and half a radian either side); the first reachable answer, else the
    rest pose's."""
    first = None
    for turn in (None, 0.0, 0.5, -0.5):
        seed = arm.rest.copy()
        if turn is not None:
            seed[0] = math.atan2(position[1] - arm.base[1], position[0] - arm.base[0]) + turn
        r = arm.solve(position, quaternion, seed, iterations=10)
        if r.reachable:
            return r
        first = first or r
    return first


def take_views(cell, scene: Scene, on_frame=None) -> tuple[list[Camera], list[np.ndarray], list[dict]]:
    """Take the wrist-camera views of the target (see the module docstring): (cameras in scene coordinates,
    (H, W, 3) uint8 images, one record per viewpoint: ``view``, ``reached``, ``distance_ratio``,
    ``position_error`` (units between the reached and the asked camera centre))."""
    ahead = CAMERA_AHEAD_M / cell.params.scale
    cams, images, records = [], [], []
    target_centre = np.mean([b.position for b in scene.bricks], axis=0) if scene.bricks else np.zeros(3)
    for k, cam in enumerate(scene.cameras):
        T = np.array(cam.world_from_camera, dtype=np.float64).copy()
        T[:3, 3] += cell.detection
        look = target_centre + cell.detection
        rec = {"view": k, "reached": False, "distance_ratio": None, "position_error": None}
        for ratio in (1.0, 0.9, 0.8, 0.7, 0.6, 0.5):
            Tk = T.copy()
            Tk[:3, 3] = look + (T[:3, 3] - look) * ratio
            pos, quat = grasp_pose_for_camera(Tk, ahead)
            r = _solve_view(cell.arm, pos, quat)
            if r.reachable:
                move_joints(cell, r.joints, "look", on_frame)
                gp, gq = cell.arm.grasp_pose()
                reached = camera_from_grasp(gp, gq, ahead)
                rec.update(reached=True, distance_ratio=ratio,
                           position_error=float(np.linalg.norm(reached[:3, 3] - Tk[:3, 3])))
                rgb, _ = cell.world.render_view(Camera(K=cam.K, world_from_camera=reached, width=cam.width,
                                                       height=cam.height))
                in_scene = reached.copy()
                in_scene[:3, 3] -= cell.detection
                cams.append(Camera(K=cam.K.copy(), world_from_camera=in_scene, width=cam.width, height=cam.height,
                                   image=f"view_{len(images)}.png", name=cam.name or f"view_{k}"))
                images.append(rgb)
                break
        records.append(rec)
    move_joints(cell, cell.arm.rest.copy(), "look", on_frame)
    return cams, images, records


def _score(items: list[Item], scene: Scene, library: BrickLibrary) -> dict:
    """The Per-scene Acc (``prediction_correct``) and Complete Rate (percent) of instructions against the
    target, to set the execution against (``core_model.metrics`` on the instructions' poses)."""
    if not scene.bricks:
        return {}
    from core_model.metrics import Thresholds, per_scene_metrics

    thr = Thresholds.for_library(library)
    ok = [it for it in items if it.shape in library.shapes]
    as_pred = settled_prediction(scene, ok, np.array([it.position for it in ok]).reshape(-1, 3),
                                 np.array([it.quaternion for it in ok]).reshape(-1, 4), library, thr)
    m = per_scene_metrics(as_pred, scene, library, thr)
    return {"prediction_correct": bool(m["per_scene_correct"]) and len(ok) == len(items),
            "prediction_complete_rate": 100.0 * m["complete_rate"]}


def perceive(cell, scene: Scene, *, model=None, on_frame=None, refine: bool = False) -> tuple[list[Item], dict]:
    """The predicted instructions from the wrist views: (items in the predicted order, a record of the
    views, the prediction's problems and its bricks). With ``refine`` the network's prediction is refined by
    synthesis on the same views (``core_model.sim.synthesis.refiner``, as ``predict --refine``)."""
    from core_model.predict import predict_scene

    cams, images, records = take_views(cell, scene, on_frame)
    info = {"views": records, "views_taken": len(images), "problems": [], "refined": False}
    if not images:
        info["problems"].append("no viewpoint was within the arm's reach: nothing to predict from")
        return [], info
    model = model or bundled_model(scene, cell.library)
    with tempfile.TemporaryDirectory(prefix="robot_views_") as tmp:
        for cam, img in zip(cams, images):
            write_png(Path(tmp) / cam.image, img)
        seen = Scene(library=scene.library, cameras=cams, bricks=[], edges=[], order=[], path=Path(tmp),
                     name=scene.name)
        raw = model.run(seen)
        pred = predict_scene(raw, seen, cell.library)
        if refine:
            from core_model.sim.synthesis.refiner import refined
            from core_model.sim.synthesis.search import RefineParams

            info["network"] = _score(predicted_sequence(pred)[0], scene, cell.library)
            pred = refined(pred, seen, raw, cell.library, RefineParams())
            info["refined"] = True
    items, problems = predicted_sequence(pred)
    info["problems"] += problems
    info.update(_score(items, scene, cell.library))
    info["predicted"] = [{"shape": it.shape, "texture": it.texture, "position": it.position.tolist()} for it in items]
    return items, info
