"""Inspect a scene in the browser (viser): cameras, keypoint rays, triangulated bricks, the assembly DAG.

Runs the bundled model on the scene (kept in memory: nothing is written beside it) and serves the
inspector on http://127.0.0.1:PORT. Move "View threshold" and watch the bricks move; Ctrl+C (or SIGTERM)
stops it.

    .venv/bin/python examples/02_inspect.py
    .venv/bin/python examples/02_inspect.py --path sample_scenes/data/lego/scene_000001 --port 8081
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(path: Path = SAMPLES / "clevr" / "scene_000000", port: int = 8080, checkpoint: Path | None = None) -> None:
    """Serve the inspector for PATH on 127.0.0.1:PORT until interrupted.

    Args:
        path: A scene folder (default: the first bundled CLEVR sample), or a dataset folder.
        port: Port to serve on (bound to 127.0.0.1 only).
        checkpoint: Model checkpoint (default: the bundled one of the data's library).
    """
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    entries = open_path(path, checkpoint=checkpoint, cache=False)  # predictions in memory: data untouched
    Inspector(entries, host="127.0.0.1", port=port).serve_forever()


if __name__ == "__main__":
    tyro.cli(main)
