"""The floors of the house (docs/architecture.md), checked from the code itself.

* ``core_model`` outside ``core_model/sim`` imports no simulator and no viewer stack: a training cluster
  imports ``core_model.network`` (and every other module of it) alone.
* ``core_model/sim`` is the one place that imports pybullet, and it imports no viewer stack either.
* The app's command modules stay thin, and no product file grows past about 450 lines.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

VIEWER_STACK = ("viser", "rerun", "open3d", "plotly")
SIMULATOR = ("pybullet", "pybullet_data", "pybullet_utils")
REPO = Path(__file__).resolve().parents[1]
PRODUCT = ("app", "core_model", "viewers", "annotation", "sample_scenes", "examples")
MAX_LINES = 460


def _modules(folder: Path, skip: tuple[str, ...] = ()) -> list[str]:
    return sorted(
        ".".join(p.relative_to(REPO).with_suffix("").parts)
        for p in folder.rglob("*.py")
        if p.name != "__init__.py" and "libraries" not in p.parts and not any(s in p.parts for s in skip)
    )


def _loaded_after_import(modules: list[str]) -> set[str]:
    """Top-level packages present in ``sys.modules`` after importing ``modules`` in a fresh interpreter."""
    code = (
        "import sys, importlib\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "print(','.join(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.strip().split(","))


def _imported_names(path: Path) -> set[str]:
    """Top-level names of every import statement in a file (module level and inside functions)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_core_model_outside_sim_imports_no_simulator_or_viewer_stack() -> None:
    modules = _modules(REPO / "core_model", skip=("sim",))
    assert "core_model.network.assembler" in modules
    bad = _loaded_after_import(modules) & {*VIEWER_STACK, *SIMULATOR, "cv2"}
    assert not bad, f"core_model (outside sim/) imported {sorted(bad)}"


def test_sim_imports_no_viewer_stack() -> None:
    modules = _modules(REPO / "core_model" / "sim")
    assert "core_model.sim.world" in modules and "core_model.sim.player" in modules
    bad = _loaded_after_import(modules) & set(VIEWER_STACK)
    assert not bad, f"core_model.sim imported {sorted(bad)}"


def test_only_sim_imports_pybullet() -> None:
    """Not even a function-level import: the simulated world has one home."""
    sim = REPO / "core_model" / "sim"
    offenders = [
        str(p.relative_to(REPO))
        for top in PRODUCT if (REPO / top).is_dir()
        for p in (REPO / top).rglob("*.py")
        if sim not in p.parents and _imported_names(p) & set(SIMULATOR)
    ]
    assert not offenders, f"pybullet imported outside core_model/sim: {offenders}"


def test_app_commands_are_thin() -> None:
    """No command module grows into logic: they parse arguments and call the packages."""
    for f in REPO.joinpath("app", "commands").glob("*.py"):
        lines = [ln for ln in f.read_text().splitlines() if ln.strip() and not ln.strip().startswith("#")]
        assert len(lines) < 120, f"{f.name} has {len(lines)} lines: move the logic into a package"


def test_product_files_stay_readable() -> None:
    """No product module over about 450 lines: a newcomer reads a room in one sitting."""
    long = {
        str(p.relative_to(REPO)): n
        for top in PRODUCT if (REPO / top).is_dir()
        for p in (REPO / top).rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not long, f"split these files: {long}"
