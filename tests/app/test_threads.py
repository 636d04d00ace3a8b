"""Torch threads on any machine (issue 15): the CLI sets OMP_WAIT_POLICY before torch loads, --threads
reaches torch in every command that runs the model, the default is 1 thread (or OMP_NUM_THREADS)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from core_model import threads
from core_model.errors import InputError

REPO = Path(__file__).resolve().parents[2]
MODEL_COMMANDS = ("train", "predict", "evaluate", "demo", "view", "annotate")
SAMPLE = REPO / "sample_scenes" / "data" / "clevr" / "scene_000002"

#: Runs ``app.cli.main(argv)`` for each argv of the JSON list in sys.argv[1], in one process, with each
#: command's ``run`` replaced by a probe that prints, as JSON, torch's thread count when the command starts
#: and OMP_WAIT_POLICY as it was when torch was first imported (recorded by an import hook, so "set too
#: late" cannot pass). Before each run torch is set to 7 threads, so the default must be applied anew.
PROBE = r"""
import importlib, json, os, sys
seen = {}
class TorchImportSpy:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" and "policy" not in seen:
            seen["policy"] = os.environ.get("OMP_WAIT_POLICY")
        return None
sys.meta_path.insert(0, TorchImportSpy())
from app import cli
real_import = importlib.import_module
class Patched:
    @staticmethod
    def import_module(name):
        mod = real_import(name)
        def probe(cfg):
            import torch
            print(json.dumps({"threads": torch.get_num_threads(), "policy_at_torch_import": seen.get("policy"),
                              "cfg_threads": cfg.threads}))
            return 0
        mod.run = probe
        return mod
cli.importlib = Patched
for argv in json.loads(sys.argv[1]):
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(7)
    assert cli.main(argv) == 0
"""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMP_", "MKL_"))}
    env.update(extra)
    return env


def _probe(*argvs: list[str], **env: str) -> list[dict]:
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(argvs)], capture_output=True, text=True,
                         cwd=REPO, env=_env(**env), timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == len(argvs), out.stdout
    return [json.loads(ln) for ln in lines]


def _args(command: str, tmp: Path) -> list[str]:
    """The smallest valid arguments of ``command`` (the probe never runs the command itself)."""
    return {"train": ["--data", str(tmp)], "predict": [str(tmp)], "evaluate": ["--data", str(tmp)],
            "demo": [], "view": [str(tmp)], "annotate": [str(tmp)]}[command]


def test_threads_option_reaches_torch_and_the_policy_is_set_before_torch_loads(tmp_path):
    """Every command that runs the model: --threads 2 gives torch 2 threads, no --threads gives 1; the
    wait policy was PASSIVE when torch loaded (whichever command imported it first)."""
    for first in ("predict", "train"):  # predict imports torch lazily, train at import time
        argvs = [[first, *_args(first, tmp_path), "--threads", "2"]]
        for command in MODEL_COMMANDS:
            argvs += [[command, *_args(command, tmp_path), "--threads", "2"], [command, *_args(command, tmp_path)]]
        got = _probe(*argvs)
        assert all(g["policy_at_torch_import"] == "PASSIVE" for g in got)
        assert [g["threads"] for g in got] == [2] + [2, threads.DEFAULT_THREADS] * len(MODEL_COMMANDS)
        assert [g["cfg_threads"] for g in got] == [2] + [2, None] * len(MODEL_COMMANDS)
    assert threads.DEFAULT_THREADS == 1


def test_the_users_environment_wins():
    """OMP_WAIT_POLICY and OMP_NUM_THREADS set by the user (or torchrun) are kept; --threads beats both."""
    users, asked = _probe(["predict", "x"], ["predict", "x", "--threads", "1"], OMP_WAIT_POLICY="ACTIVE",
                          OMP_NUM_THREADS="2")
    assert users["policy_at_torch_import"] == "ACTIVE" and users["threads"] == 2 and asked["threads"] == 1


@pytest.mark.parametrize("bad", ["0", "-3", "100000"])
def test_a_bad_thread_count_is_one_line(bad):
    out = subprocess.run([sys.executable, "-m", "app.cli", "predict", str(SAMPLE), "--threads", bad],
                         capture_output=True, text=True, cwd=REPO, env=_env(), timeout=300)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip().splitlines() == [
        f"neural-assembler predict: error: --threads: expected an integer >= 1 and <= 1024, got {bad}"]


def test_a_real_predict_runs_with_the_threads_asked_for(tmp_path):
    """End to end: the model runs (bundled checkpoint) and torch still has the asked-for threads after."""
    scene = shutil.copytree(SAMPLE, tmp_path / "scene")
    code = ("import sys, torch; from app import cli; rc = cli.main(sys.argv[1:]); "
            "print(rc, torch.get_num_threads(), __import__('os').environ['OMP_WAIT_POLICY'])")
    out = subprocess.run([sys.executable, "-c", code, "predict", str(scene), "--threads", "2", "--no-progress"],
                         capture_output=True, text=True, cwd=REPO, env=_env(), timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "0 2 PASSIVE"
    assert (scene / "prediction.json").is_file()


def test_resolve_and_prepare_without_a_process():
    env: dict[str, str] = {}
    assert threads.prepare_environment(env) == {"OMP_WAIT_POLICY": "PASSIVE"} and env["OMP_WAIT_POLICY"] == "PASSIVE"
    mine = {"OMP_WAIT_POLICY": "ACTIVE"}
    assert threads.prepare_environment(mine) == {} and mine == {"OMP_WAIT_POLICY": "ACTIVE"}
    assert threads.resolve_threads(None, {}) == 1
    assert threads.resolve_threads(None, {"OMP_NUM_THREADS": "4"}) is None  # torch already follows it
    assert threads.resolve_threads(3, {"OMP_NUM_THREADS": "4"}) == 3
    for bad in (0, -1, 1025, True, 2.0, "2"):
        with pytest.raises(InputError, match="--threads: expected an integer"):
            threads.resolve_threads(bad, {})
