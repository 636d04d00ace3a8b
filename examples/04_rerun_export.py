"""Export scenes and their predictions to a Rerun recording (.rrd): photos, masks, cameras, bricks, DAG.

The bundled model predicts each scene (in memory; the data is not written to); open the recording with
``.venv/bin/rerun OUT``.

    .venv/bin/python examples/04_rerun_export.py && .venv/bin/rerun scene.rrd
    .venv/bin/python examples/04_rerun_export.py --path sample_scenes/data/lego --out lego.rrd
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(path: Path = SAMPLES / "clevr" / "scene_000000", out: Path = Path("scene.rrd"),
         checkpoint: Path | None = None) -> None:
    """Write the recording of PATH (a scene or dataset folder) to OUT.

    Args:
        path: Scene or dataset folder (default: the first bundled CLEVR sample).
        out: The .rrd file to write.
        checkpoint: Model checkpoint (default: the bundled one of the data's library).
    """
    from viewers.loading import open_path
    from viewers.rerun_export import export_rerun

    written, entries = export_rerun(open_path(path, checkpoint=checkpoint, cache=False), out)  # data untouched
    print(f"wrote {written} ({len(entries)} scene(s)); open it with: rerun {written}")


if __name__ == "__main__":
    tyro.cli(main)
