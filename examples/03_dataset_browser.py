"""Browse a whole dataset worst first: the inspector's Dataset tab over the bundled LEGO samples.

Every scene is predicted by the bundled LEGO model (kept in memory: the bundled data is not written to)
and scored against its ground truth; the list is sorted worst first, so the scene to look at is on top.
Tick "Failures only" to keep the scenes the model got wrong.

    .venv/bin/python examples/03_dataset_browser.py
    .venv/bin/python examples/03_dataset_browser.py --dataset sample_scenes/data/clevr --port 8081
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(dataset: Path = SAMPLES / "lego", port: int = 8080, checkpoint: Path | None = None) -> None:
    """Serve the inspector for every scene of DATASET, worst first, on 127.0.0.1:PORT until interrupted.

    Args:
        dataset: A dataset folder (default: the bundled LEGO samples).
        port: Port to serve on (bound to 127.0.0.1 only).
        checkpoint: Model checkpoint (default: the bundled one of the dataset's library).
    """
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    entries = open_path(dataset, checkpoint=checkpoint, progress=True, cache=False)  # data untouched
    inspector = Inspector(entries, host="127.0.0.1", port=port)
    inspector.browser.gui_sort.value = "worst first"
    print("scenes, worst first:", ", ".join(entries[i].name for i in inspector.listed()))
    inspector.serve_forever()


if __name__ == "__main__":
    tyro.cli(main)
