"""Annotate a capture in the browser: photos + cameras -> a capture folder -> the annotation UI.

Stands in for a real capture with a bundled scene: its photos are written as plain image files and its
cameras as the cameras JSON that ``neural-assembler calibrate`` writes; ``annotation.capture.import_capture``
(what ``neural-assembler capture import`` runs) turns them into a capture folder, and the annotation UI
serves it on http://127.0.0.1:PORT. Add bricks, move them over the photos, Export. Ctrl+C stops it;
every change is already saved in the capture folder.

    .venv/bin/python examples/06_annotate_capture.py
    .venv/bin/python examples/06_annotate_capture.py --scene sample_scenes/data/clevr/scene_000003 --port 8091
"""

from __future__ import annotations

import json
from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def photos_and_cameras(scene_dir: Path, out: Path) -> Path:
    """Write the scene's photos (``out/photos/*.png``) and ``out/cameras.json``; returns the photos folder."""
    from core_model.io import write_png
    from core_model.scene import load_scene

    scene = load_scene(scene_dir)
    photos = out / "photos"
    photos.mkdir(parents=True, exist_ok=True)
    cams = []
    for k, cam in enumerate(scene.cameras):
        name = f"photo_{k:02d}.png"
        write_png(photos / name, scene.image(k))
        cams.append({"image": name, "K": cam.K.tolist(), "world_from_camera": cam.world_from_camera.tolist()})
    (out / "cameras.json").write_text(json.dumps({"library": scene.library, "cameras": cams}, indent=1))
    return photos


def main(scene: Path = SAMPLES / "lego" / "scene_000000", work: Path = Path("annotate_example"), port: int = 8090) -> None:
    """Build WORK/capture from SCENE's photos and cameras, then serve the annotation UI on 127.0.0.1:PORT.

    Args:
        scene: Scene whose photos and cameras stand in for a capture (default: a bundled LEGO sample).
        work: Folder for the photos, cameras.json, the capture and the exported dataset.
        port: Port of the annotation UI (bound to 127.0.0.1 only).
    """
    from annotation.capture import import_capture
    from annotation.ui import AnnotatorUI
    from core_model.scene import load_scene

    photos = photos_and_cameras(scene, work)
    library = load_scene(scene).library
    capture = work / "capture"
    if (capture / "annotation.json").exists():  # a second run: keep what was annotated (import refuses to
        print(f"capture {capture}: reopened (already imported)")  # replace an annotated capture)
    else:
        report = import_capture(photos, capture, library=library, cameras=work / "cameras.json")
        print(f"capture {report.folder}: {len(report.views)} views" + "".join(f"\n  {p}" for p in report.problems))
    AnnotatorUI(capture, dataset=work / "annotated", host="127.0.0.1", port=port).serve_forever()


if __name__ == "__main__":
    tyro.cli(main)
