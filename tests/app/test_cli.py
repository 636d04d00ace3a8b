"""The command line: the command list, every subcommand's --help, unknown commands, the nasm alias."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import _commands

REPO = Path(__file__).resolve().parents[2]
EXPECTED = {"generate", "stats", "validate", "train", "predict", "evaluate", "view", "demo", "export-rerun",
            "playback", "annotate", "capture", "calibrate", "board", "bench", "assemble", "perturb"}


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, cwd=REPO)


def test_help_lists_every_subcommand() -> None:
    out = cli("--help")
    assert out.returncode == 0
    listed = {ln.split()[0] for ln in out.stdout.splitlines() if ln.startswith("  ")}
    assert EXPECTED <= listed == set(_commands())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_subcommand_has_help(name: str) -> None:
    out = cli(name, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and name.split("-")[0] in out.stdout


@pytest.mark.parametrize("target", ["generate", "predict", "playback", "assemble"])
def test_bench_targets_have_help(target: str) -> None:
    out = cli("bench", target, "--help")
    assert out.returncode == 0, out.stderr
    assert f"bench {target}" in out.stdout


def test_unknown_command_is_one_clear_error() -> None:
    out = cli("frobnicate")
    assert out.returncode == 2 and "unknown command 'frobnicate'" in out.stderr and "Traceback" not in out.stderr


def test_console_scripts_installed() -> None:
    for name in ("neural-assembler", "nasm"):
        exe = shutil.which(name) or str(Path(sys.executable).parent / name)
        out = subprocess.run([exe, "--help"], capture_output=True, text=True)
        assert out.returncode == 0 and "commands:" in out.stdout


def test_cli_docs_are_current() -> None:
    """docs/cli.md is generated from --help; regenerate it with scripts/gen_cli_docs.py after a CLI change."""
    documented = (REPO / "docs" / "cli.md").read_text()
    for name in _commands():
        assert f"## {name}\n" in documented, f"docs/cli.md lacks '{name}': run scripts/gen_cli_docs.py"


def test_board_and_calibrate_take_their_defaults_from_the_board_spec():
    """The board you print with the defaults is the board calibrate expects with the defaults."""
    from annotation.calibration import BoardSpec
    from app.commands import board, calibrate

    spec = BoardSpec()
    for cfg in (board.Config(), calibrate.Config(photos=Path("photos"))):
        got = BoardSpec(cfg.squares_x, cfg.squares_y, cfg.square_mm / 1000, cfg.marker_mm / 1000, cfg.dictionary)
        assert got == spec


@pytest.mark.parametrize("unbuffered", [False, True], ids=["flush-at-exit", "print-mid-run"])
@pytest.mark.parametrize("args", [["--help"], ["stats", "sample_scenes/data/clevr"], ["calibrate", "--help"]],
                         ids=["usage", "stats", "tyro-help"])
def test_closed_pipe_ends_quietly(args: list[str], unbuffered: bool) -> None:
    """``nasm stats DATA | head -1``: the reader is gone before the first write; no traceback, exit 1.

    Buffered, the error surfaces at the final flush; with ``-u`` every print hits the closed pipe at once.
    """
    flags = ["-u"] if unbuffered else []
    p = subprocess.Popen([sys.executable, *flags, "-m", "app.cli", *args], cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()  # closed before the child (still importing) writes anything
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 1, err
    assert "Traceback" not in err and "BrokenPipeError" not in err and "Exception ignored" not in err, err


def test_open_pipe_still_gets_everything() -> None:
    out = cli("stats", "sample_scenes/data/clevr")
    assert out.returncode == 0 and out.stdout.startswith("8 scenes") and not out.stderr


@pytest.mark.skipif(shutil.which("make") is None, reason="make not installed")
def test_make_test_fails_when_no_test_is_collected() -> None:
    """pytest's exit 5 ("no tests collected") is a broken suite: `make test` (and .ci/run, which runs it) fails."""
    out = subprocess.run(["make", "-o", "setup", "test", "PYTEST_ARGS=tests/app/test_cli.py -q -k no_such_test_zzz"],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode != 0 and "collected no tests" in out.stderr, out.stdout + out.stderr


@pytest.mark.parametrize("command", ["playback", "assemble"])
def test_report_commands_refuse_bad_paths_in_one_line(command, tmp_path) -> None:
    scene = REPO / "sample_scenes" / "data" / "clevr" / "scene_000000"
    gif_file = tmp_path / "gif.txt"
    gif_file.write_text("x")
    cases = [
        ([str(tmp_path / "nope"), "--out", str(tmp_path / "r.json")], "nope: not found"),
        ([str(scene), "--out", str(tmp_path)], "--out: is a folder"),
        ([str(scene), "--out", str(tmp_path / "r.json"), "--gif", str(gif_file)], "--gif: is a file"),
    ]
    for args, needle in cases:
        out = cli(command, *args)
        assert out.returncode == 2 and needle in out.stderr and "Traceback" not in out.stderr, (command, args, out.stderr)
    assert not (tmp_path / "r.json").exists()
