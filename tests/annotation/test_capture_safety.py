"""`capture import --out X` never deletes what it did not write (annotation/capture.py, check_out).

Each case snapshots X (and the photo folder) byte for byte before a refused import and compares after.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from annotation.capture import CaptureError, import_capture
from annotation.state import Annotation
from core_model.io import write_png
from core_model.scene import load_scene
from core_model.validate import validate_scene
from tests.annotation.test_depth_capture import write_photos
from tests.fixtures.scenes import SAMPLES

CLI = str(Path(sys.executable).parent / "neural-assembler")
ROOT = Path(__file__).resolve().parents[2]
SCENE = SAMPLES / "clevr" / "scene_000000"
N = load_scene(SCENE).num_views


def snapshot(folder: Path) -> dict[str, bytes]:
    """{relative path: bytes} of every file under ``folder`` (links as their target's name)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(folder))] = f"-> {p.readlink()}".encode()
        elif p.is_file():
            out[str(p.relative_to(folder))] = p.read_bytes()
    return out


@pytest.fixture
def src(tmp_path) -> Path:
    write_photos(SCENE, tmp_path / "photos")
    return tmp_path / "photos"


def _import(src: Path, out: Path, **kw):
    return import_capture(src, out, library="clevr", cameras=src / "cameras.json", **kw)


def _cli(src: Path, out: Path, *extra):
    return subprocess.run([CLI, "capture", "import", str(src), "--out", str(out), "--library", "clevr",
                           "--cameras", str(src / "cameras.json"), *extra], capture_output=True, text=True, timeout=120)


def _no_leftovers(parent: Path) -> None:
    assert not [p.name for p in parent.iterdir() if ".import." in p.name]


def test_a_foreign_folder_is_refused_and_kept_then_forced_beside_its_files(src, tmp_path):
    out = tmp_path / "X"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    (out / "sub").mkdir()
    (out / "sub" / "data.bin").write_bytes(b"\x00\x01")
    before = snapshot(out)
    r = _cli(src, out)
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "not empty and not a capture" in r.stderr and "--force" in r.stderr
    assert snapshot(out) == before
    r = _cli(src, out, "--force")
    assert r.returncode == 0, r.stderr
    after = snapshot(out)
    assert {k: after[k] for k in before} == before  # every foreign file kept, byte for byte
    assert validate_scene(out) == [] and load_scene(out).num_views == N and not (out / ".annotation.lock").exists()
    _no_leftovers(tmp_path)


@pytest.mark.parametrize("name", ["scene.json", "view_1.png", ".annotation_history"])
def test_forced_import_never_overwrites_a_foreign_file(src, tmp_path, name):
    out = tmp_path / "X"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    (out / name).write_text("theirs")
    before = snapshot(out)
    with pytest.raises(CaptureError, match="was not written by capture import; nothing was written"):
        _import(src, out, force=True)
    assert snapshot(out) == before
    _no_leftovers(tmp_path)


def test_an_annotated_capture_is_never_touched_even_with_force(src, tmp_path):
    out = tmp_path / "cap"
    _import(src, out)
    with Annotation.open(out) as ann:
        ann.add_brick("cube", "red")
        ann.remove_brick(0)  # no brick left, but the undo stack holds the work
    before = snapshot(out)
    for force in (False, True):
        with pytest.raises(CaptureError, match="annotation.*never replaces an annotated capture, even with --force"):
            _import(src, out, force=force)
        assert snapshot(out) == before
    r = _cli(src, out, "--force")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "even with --force" in r.stderr
    assert snapshot(out) == before
    (out / "annotation.json").write_text("{ torn")  # unreadable: it may hold an annotation
    with pytest.raises(CaptureError, match="cannot be read"):
        _import(src, out, force=True)
    _no_leftovers(tmp_path)


def test_a_capture_being_annotated_is_never_touched(src, tmp_path):
    """A second process holds the capture (as `annotate` does); un-annotated still, it is refused anyway."""
    out = tmp_path / "cap"
    _import(src, out)
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from annotation.state import Annotation
        ann = Annotation.open({str(out)!r})
        print("OPEN", flush=True)
        time.sleep(120)
    """)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "OPEN"
        before = snapshot(out)
        for force in (False, True):
            with pytest.raises(CaptureError, match=f"process {holder.pid} .*even with --force"):
                _import(src, out, force=force)
            assert snapshot(out) == before
    finally:
        holder.kill()
        holder.wait(timeout=30)
    rep = _import(src, out)  # the holder is gone: its lock is stale, the capture is un-annotated
    assert len(rep.views) == N and not (out / ".annotation.lock").exists()


def test_the_photo_folder_itself_is_refused_even_with_force(src, tmp_path):
    before = snapshot(src)
    for extra in ((), ("--force",)):
        r = _cli(src, src, *extra)
        assert r.returncode == 2 and "the photo folder itself" in r.stderr and "Traceback" not in r.stderr
        assert snapshot(src) == before
    (tmp_path / "file").write_text("x")
    with pytest.raises(CaptureError, match="is a file, not a folder"):
        _import(src, tmp_path / "file", force=True)
    assert (tmp_path / "file").read_text() == "x"


def test_reimport_replaces_only_an_unannotated_captures_own_files(src, tmp_path):
    out = tmp_path / "cap"
    _import(src, out)
    (out / "notes.txt").write_text("keep")  # the user's file inside the capture
    last = f"shot_{N - 1}.png"
    (src / last).unlink()  # the new import has one photo less: view_{N-1}.png must go, notes.txt stay
    rep = _import(src, out)
    assert rep.views == [f"shot_{k}.png" for k in range(N - 1)]
    assert (out / "notes.txt").read_text() == "keep" and not (out / f"view_{N - 1}.png").exists()
    assert validate_scene(out) == [] and load_scene(out).num_views == N - 1
    with Annotation.open(out) as ann:
        assert ann.bricks == [] and ann.revision == 1
    write_png(src / last, load_scene(SCENE).image(N - 1))
    (out / "notes.txt").unlink()
    _import(src, out)  # an un-annotated capture and nothing else: swapped whole
    assert sorted(p.name for p in out.iterdir()) == sorted([".annotation_history", "annotation.json", "scene.json",
                                                            *(f"view_{k}.png" for k in range(N))])
    assert sorted(p.name for p in (out / ".annotation_history").iterdir()) == ["annotation.000001.json"]
    _no_leftovers(tmp_path)


def test_an_empty_folder_or_a_new_one_takes_the_capture(src, tmp_path):
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "empty", tmp_path / "new" / "deeper"):
        assert len(_import(src, out).views) == N and validate_scene(out) == []
        assert not (out / ".annotation.lock").exists()
    _no_leftovers(tmp_path)
