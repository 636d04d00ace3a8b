"""`neural-assembler bench playback`: physics steps per second, frames streamed per second, and the time of
a headless playback of a dataset (docs/playback.md has the figures).

* headless: ``scenes`` freshly generated CLEVR-Assembly scenes (in memory), their true sequences played
  to the end with :func:`core_model.sim.playback.play_scene`; physics steps/s = simulated steps / playback time.
* streaming: one bundled sample scene (default sample_scenes/data/clevr/scene_000001, 7 bricks) in a viser
  server with the Playback tab, its prediction made from the truth (``core_model.bench.raw_from_truth``,
  1 px keypoint noise, no checkpoint needed), played to the end at speed 1 (paced to real time: the frame
  rate a user sees) and at the top speed (how many frames per second the server can push).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Config:
    scenes: int = 100
    """CLEVR-Assembly scenes to generate and play headless (0 = skip)."""
    seed: int = 0
    """Dataset seed of the generated scenes."""
    stream: bool = True
    """Also measure frames streamed per second through viser."""
    out: Path | None = None
    """Write the figures as JSON here."""


def headless(scenes: int, seed: int = 0) -> dict:
    """Generate ``scenes`` CLEVR scenes and play their true sequences: timings and the dataset summary."""
    from core_model.library import load_library
    from sample_scenes.clevr import generate_clevr_scene
    from sample_scenes.common import scene_rng

    from core_model.sim.playback import play_scene, summarize

    lib = load_library("clevr")
    t0 = time.perf_counter()
    generated = []
    for i in range(scenes):
        sc = generate_clevr_scene(scene_rng(seed, i), library=lib).scene
        sc.name = f"scene_{i:04d}"
        generated.append(sc)
    t_gen = time.perf_counter() - t0
    t1 = time.perf_counter()
    reports = [play_scene(sc, lib, "truth") for sc in generated]
    t_play = time.perf_counter() - t1
    steps = sum(r["physics_steps"] for r in reports)
    s = summarize(reports)
    return {"scenes": scenes, "generate_s": t_gen, "playback_s": t_play, "playback_s_per_scene": t_play / max(scenes, 1),
            "physics_steps": steps, "physics_steps_per_s": steps / t_play if t_play else None,
            "bricks": sum(r["num_steps"] for r in reports), "summary": s,
            "unstable_or_not_matching": [r["scene"] for r in reports if not (r["stable"] and r["matching"])]}


STREAM_SCENE = Path(__file__).resolve().parents[1] / "sample_scenes" / "data" / "clevr" / "scene_000001"
"""The scene :func:`streaming` plays by default (a bundled sample: 7 bricks, 4 views)."""


def streaming(scene_dir: str | Path = STREAM_SCENE) -> dict:
    """Frames per second streamed by the Playback tab for the scene in ``scene_dir``, at speed 1 and top speed."""
    import socket

    import viser

    from core_model.bench import raw_from_truth
    from core_model.library import load_library
    from core_model.predict import predict_scene
    from core_model.scene import load_scene

    from .playback_tab import PlaybackTab

    scene = load_scene(scene_dir)
    lib = load_library(scene.library)
    pred = predict_scene(raw_from_truth(scene, lib, noise_px=1.0), scene, lib)
    with socket.socket() as s:  # a free loopback port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    out = {"scene": str(scene_dir), "bricks": len(scene.bricks)}
    try:
        tab = PlaybackTab(server, lambda: (scene, pred, lib))
        for label, speed in (("speed_1", 1.0), ("top_speed", 1e6)):
            tab.load()
            tab.gui_speed.value = min(speed, 16.0)
            tab.frame_times.clear()
            if speed > 16:
                tab.gui_speed.max = speed
                tab.gui_speed.value = speed
            t0 = time.perf_counter()
            tab.play()
            tab.wait()
            dt = time.perf_counter() - t0
            n = len(tab.frame_times)
            span = tab.frame_times[-1] - tab.frame_times[0] if n > 1 else 0.0
            out[label] = {"frames": n, "seconds": dt, "frames_per_s": (n - 1) / span if span else None,
                          "physics_steps": sum(p.physics_steps for p in tab.players.values())}
        tab.stop()
    finally:
        server.stop()
    return out


def run(cfg: Config) -> int:
    figures: dict = {}
    if cfg.stream:
        figures["streaming"] = streaming()
        for k in ("speed_1", "top_speed"):
            f = figures["streaming"][k]
            print(f"streaming ({k.replace('_', ' ')}): {f['frames']} frames, {f['frames_per_s']:.1f} frames/s")
    if cfg.scenes:
        h = headless(cfg.scenes, cfg.seed)
        figures["headless"] = h
        s = h["summary"]
        print(f"headless: {h['scenes']} scenes ({h['bricks']} bricks) played in {h['playback_s']:.1f} s "
              f"({h['playback_s_per_scene'] * 1000:.0f} ms/scene), {h['physics_steps_per_s']:.0f} physics steps/s; "
              f"generation {h['generate_s']:.1f} s; stable and matching {s['stable_and_matching_share']:.0f}%")
    if cfg.out is not None:
        from core_model.io import atomic_write_json

        atomic_write_json(cfg.out, json.loads(json.dumps(figures, default=float)))
    return 0

