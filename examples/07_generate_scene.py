"""Generate a small synthetic dataset: CLEVR-Assembly or LEGO-Assembly scenes, physically checked.

The generators (sample_scenes) drop bricks in the simulated world (core_model.sim), keep the ones that
stand, render the views and masks, and write a dataset folder (dataset.json, one folder per scene) that
every other command reads. Prints the scenes written and validates them.

    .venv/bin/python examples/07_generate_scene.py
    .venv/bin/python examples/07_generate_scene.py --library lego --count 4 --out /tmp/lego
"""

from __future__ import annotations

from pathlib import Path

import tyro


def main(library: str = "clevr", count: int = 2, out: Path = Path("generated"), seed: int = 0) -> None:
    """Write COUNT scenes of LIBRARY into OUT.

    Args:
        library: "clevr" or "lego".
        count: Number of scenes.
        out: Dataset folder to write (created).
        seed: Dataset seed (the same seed gives the same scenes).
    """
    from core_model.scene import load_scene
    from core_model.validate import validate_path
    from sample_scenes.generate import generate_dataset

    generate_dataset(library, count, out, seed=seed, workers=1, progress=False)
    for d in sorted(p for p in Path(out).iterdir() if (p / "scene.json").exists()):
        s = load_scene(d)
        print(f"  {d.name}: {len(s.bricks)} bricks, {s.num_views} views, {len(s.edges)} support edges")
    problems = validate_path(out)
    print(f"wrote {out}: " + ("valid" if not problems else f"{len(problems)} problem(s): {problems[0]}"))


if __name__ == "__main__":
    tyro.cli(main)
