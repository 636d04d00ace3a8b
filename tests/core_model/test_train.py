"""Training: a tiny model overfits two scenes; checkpoints round-trip and resume; bad files fail clearly."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from app.cli import main as cli_main
from core_model.checkpoint import (CheckpointError, bundled_checkpoint_path, load_model, read_checkpoint,
                                   save_checkpoint)
from core_model.config import preset
from core_model.data import SceneDataset, collate, library_tensors
from core_model.network import NeuralAssembler
from core_model.network.criterion import build_criterion
from core_model.scene import load_scene
from core_model.train import TrainConfig, train

from tests.fixtures.painted import make_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("train") / "ds", n_scenes=4)


def test_tiny_model_overfits_two_scenes(dataset):
    torch.manual_seed(0)
    cfg = preset("tiny")
    ds = SceneDataset(dataset, cfg, split="all", max_scenes=2)
    batch = collate([ds[0], ds[1]], cfg.num_queries)
    pts, tex = library_tensors(ds.library, cfg)
    model = NeuralAssembler(cfg)
    crit = build_criterion(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    hist = []
    for _ in range(40):
        losses = crit(model(batch["images"], points=pts, textures=tex), batch)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        hist.append({k: float(v.detach()) for k, v in losses.items()})
    first, last = hist[0], np.mean([h["loss"] for h in hist[-3:]])
    assert last < 0.6 * first["loss"], (first["loss"], last)
    assert hist[-1]["count"] < first["count"] and hist[-1]["exist"] < first["exist"]


def test_checkpoint_round_trip_and_resume(dataset, tmp_path):
    out = tmp_path / "run"
    log = train(TrainConfig(data=dataset, config="tiny", epochs=1, batch_size=2, out=out, progress=False))
    assert log["status"] == "finished" and [e["epoch"] for e in log["epochs"]] == [1]
    assert "val" in log["epochs"][0] and "loss" in log["epochs"][0]["train"]
    on_disk = json.loads((out / "log.json").read_text())
    assert on_disk["epochs"][0]["train"]["loss"] == pytest.approx(log["epochs"][0]["train"]["loss"])
    ck = read_checkpoint(out / "last.pt")
    assert ck["epoch"] == 1 and ck["config"] == preset("tiny").replace(num_shapes=6, num_textures=16)
    assert "optimizer" in ck and "scheduler" in ck
    assert ck["meta"]["library"] == "clevr" and ck["meta"]["git_commit"]
    lm = load_model(out / "last.pt")
    assert not lm.model.training and lm.config.name == "tiny" and lm.library.name == "clevr" and lm.meta["epoch"] == 1
    raw = lm.run(load_scene(dataset / "scene_0000"))
    assert raw.keypoints.shape == (6, 4, 2)
    # weights-only float16 export is small and gives nearly the same outputs
    shipped = load_model(out / "model.pt")
    assert (out / "model.pt").stat().st_size < 0.6 * (out / "last.pt").stat().st_size
    assert np.allclose(shipped.run(load_scene(dataset / "scene_0000")).exist, raw.exist, atol=2e-2)

    log2 = train(TrainConfig(data=dataset, config="tiny", epochs=2, batch_size=2, out=out, resume=out / "last.pt",
                             progress=False))
    assert [e["epoch"] for e in log2["epochs"]] == [1, 2]
    ck2 = read_checkpoint(out / "last.pt")
    assert ck2["epoch"] == 2
    assert ck2["scheduler"]["last_epoch"] == 2  # lr decayed twice in all: 5e-4 * 0.8^2
    assert log2["epochs"][1]["lr"] == pytest.approx(5e-4 * 0.8)


def test_bad_checkpoints_fail_with_one_line_naming_the_file(tmp_path):
    with pytest.raises(CheckpointError, match="missing.pt: checkpoint file not found"):
        load_model(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="junk.pt: not a readable checkpoint"):
        load_model(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="other.pt: format: not a Neural Assembler checkpoint"):
        load_model(other)
    cfg = preset("tiny")
    model = NeuralAssembler(cfg)
    newer = save_checkpoint(tmp_path / "newer.pt", model, cfg, epoch=0, meta={"library": "clevr"})
    obj = torch.load(newer, weights_only=True)
    obj["model_config"]["warp_drive"] = True
    torch.save(obj, newer)
    with pytest.raises(CheckpointError, match=r"newer.pt: model_config: unknown config fields \['warp_drive'\]"):
        load_model(newer)
    # weights from the tiny model under a config that claims another width
    mism = save_checkpoint(tmp_path / "mism.pt", model, cfg.replace(d_model=64), epoch=0, meta={"library": "clevr"})
    with pytest.raises(CheckpointError, match="mism.pt: state_dict: weights do not fit the model config"):
        load_model(mism)
    nolib = save_checkpoint(tmp_path / "nolib.pt", model, cfg, epoch=0, meta={"library": "no_such_library"})
    with pytest.raises(CheckpointError, match="nolib.pt: meta.library"):
        load_model(nolib)
    for e in ("missing.pt", "junk.pt"):
        try:
            load_model(tmp_path / e)
        except CheckpointError as err:
            assert "\n" not in str(err)


def test_bundled_checkpoint_path():
    p = bundled_checkpoint_path()
    assert p.name == "clevr_small.pt" and p.parent.name == "checkpoints"
    if not p.exists():
        with pytest.raises(CheckpointError, match="clevr_small.pt: no bundled checkpoint"):
            load_model()


def test_cli_train_and_user_errors(dataset, tmp_path, capsys):
    code = cli_main(["train", "--data", str(dataset), "--config", "tiny", "--epochs", "1", "--batch-size", "4",
                     "--out", str(tmp_path / "cli"), "--no-progress", "--max-scenes", "2"])
    assert code == 0 and (tmp_path / "cli" / "last.pt").exists()
    assert "finished: 1 epoch(s)" in capsys.readouterr().out
    code = cli_main(["train", "--data", str(dataset), "--config", "huge", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "unknown config preset 'huge'" in err and "Traceback" not in err
    code = cli_main(["train", "--data", str(dataset), "--resume", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "y")])
    err = capsys.readouterr().err
    assert code == 2 and "nope.pt: checkpoint file not found" in err


def test_default_checkpoint_follows_the_data_library(tmp_path, monkeypatch, capsys):
    """evaluate/predict without --checkpoint pick the bundled model of the scenes' library."""
    import core_model.checkpoint as ckmod
    from core_model.checkpoint import load_model_for_data

    lego = ckmod.CHECKPOINTS_DIR.parent.parent / "sample_scenes" / "data" / "lego"
    monkeypatch.setattr(ckmod, "CHECKPOINTS_DIR", tmp_path)
    with pytest.raises(CheckpointError, match="lego_small.pt: no bundled checkpoint for library 'lego'"):
        load_model_for_data(None, lego)
    cfg = preset("tiny").replace(num_shapes=12, num_textures=8)
    save_checkpoint(tmp_path / "lego_small.pt", NeuralAssembler(cfg), cfg, epoch=0, meta={"library": "lego"})
    model = load_model_for_data(None, lego)
    assert model.library.name == "lego" and model.path == tmp_path / "lego_small.pt"
    assert cli_main(["evaluate", "--data", str(lego), "--no-progress"]) == 0
    assert "Ours, this run (lego, " in capsys.readouterr().out


def test_train_checks_its_device_as_predict_does(dataset, tmp_path, capsys, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    code = cli_main(["train", "--data", str(dataset), "--config", "tiny", "--epochs", "1", "--device", "cuda",
                     "--out", str(tmp_path / "gpu"), "--no-progress", "--max-scenes", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "no CUDA GPU is available" in err and "Traceback" not in err
    assert not (tmp_path / "gpu" / "last.pt").exists()
    code = cli_main(["train", "--data", str(dataset), "--config", "tiny", "--device", "tpu0",
                     "--out", str(tmp_path / "tpu"), "--no-progress"])
    assert code == 2 and "is not a torch device" in capsys.readouterr().err
