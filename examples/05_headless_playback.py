"""Play scenes brick by brick in the physics simulator, headless, and report whether each stands.

The true assembly order of every bundled CLEVR sample is placed one brick at a time in the simulated
world (core_model.sim) and settled after each step; a scene is "stable" when no brick moved once placed,
"matching" when the final structure is the scene. Writes the report (and optionally one GIF per scene).

    .venv/bin/python examples/05_headless_playback.py
    .venv/bin/python examples/05_headless_playback.py --path sample_scenes/data/lego --gifs /tmp/gifs
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(path: Path = SAMPLES / "clevr", sequence: str = "truth", out: Path = Path("playback.json"),
         gifs: Path | None = None) -> None:
    """Play every scene under PATH; write the report to OUT.

    Args:
        path: Scene or dataset folder (default: the bundled CLEVR samples).
        sequence: "truth" (the scene's own order) or "predicted" (needs prediction.json files).
        out: The JSON report to write.
        gifs: Also write one animated GIF per scene into this folder.
    """
    from core_model.io import atomic_write_json
    from core_model.sim.playback import play_path, report_json

    report = play_path(path, sequence, gif_dir=gifs)
    for r in report["scenes"]:
        state = r["error"] if "error" in r else ("stands" if r["stable"] else "falls") + \
            ("" if r.get("matching", True) else ", not matching")
        print(f"  {r['scene']}: {state}")
    print(f"{len(report['scenes'])} scenes; summary: {report['summary']}")
    atomic_write_json(out, report_json(report))
    print(f"wrote {out}")


if __name__ == "__main__":
    tyro.cli(main)
