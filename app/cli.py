"""The ``neural-assembler`` (alias ``nasm``) command line.

Thin by design: each subcommand is a module in ``app/commands/`` that defines

    HELP = "one line for the command list"
    @dataclass class Config: ...          # its arguments; tyro turns it into the CLI
    def run(cfg: Config) -> int | None: ...

and calls into the packages below. Modules are discovered by file name
(``export_rerun.py`` -> ``export-rerun``) and imported only when their command runs,
so ``neural-assembler --help`` stays fast.

Threads: before a command module is imported (so before torch loads) ``core_model.threads`` sets
``OMP_WAIT_POLICY=PASSIVE`` unless the user set it; a command whose Config has a ``threads`` field (those
that run the model) then gets ``use_threads(cfg.threads)``: ``--threads N``, default 1 (or OMP_NUM_THREADS).
"""

from __future__ import annotations

import ast
import importlib
import os
import sys
from pathlib import Path

from core_model.errors import InputError  # light: no numpy, no torch

COMMANDS_DIR = Path(__file__).resolve().parent / "commands"


class UserError(InputError):
    """A mistake in the user's input: printed as one line, exit code 2 (or ``code``).

    Subclasses InputError so it is caught the same way when this module runs as ``python -m app.cli``
    (then ``__main__.UserError`` and ``app.cli.UserError`` are two classes).
    """

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


def fail_on_scene_errors(report: dict, out: Path, what: str) -> None:
    """UserError naming how many scenes of a written report could not be ``what`` (e.g. "played") and the
    first one's error; nothing when every scene ran."""
    s = report["summary"]
    if s["errors"]:
        first = next(r for r in report["scenes"] if "error" in r)
        raise UserError(f"{s['errors']} of {s['scenes']} scene(s) could not be {what} (first: {first['error']}); "
                        f"see {out}")


def check_report_paths(path: Path, out: Path, gif: Path | None) -> None:
    """The arguments of a command that reads scenes at ``path`` and writes a report file ``out`` (and GIFs
    into the folder ``gif``): UserError, one line, for a missing path, a folder as ``out``, a file as ``gif``."""
    if not path.exists():
        raise UserError(f"{path}: not found")
    if out.is_dir():
        raise UserError(f"{out}: --out: is a folder; give the report.json file to write")
    if gif is not None and gif.exists() and not gif.is_dir():
        raise UserError(f"{gif}: --gif: is a file; give the folder to write the GIFs into")


def _commands() -> dict[str, tuple[str, str]]:
    """{command name: (module name, one-line help)} read from the module files without importing them."""
    out = {}
    for f in sorted(COMMANDS_DIR.glob("*.py")):
        if f.name.startswith("_"):
            continue
        help_text = ""
        try:
            tree = ast.parse(f.read_text())
            for node in tree.body:
                if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "HELP" for t in node.targets):
                    help_text = ast.literal_eval(node.value)
        except (SyntaxError, ValueError):
            pass
        out[f.stem.replace("_", "-")] = (f.stem, help_text)
    return out


def _usage(prog: str, commands: dict[str, tuple[str, str]]) -> str:
    width = max((len(n) for n in commands), default=0)
    lines = [f"usage: {prog} COMMAND [--help] [ARGS...]", "", "Neural Assembler Studio: multi-view brick assembly "
             "prediction, inspection, playback and annotation.", "", "commands:"]
    lines += [f"  {name.ljust(width)}  {h}" for name, (_, h) in commands.items()]
    lines += ["", f"Run '{prog} COMMAND --help' for the arguments of one command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit code. A closed stdout (``nasm stats DATA | head -1``) ends quietly.

    The Python docs' recipe for SIGPIPE: on ``BrokenPipeError`` (raised by a print, or by the final
    flush of buffered output), point stdout at /dev/null so the interpreter's own flush at exit cannot
    fail again, and return 1 with no traceback.
    """
    try:
        try:
            return _dispatch(argv)
        finally:
            sys.stdout.flush()  # buffered output meets a closed pipe here, inside the handler
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


def _dispatch(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "neural-assembler"
    if prog not in ("neural-assembler", "nasm"):
        prog = "neural-assembler"
    commands = _commands()
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage(prog, commands))
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in commands:
        print(f"{prog}: unknown command {name!r}\n\n{_usage(prog, commands)}", file=sys.stderr)
        return 2
    from core_model import threads  # light: no torch; before any command module can import torch

    threads.prepare_environment()
    module = importlib.import_module(f"app.commands.{commands[name][0]}")
    try:
        if hasattr(module, "main"):  # a command with sub-commands of its own (e.g. bench, capture)
            code = module.main(rest, prog=f"{prog} {name}")
        else:
            import tyro

            cfg = tyro.cli(module.Config, args=rest, prog=f"{prog} {name}", description=module.HELP)
            if hasattr(cfg, "threads"):  # the commands that run the model: --threads N, default 1
                threads.use_threads(cfg.threads)
            code = module.run(cfg)
    except InputError as e:
        print(f"{prog} {name}: error: {e}", file=sys.stderr)
        return getattr(e, "code", 2)
    except KeyboardInterrupt:
        print(f"{prog} {name}: interrupted", file=sys.stderr)
        return 130
    except FileNotFoundError as e:
        print(f"{prog} {name}: error: {e}", file=sys.stderr)
        return 2
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
