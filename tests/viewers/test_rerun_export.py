"""viewers.rerun_export: the .rrd holds cameras, images, masks, keypoints, rays, bricks, the DAG, steps."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from viewers.loading import open_path
from viewers.rerun_export import export_rerun

RERUN = Path(sys.executable).with_name("rerun")


def test_export_writes_a_verified_recording(dataset, tmp_path):
    out, skipped = export_rerun(open_path(dataset, run_model=False), tmp_path / "out.rrd")
    assert out.exists() and out.stat().st_size > 10_000
    assert [e.name for e in skipped] == ["scene_broken"]
    if RERUN.exists():
        r = subprocess.run([str(RERUN), "rrd", "verify", str(out)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr[-2000:]
        p = subprocess.run([str(RERUN), "rrd", "print", str(out)], capture_output=True, text=True, timeout=60)
        text = p.stdout + p.stderr
        for needle in ("scene_000/world/view_0", "Pinhole", "Transform3D", "SegmentationImage", "EncodedImage",
                       "Points2D", "LineStrips3D", "Mesh3D", "Boxes3D", "GraphNodes", "GraphEdges", "step"):
            assert needle in text, needle


def test_cli_export_rerun(dataset, tmp_path, capsys):
    from app.cli import main

    assert main(["export-rerun", str(dataset / "scene_000"), "-o", str(tmp_path / "a.rrd")]) == 0
    assert (tmp_path / "a.rrd").exists()
    assert main(["view", str(tmp_path / "nowhere")]) == 2
    assert "nowhere: not found" in capsys.readouterr().err
