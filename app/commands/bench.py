"""`neural-assembler bench TARGET ...`: one benchmark per target, each living in its own package."""

from __future__ import annotations

import importlib
import importlib.util
import sys

HELP = ("Measure speed: 'bench generate' (scene generation), 'bench predict' (T1 forward, T2 triangulation+order), "
        "'bench playback', 'bench assemble' (the robot cell).")

TARGETS = {
    "generate": ("sample_scenes.bench", "scenes per second (1 worker, all cores), physics vs rendering share"),
    "predict": ("core_model.bench", "T1 forward pass and T2 triangulation + order per scene, medians"),
    "playback": ("viewers.playback_bench", "physics steps and streamed frames per second during playback"),
    "assemble": ("core_model.sim.robot_bench", "robot cell, headless: seconds per scene (median), physics steps/s"),
}


def _available() -> dict[str, tuple[str, str]]:
    return {k: v for k, v in TARGETS.items() if importlib.util.find_spec(v[0]) is not None}


def main(argv: list[str], prog: str) -> int:
    targets = _available()
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: {prog} TARGET [--help] [ARGS...]\n\ntargets:")
        for name, (_, h) in targets.items():
            print(f"  {name:10s} {h}")
        return 0 if argv else 2
    name = argv[0]
    if name not in targets:
        print(f"{prog}: unknown target {name!r} (choose from {', '.join(targets)})", file=sys.stderr)
        return 2
    import tyro

    module = importlib.import_module(targets[name][0])
    cfg = tyro.cli(module.Config, args=argv[1:], prog=f"{prog} {name}", description=targets[name][1])
    return int(module.run(cfg) or 0)
