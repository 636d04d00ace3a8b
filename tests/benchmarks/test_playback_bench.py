"""Playback: physics steps per second (headless, true sequences of generated CLEVR scenes) and frames
streamed per second through viser (a bundled 7-brick sample scene). Run with ``make bench`` or ``neural-assembler bench
playback`` (which also times a 100-scene dataset). Figures: docs/playback.md.
"""

from __future__ import annotations

from viewers.playback_bench import headless, streaming


def test_physics_steps_per_second(benchmark):
    out = benchmark.pedantic(lambda: headless(3, seed=1), rounds=1, iterations=1)
    benchmark.extra_info.update({k: out[k] for k in ("physics_steps_per_s", "playback_s_per_scene")})
    assert out["physics_steps"] > 0 and out["bricks"] > 0


def test_frames_streamed_per_second(benchmark):
    out = benchmark.pedantic(lambda: streaming(), rounds=1, iterations=1)
    benchmark.extra_info.update({"fps_speed_1": out["speed_1"]["frames_per_s"],
                                 "fps_top_speed": out["top_speed"]["frames_per_s"]})
    assert out["bricks"] == 7 and out["speed_1"]["frames"] > 7 and out["top_speed"]["frames"] > 7
