"""Watch the Franka Panda build a scene in the browser: the inspector's Robot tab (viser).

Runs the bundled model on the scene (kept in memory: nothing is written beside it), serves the inspector
on http://127.0.0.1:PORT and, with ``--play`` (the default), starts the Robot tab building the chosen
sequence at once, as its Play button does (docs/robot.md, "Robot tab"; docs/inspector.md). Open the Robot
tab to see the arm, the tray, the target and each step's verdict; Previous / Next / Play / Pause and the
step slider work as in the Playback tab. Ctrl+C (or SIGTERM) abandons the running step and stops.

    .venv/bin/python examples/10_robot_tab.py
    .venv/bin/python examples/10_robot_tab.py --path sample_scenes/data/lego/scene_000002 --sequence predicted --speed 4
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(path: Path = SAMPLES / "clevr" / "scene_000007", port: int = 8080,
         sequence: Literal["truth", "predicted"] = "truth", speed: float = 1.0, play: bool = True,
         checkpoint: Path | None = None) -> None:
    """Serve the inspector for PATH on 127.0.0.1:PORT with the Robot tab building SEQUENCE, until interrupted.

    Args:
        path: A scene folder (default: a bundled CLEVR sample of 5 bricks), or a dataset folder.
        port: Port to serve on (bound to 127.0.0.1 only).
        sequence: "truth" (the scene's own instructions) or "predicted" (the inspector's prediction).
        speed: Simulated seconds per wall second (1 = real time; the tab's slider goes from 0.25 to 8).
        play: Start building at once (otherwise press Play in the Robot tab).
        checkpoint: Model checkpoint (default: the bundled one of the data's library).
    """
    start(path, port, sequence, speed, play, checkpoint).serve_forever()


def start(path: Path, port: int, sequence: str = "truth", speed: float = 1.0, play: bool = True,
          checkpoint: Path | None = None):
    """The running inspector (viewers.inspector.Inspector) for PATH with its Robot tab set to SEQUENCE at
    SPEED (clamped to the tab's slider) and, with PLAY, building on the tab's worker thread."""
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    entries = open_path(path, checkpoint=checkpoint, cache=False)  # predictions in memory: data untouched
    inspector = Inspector(entries, host="127.0.0.1", port=port)
    robot = inspector.robot
    robot.gui_speed.value = min(max(speed, robot.gui_speed.min), robot.gui_speed.max)
    robot.gui_sequence.value = sequence  # on a change, its callback rebuilds the cell for this sequence
    if play:
        robot.play()  # what the tab's Play button does
    return inspector


if __name__ == "__main__":
    tyro.cli(main)
