"""Export scenes and their predictions to a Rerun recording (``.rrd``), for the Rerun viewer.

    from viewers.loading import open_path
    from viewers.rerun_export import export_rerun
    export_rerun(open_path("sample_scenes/data/clevr"), "out.rrd")

Entity tree per scene (``{scene}/...``): ``world/view_k`` (Transform3D + Pinhole, OpenCV RDF) with
``image`` (JPEG), ``pred_mask`` and ``true_mask`` (SegmentationImage), ``keypoints/pred`` and
``keypoints/true`` (Points2D); ``world/rays`` (LineStrips3D, colour = that view's confidence);
``world/pred/brick_i`` (Mesh3D in texture colour at the predicted pose, logged at its assembly step);
``world/truth`` (Boxes3D ghosts); ``dag`` (GraphNodes + GraphEdges). The timeline ``step`` has one
time per assembly step (0 = empty ground, s = after placing the s-th predicted brick).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from core_model.errors import InputError
from core_model.geometry import pixel_rays, quat_to_matrix
from core_model.library import load_library
from core_model.palette import brick_colors, texture_rgb

from .dag import layout
from .loading import SceneEntry
from .overlays import confidence_color

APP_ID = "neural_assembler"


def _jpeg(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return buf.tobytes()


def _log_scene(rec, e: SceneEntry) -> None:
    import rerun as rr

    scene, pred = e.scene, e.prediction
    lib = load_library(scene.library)
    root = e.name
    colors = brick_colors(pred.num_bricks)
    rec.set_time("step", sequence=0)
    rec.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    labels = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))]
    labels += [rr.AnnotationInfo(id=i + 1, label=f"{i} {b.shape} {b.texture}", color=tuple(int(c) for c in colors[i]))
               for i, b in enumerate(pred.bricks)]
    rec.log(f"{root}/world", rr.AnnotationContext(labels), static=True)
    strips, strip_colors = [], []
    for k, cam in enumerate(scene.cameras):
        ent = f"{root}/world/view_{k}"
        rec.log(ent, rr.Transform3D(translation=cam.center, mat3x3=cam.world_from_camera[:3, :3]), static=True)
        rec.log(ent, rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width, cam.height],
                                camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=1.0), static=True)
        rec.log(f"{ent}/image", rr.EncodedImage(contents=_jpeg(scene.image(k)), media_type="image/jpeg"), static=True)
        if pred.masks is not None and k < len(pred.masks):
            rec.log(f"{ent}/pred_mask", rr.SegmentationImage(np.asarray(pred.masks[k]).astype(np.uint16), opacity=0.5),
                    static=True)
        kps = np.array([b.keypoints[k] for b in pred.bricks]).reshape(-1, 2)
        rec.log(f"{ent}/keypoints/pred", rr.Points2D(kps, class_ids=np.arange(1, pred.num_bricks + 1), radii=3.0),
                static=True)
        if scene.bricks:
            rec.log(f"{ent}/keypoints/true", rr.Points2D(np.array([b.keypoints[k] for b in scene.bricks]),
                                                         colors=(255, 255, 255), radii=2.0), static=True)
        for b in pred.bricks:
            o, d = pixel_rays(cam.K, cam.world_from_camera, b.keypoints[k][None])
            length = max(float(np.dot(np.asarray(b.position) - o[0], d[0])) * 1.15, 1.0)
            strips.append([o[0], o[0] + length * d[0]])
            strip_colors.append(confidence_color(b.confidence[k]) if k in b.views_used else (200, 200, 200))
    if strips:
        rec.log(f"{root}/world/rays", rr.LineStrips3D(strips, colors=strip_colors, radii=0.01), static=True)
    if scene.bricks:
        sizes = [lib.shapes[b.shape].size for b in scene.bricks]
        rec.log(f"{root}/world/truth", rr.Boxes3D(
            half_sizes=np.array(sizes) / 2, centers=[b.position for b in scene.bricks],
            quaternions=[np.r_[b.quaternion[1:], b.quaternion[0]] for b in scene.bricks],
            colors=(160, 160, 160), labels=[f"true {j}" for j in range(len(scene.bricks))],
            fill_mode="MajorWireframe"), static=True)
    # the DAG, and one time step per assembly step
    pos = layout(pred.num_bricks, list(pred.edges), list(pred.order)) * np.array([80.0, -80.0])
    ids = [str(i) for i in range(pred.num_bricks)]
    rec.log(f"{root}/dag", rr.GraphEdges([(str(i), str(j)) for i, j in pred.edges], graph_type="directed"),
            static=True)
    for s in range(pred.num_bricks + 1):
        rec.set_time("step", sequence=s)
        placed = set(pred.order[:s])
        if s:
            i = pred.order[s - 1]
            b = pred.bricks[i]
            mesh = lib.shapes[b.shape].mesh if b.shape in lib.shapes else None
            if mesh is not None:
                v = np.asarray(mesh.vertices) @ quat_to_matrix(b.quaternion).T + b.position
                rgb = list(texture_rgb(lib, b.texture))
                rec.log(f"{root}/world/pred/brick_{i}", rr.Mesh3D(
                    vertex_positions=v, triangle_indices=np.asarray(mesh.faces), vertex_normals=None,
                    albedo_factor=rgb))
        if ids:
            rec.log(f"{root}/dag", rr.GraphNodes(
                ids, positions=pos, labels=[f"{i} {b.shape}" for i, b in enumerate(pred.bricks)],
                colors=[(44, 160, 44) if i in placed else (160, 160, 160) for i in range(pred.num_bricks)]))
        rec.log(f"{root}/step", rr.TextDocument(
            f"step {s}/{pred.num_bricks}" + (f": place brick {pred.order[s - 1]}" if s else ": empty ground")))


def _blueprint(e: SceneEntry):
    import rerun.blueprint as rrb

    root = e.name
    views = [rrb.Spatial2DView(origin=f"{root}/world/view_{k}", name=f"view {k}") for k in range(e.scene.num_views)]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=root, name=f"{root}: 3D"),
            rrb.Vertical(rrb.Grid(*views), rrb.Horizontal(rrb.GraphView(origin=f"{root}/dag", name="assembly DAG"),
                                                          rrb.TextDocumentView(origin=f"{root}/step", name="step"))),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


class RerunExportError(InputError):
    """Nothing could be exported, or the output path cannot take a file; one line, and no file written."""


def export_rerun(entries: list[SceneEntry], output: str | os.PathLike) -> tuple[Path, list[SceneEntry]]:
    """Write every showable entry into one ``.rrd`` (atomically); returns (path, the skipped entries).

    Raises :class:`RerunExportError`, writing nothing, when ``output`` is a folder or when every entry
    would be skipped (an empty recording is a failure, not a result).
    """
    import rerun as rr

    out = Path(output)
    if out.is_dir():
        raise RerunExportError(f"{out}: -o/--output: is a folder; give the .rrd file to write")
    good = [e for e in entries if e.ok]
    skipped = [e for e in entries if not e.ok]
    if not good:
        first = f"; first: {skipped[0].error}" if skipped and skipped[0].error else ""
        raise RerunExportError(f"nothing to export: all {len(entries)} scene(s) were skipped{first}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        rec = rr.RecordingStream(APP_ID)
        rec.save(tmp, default_blueprint=_blueprint(good[0]))
        for e in good:
            _log_scene(rec, e)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out, skipped
