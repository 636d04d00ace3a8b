"""Broken checkpoints: a 0-byte file, wrong top-level types, and a fuzz of the model config (each field of
the bundled checkpoint's config replaced with a value of the wrong type, size or sign, saved with
torch.save). Every command that reads a checkpoint ends with one line and exit code 2, and nothing is
allocated for an absurd config (``image_size: 10**6`` would ask for terabytes)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from app.cli import main
from core_model.checkpoint import CheckpointError, bundled_checkpoint_path, read_checkpoint
from core_model.config import FIELD_BOUNDS, ModelConfig

SAMPLE = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr" / "scene_000000"


@pytest.fixture(scope="module")
def full() -> dict:
    return torch.load(bundled_checkpoint_path("clevr"), map_location="cpu", weights_only=True)


@pytest.fixture(scope="module")
def bundled(full) -> dict:
    """The bundled checkpoint without its weights: every case below is refused before the weights are
    used, and a small file keeps the ~200 torch.save calls fast."""
    return dict(full, state_dict={})


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("ckpt") / "scene"
    shutil.copytree(SAMPLE, folder)
    for f in folder.glob("pred*"):
        f.unlink()
    return folder


@pytest.fixture(autouse=True)
def never_serve(monkeypatch):
    """`view` must refuse before it serves: a test that reaches the serve loop fails instead of hanging."""
    from viewers.inspector import Inspector

    def serve(self):
        raise AssertionError("view served with a bad checkpoint")

    monkeypatch.setattr(Inspector, "serve_forever", serve)


def _commands(ckpt: Path, scene: Path, tmp: Path) -> list[list[str]]:
    return [
        ["predict", str(scene), "--checkpoint", str(ckpt), "--no-progress"],
        ["evaluate", "--data", str(scene), "--checkpoint", str(ckpt), "--no-progress"],
        ["view", str(scene), "--checkpoint", str(ckpt)],
        ["export-rerun", str(scene), "--checkpoint", str(ckpt), "-o", str(tmp / "a.rrd")],
        ["train", "--data", str(scene), "--resume", str(ckpt), "--out", str(tmp / "run")],
        ["train", "--data", str(scene), "--init-from", str(ckpt), "--out", str(tmp / "run")],
    ]


def _one_line(capsys, argv: list[str], needle: str) -> None:
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, f"{argv[0]}: exit {code}: {err[-800:]}"
    assert needle in lines[0], lines[0]


def test_zero_byte_checkpoint_is_one_line_in_every_command(scene, tmp_path, capsys):
    ckpt = tmp_path / "empty.pt"
    ckpt.write_bytes(b"")
    for argv in _commands(ckpt, scene, tmp_path):
        _one_line(capsys, argv, f"{ckpt}: not a readable checkpoint")
    assert not (scene / "prediction.json").exists() and not (tmp_path / "a.rrd").exists()


@pytest.mark.parametrize("data", [b"x", b"PK\x03\x04" + b"\0" * 40, b"\x80\x02}q\x00."])
def test_garbage_checkpoint_is_one_line(tmp_path, data):
    ckpt = tmp_path / "bad.pt"
    ckpt.write_bytes(data)
    with pytest.raises(CheckpointError, match="not a readable checkpoint|format"):
        read_checkpoint(ckpt)


TOP_LEVEL = [
    ("meta", 5, "meta: expected a dict"), ("meta", [1], "meta: expected a dict"),
    ("meta", {"library": 5}, "meta.library"), ("model_config", "abc", "model_config"),
    ("model_config", [1, 2], "model_config"), ("state_dict", 5, "state_dict"),
    ("state_dict", {"w": 5}, "state_dict"), ("epoch", "abc", "epoch"), ("epoch", -1, "epoch"),
    ("epoch", 1.5, "epoch"), ("optimizer", 5, "optimizer"), ("version", 99, "version"),
]


@pytest.mark.parametrize("key,value,needle", TOP_LEVEL, ids=[f"{k}={v!r}" for k, v, _ in TOP_LEVEL])
def test_wrong_top_level_types(bundled, scene, tmp_path, capsys, key, value, needle):
    obj = dict(bundled, **{key: value})
    ckpt = tmp_path / "c.pt"
    torch.save(obj, ckpt)
    with pytest.raises(CheckpointError, match=needle):
        read_checkpoint(ckpt)
    _one_line(capsys, ["predict", str(scene), "--checkpoint", str(ckpt), "--no-progress"], f"{ckpt}: ")


def _config_cases() -> list[tuple[str, object]]:
    cases = []
    for name, kind in ((f, t) for f, t in ModelConfig.__annotations__.items()):
        if kind == "bool":
            values = ["abc", 2, None, [True]]
        elif kind == "str":
            values = [5, None, [], "x" * 100] + (["abc"] if name != "name" else [])
        else:
            values = ["abc", None, [1], True, -1, float("nan"), float("inf"), 10**7]
            if name in FIELD_BOUNDS and FIELD_BOUNDS[name][1] < 10**6:
                values.append(10**6)  # image_size: 10**6 would allocate about 12 TB
        cases += [(name, v) for v in values]
    return cases + [("no_such_field", 1)]


CONFIG_CASES = _config_cases()


@pytest.mark.parametrize("name,value", CONFIG_CASES, ids=[f"{n}={v!r:.20}" for n, v in CONFIG_CASES])
def test_config_fuzz_is_one_line(bundled, scene, tmp_path, capsys, name, value):
    cfg = dict(bundled["model_config"], **{name: value})
    ckpt = tmp_path / "c.pt"
    torch.save(dict(bundled, model_config=cfg), ckpt)
    with pytest.raises(CheckpointError) as e:
        read_checkpoint(ckpt)
    assert str(e.value).startswith(f"{ckpt}: model_config: ") and name in str(e.value), str(e.value)
    for argv in (["predict", str(scene), "--checkpoint", str(ckpt), "--no-progress"],
                 ["evaluate", "--data", str(scene), "--checkpoint", str(ckpt), "--no-progress"]):
        _one_line(capsys, argv, str(e.value))


def test_config_that_fits_no_weights_is_one_line(full, scene, tmp_path, capsys):
    """A valid config of another size: the weights do not fit; named, not a traceback from load_state_dict."""
    ckpt = tmp_path / "c.pt"
    torch.save(dict(full, model_config=dict(full["model_config"], d_model=32, nheads=4)), ckpt)
    _one_line(capsys, ["predict", str(scene), "--checkpoint", str(ckpt), "--no-progress"],
              "state_dict: weights do not fit the model config")


def test_a_folder_or_device_is_refused_before_torch_opens_it(scene, tmp_path, capsys):
    for ckpt, needle in ((tmp_path, "is a folder"), (Path("/dev/zero"), "is a device")):
        with pytest.raises(CheckpointError, match=f"{ckpt}: checkpoint {needle}"):
            read_checkpoint(ckpt)
        _one_line(capsys, ["evaluate", "--data", str(scene), "--checkpoint", str(ckpt), "--no-progress"], str(ckpt))
