"""Robot cell, headless (``neural-assembler bench assemble``): seconds per scene and physics steps per second
while building two bundled CLEVR samples from their true sequences, against the same cells' physics at rest
in the same process (before each scene). Run with ``make bench`` or ``neural-assembler bench assemble``
(every bundled sample, or ``--data``). Figures: docs/robot.md ("bench assemble").
"""

from __future__ import annotations

from core_model.sim.robot_bench import Config, measure


def test_assemble_seconds_per_scene_and_physics_steps_per_second(benchmark):
    out = benchmark.pedantic(lambda: measure(Config(scenes=2)), rounds=1, iterations=1)
    keys = ("seconds_per_scene", "seconds_per_8_bricks", "physics_steps_per_s", "baseline_physics_steps_per_s",
            "physics_share", "step_success_rate")
    benchmark.extra_info.update({k: out[k] for k in keys})
    assert out["scenes"] == 2 and out["bricks"] == sum(s["bricks"] for s in out["per_scene"]) > 0
    assert out["seconds_per_scene"] > 0 and 0 < out["physics_steps_per_s"] < out["baseline_physics_steps_per_s"]
    assert out["step_success_rate"] > 0  # it built something: a fast run that places nothing is no figure


def test_bench_assemble_on_a_missing_folder_is_one_line(tmp_path, capsys):
    from app.cli import main

    assert main(["bench", "assemble", "--data", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere" in err[0] and "Traceback" not in err[0]
