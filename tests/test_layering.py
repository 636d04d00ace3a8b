"""core_model must import without any viewer stack: a training cluster imports it alone."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

FORBIDDEN = ("viser", "rerun", "pybullet", "open3d", "cv2", "plotly")
REPO = Path(__file__).resolve().parents[1]


def test_core_model_imports_no_viewer_stack() -> None:
    modules = sorted(
        "core_model." + ".".join(p.relative_to(REPO / "core_model").with_suffix("").parts)
        for p in (REPO / "core_model").rglob("*.py")
        if p.name != "__init__.py" and "libraries" not in p.parts
    )
    code = (
        "import sys, importlib\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        f"bad = [m for m in {FORBIDDEN!r} if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"core_model imported {out.stdout.strip()}"


def test_app_commands_are_thin() -> None:
    """No command module grows into logic: they parse arguments and call the packages."""
    for f in REPO.joinpath("app", "commands").glob("*.py"):
        lines = [ln for ln in f.read_text().splitlines() if ln.strip() and not ln.strip().startswith("#")]
        assert len(lines) < 120, f"{f.name} has {len(lines)} lines: move the logic into a package"
