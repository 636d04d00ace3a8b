"""A simulated Franka Panda builds a scene from its true instructions, brick by brick, headless.

The robot cell (core_model.sim.robot, docs/robot.md) lays the scene's bricks out in a tray, then for every
instruction picks the brick from above, carries it to the Assembly Area and places it, and judges the step
from the physics (placed, standing, what the arm touched; for LEGO, plugged onto studs). At the end the
built replica is held still and compared with the scene. This is what ``neural-assembler assemble
--sequence truth`` runs; the report (docs/robot.md, "The report") is written to OUT, and with ``--gif`` an
overview GIF of the cell.

    .venv/bin/python examples/09_robot_cell.py
    .venv/bin/python examples/09_robot_cell.py --scene sample_scenes/data/lego/scene_000002 --gif /tmp/gifs
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(scene: Path = SAMPLES / "clevr" / "scene_000007", out: Path = Path("robot_report.json"),
         gif: Path | None = None) -> None:
    """Build SCENE (a scene folder) with the robot; print each step's verdict and the replica's; write OUT.

    Args:
        scene: Scene folder (default: a bundled CLEVR sample of 5 bricks).
        out: The JSON report to write (one scene, as ``assemble`` writes it).
        gif: Also write an animated GIF of the cell (an overview camera) into this folder.
    """
    from core_model.io import atomic_write_json
    from core_model.sim.playback import report_json
    from core_model.sim.robot.assemble import assemble_path

    report = assemble_path(scene, "truth", gif_dir=gif)
    r = report["scenes"][0]
    if "error" in r:
        raise SystemExit(f"{scene}: {r['error']}")
    print(f"{r['scene']}: {r['num_steps']} steps for {r['num_target']} target bricks")
    for s in r["steps"]:
        print(f"  {'ok  ' if s['ok'] else 'FAIL'} {s['message']}")
    rep = r["replica"]
    match = "no target to compare with" if rep["matching"] is None else \
        f"{'matches' if rep['matching'] else 'does not match'} the scene, complete rate {rep['complete_rate']:.0f}%"
    print(f"replica: {rep['built']} bricks built, {'standing' if rep['standing'] else 'not standing'} "
          f"(moved {rep['moved_in_hold']:.3f} units while held), {match}")
    for b in rep["bricks"]:
        target = "no target brick" if b["target"] is None else \
            f"target brick {b['target']}, {b['position_error']:.2f} units and {b['yaw_error_deg']:.1f} deg off"
        print(f"  step {b['step']}: {target}")
    first = r["first_failure"]
    print(("rebuilt" if r["success"] else "not rebuilt" + (f" (first failure: step {first['step']}, {first['cause']})"
                                                          if first else "")) +
          f" in {r['time_s']:.1f} s ({r['sim_time_s']:.1f} s simulated)")
    atomic_write_json(out, report_json(report))
    print(f"wrote {out}" + (f" and {r['gif']}" if gif is not None else ""))


if __name__ == "__main__":
    tyro.cli(main)
