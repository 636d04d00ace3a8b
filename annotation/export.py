"""Export an annotation as a scene: the capture's cameras, the annotated bricks with keypoints,
visible pixels and fractions measured by the simulator's renderer (exactly as the generators measure
them), rendered masks (optionally refined by GrabCut on the photos), into a dataset folder.

    from annotation.export import export_annotation
    folder = export_annotation(ann, "datasets/real", annotator="ada")   # = ann.export(...)
"""

from __future__ import annotations

import copy
import datetime as _dt
import getpass
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core_model.dataset import DATASET_FILE, is_dataset_dir, load_dataset, save_dataset_index
from core_model.scene import Brick, Scene, SceneFormatError, load_scene, save_scene
from core_model.validate import validate_scene

from .errors import AnnotationError

if TYPE_CHECKING:
    from .state import Annotation

EXPORT_TOOL = "neural-assembler annotate"


def annotated_scene(ann: "Annotation", *, grabcut: bool = False,
                    annotator: str | None = None) -> tuple[Scene, list[np.ndarray]]:
    """The annotated scene (cameras of the capture, bricks with rendered keypoints and visibility) and its
    (H, W) int32 masks (brick index + 1), from a consistent copy of ``ann``'s state."""
    from core_model.sim.render import observations

    from .render import refine_masks_grabcut

    with ann.lock:
        bricks = copy.deepcopy(ann.bricks)
        edges, order, revision = list(ann.edges), list(ann.order), ann.revision
    masks = None
    if grabcut and bricks:
        rendered = ann.renderer.render(ann.scene.cameras, bricks).masks
        masks = [refine_masks_grabcut(ann.scene.image(k), m) for k, m in enumerate(rendered)]
    obs = observations(ann.scene.cameras, bricks, ann.library, ann.renderer, masks=masks)
    out = [Brick(b.shape, b.texture, b.position.copy(), b.quaternion, b.yaw, obs.keypoints[i],
                 obs.visible_pixels[i], obs.visible_fraction[i]) for i, b in enumerate(bricks)]
    cams = copy.deepcopy(ann.scene.cameras)
    for k, c in enumerate(cams):
        c.mask = f"mask_{k}.png"
    scene = Scene(ann.scene.library, cams, out, edges, order,
                  source={**ann.scene.source, "capture": str(ann.path.resolve())}, path=ann.scene.path,
                  name=ann.path.name,
                  annotation={"annotator": annotator or default_annotator(),
                              "time": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
                              "tool": EXPORT_TOOL, "revision": revision,
                              "masks": "grabcut" if grabcut else "rendered"})
    return scene, obs.masks


def export_annotation(ann: "Annotation", dataset: str | os.PathLike, *, annotator: str | None = None,
                      name: str | None = None, split: str = "test", grabcut: bool = False) -> Path:
    """Write the annotated scene into dataset folder ``dataset`` (``dataset.json`` updated); returns the scene folder.

    The scene is written beside the target first and checked by ``core_model.validate.validate_scene``,
    so a refused export (:class:`SceneFormatError`) leaves the dataset as it was. It joins ``split``.
    """
    name = name or ann.path.name
    if not name or "/" in name or "\\" in name or name in (".", "..") or name.startswith("."):
        raise AnnotationError(f"name: {name!r} is not a scene folder name")
    if not ann.bricks:
        raise AnnotationError(f"{ann.path}: nothing to export, the capture has no bricks yet")
    ds = Path(dataset)
    scene, masks = annotated_scene(ann, grabcut=grabcut, annotator=annotator)
    splits: dict[str, list[str]] = {}
    generator: dict = {}
    if is_dataset_dir(ds):
        old = load_dataset(ds)
        if old.library and old.library != scene.library:
            raise AnnotationError(f"{ds / DATASET_FILE}: library: dataset is {old.library!r}, capture is {scene.library!r}")
        splits, generator = old.splits, old.generator
    staging = ds / f".{name}.export"
    shutil.rmtree(staging, ignore_errors=True)
    save_scene(scene, staging, masks=masks)
    problems = validate_scene(staging)
    if problems:
        shutil.rmtree(staging, ignore_errors=True)
        raise SceneFormatError(problems)
    folder = save_scene(load_scene(staging), ds / name)
    shutil.rmtree(staging, ignore_errors=True)
    splits.setdefault(split, [])
    if name not in splits[split]:
        splits[split].append(name)
    generator = {**generator, "tool": EXPORT_TOOL}
    all_names = {n for v in splits.values() for n in v}
    save_dataset_index(ds, library=scene.library, splits=splits, generator=generator,
                       counts={"scenes": len(all_names)})
    return folder


def default_annotator() -> str:
    """The login name of this process's user, or ``"unknown"`` when it has none."""
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no user database entry
        return "unknown"
