"""Where the backbone's weights come from, and checkpoints from before the unused parameters went.

* ``--config paper`` without ``--backbone-weights`` is refused (one line naming the option, exit 2) unless
  ``--random-backbone``, which warns and records ``backbone_weights: null, random_backbone: true`` in meta.
* Tensors the model no longer creates (checkpoint.RETIRED_KEYS: CLIP's ``visual.proj``, the global head
  of a no-consensus small CNN) load from older files, and ``--resume`` keeps their optimizer state.

The paper preset runs narrowed (tests.core_model.test_ddp_train.narrow_paper_preset) to stay cheap.
"""

from __future__ import annotations

import json

import pytest
import torch
from torch import nn

from app.cli import main as cli_main
from core_model import config
from core_model.checkpoint import (CheckpointError, build_model, load_model, optimizer_state_for, read_checkpoint,
                                   save_checkpoint)
from core_model.config import preset
from core_model.data import SceneDataset, collate, library_tensors
from core_model.network import NeuralAssembler, backbone
from core_model.network.backbone import VisionTransformer
from core_model.network.criterion import build_criterion
from core_model.train import RANDOM_BACKBONE_WARNING, TrainConfig, TrainError, backbone_source, train
from core_model.train import main as train_main

from tests.core_model.test_ddp_train import narrow_paper_preset
from tests.fixtures.painted import make_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("backbone") / "ds", n_scenes=4)


@pytest.fixture
def narrow_paper(monkeypatch):
    monkeypatch.setattr(backbone, "VIT_B16", dict(backbone.VIT_B16))
    monkeypatch.setitem(config.PRESETS, "paper", config.PRESETS["paper"])
    narrow_paper_preset()


def _train_args(dataset, out, *extra):
    return ["train", "--data", str(dataset), "--config", "paper", "--epochs", "1", "--batch-size", "2",
            "--max-scenes", "2", "--max-val-scenes", "0", "--no-progress", "--out", str(out), *extra]


def test_paper_without_backbone_weights_is_refused(dataset, tmp_path, capsys):
    code = cli_main(_train_args(dataset, tmp_path / "run"))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "--backbone-weights" in err and "--random-backbone" in err
    assert not (tmp_path / "run").exists()  # refused before anything was written
    # what torchrun launches says the same in one line
    assert train_main(_train_args(dataset, tmp_path / "run2")[1:]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("core_model.train: error: --backbone-weights:") and len(err.splitlines()) == 1


def test_cli_help_names_the_lstm_head_for_what_it_is(capsys):
    with pytest.raises(SystemExit):
        cli_main(["train", "--help"])
    help_text = " ".join(capsys.readouterr().out.replace("│", " ").split())
    assert "lstm: BiLSTM edge head over query slots (not the paper's sequence LSTM" in help_text
    assert "--random-backbone" in help_text


def test_random_backbone_trains_warns_and_is_recorded(dataset, tmp_path, capsys, narrow_paper):
    out = tmp_path / "run"
    assert cli_main(_train_args(dataset, out, "--random-backbone")) == 0
    assert RANDOM_BACKBONE_WARNING in capsys.readouterr().err
    log = json.loads((out / "log.json").read_text())
    assert log["warnings"] == [RANDOM_BACKBONE_WARNING]
    for name in ("last.pt", "model.pt"):
        meta = read_checkpoint(out / name)["meta"]
        assert meta["backbone_weights"] is None and meta["random_backbone"] is True, name
    # resuming keeps the record (and the warning): the backbone is still the random start's
    log2 = train(TrainConfig(data=dataset, config="paper", resume=out / "last.pt", epochs=2, batch_size=2, max_scenes=2,
                             max_val_scenes=0, progress=False, out=out))
    assert log2["warnings"] == [RANDOM_BACKBONE_WARNING] and log2["meta"]["random_backbone"] is True


def test_backbone_weights_are_recorded(dataset, tmp_path, narrow_paper):
    vit = VisionTransformer(**backbone.VIT_B16)
    clip = {f"visual.{k}": v for k, v in vit.state_dict().items()}
    clip["visual.proj"] = torch.zeros(vit.ln_post.normalized_shape[0], 8)  # CLIP's projection: ignored
    torch.save(clip, tmp_path / "clip.pt")
    out = tmp_path / "run"
    log = train(TrainConfig(data=dataset, config="paper", backbone_weights=tmp_path / "clip.pt", epochs=1, batch_size=2,
                            max_scenes=2, max_val_scenes=0, progress=False, out=out))
    assert "warnings" not in log
    meta = read_checkpoint(out / "model.pt")["meta"]
    assert meta["backbone_weights"] == str(tmp_path / "clip.pt") and meta["random_backbone"] is False


def test_backbone_source_rules():
    paper, small = preset("paper"), preset("tiny")
    tc = TrainConfig(data="d", config="paper")
    with pytest.raises(TrainError, match="^--backbone-weights: .*--random-backbone"):
        backbone_source(tc, paper)
    assert backbone_source(TrainConfig(data="d", random_backbone=True), paper) == {"backbone_weights": None,
                                                                                 "random_backbone": True}
    with pytest.raises(TrainError, match="^--random-backbone: give it or --backbone-weights, not both"):
        backbone_source(TrainConfig(data="d", random_backbone=True, backbone_weights="w.pt"), paper)
    with pytest.raises(TrainError, match="^--random-backbone: applies to the vit-b16 backbone"):
        backbone_source(TrainConfig(data="d", random_backbone=True), small)
    assert backbone_source(tc, small) == {}
    prior = {"meta": {"backbone_weights": "clip.pt", "random_backbone": False}}
    assert backbone_source(tc, paper, prior, ["relation.out.0.weight"]) == prior["meta"]  # backbone copied
    with pytest.raises(TrainError, match="^--backbone-weights"):  # --init-from left the ViT fresh
        backbone_source(tc, paper, prior, ["backbone.vit.conv1.weight"])


def _old_layout_no_consensus(dataset, tmp_path):
    """A no-consensus tiny model as older code built it (with the unused global head), one AdamW step, saved."""
    torch.manual_seed(0)
    cfg = preset("tiny", use_consensus=False)
    ds = SceneDataset(dataset, cfg, split="all")
    cfg = cfg.replace(num_shapes=len(ds.library.shapes), num_textures=len(ds.library.textures))
    model = NeuralAssembler(cfg)
    model.backbone.global_proj = nn.Linear(4 * cfg.backbone_width, cfg.d_model)  # registered after proj, as before
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    batch = collate([ds[0], ds[1]], cfg.num_queries)
    pts, tex = library_tensors(ds.library, cfg)
    build_criterion(cfg)(model(batch["images"], points=pts, textures=tex), batch)["loss"].backward()
    opt.step()
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=0.8)
    path = save_checkpoint(tmp_path / "old.pt", model, cfg, optimizer=opt, scheduler=sched, epoch=1,
                           meta={"library": "clevr"})
    return model.eval(), opt, batch, (pts, tex), path


def test_old_no_consensus_checkpoint_loads_predicts_and_resumes(dataset, tmp_path):
    old, opt, batch, (pts, tex), path = _old_layout_no_consensus(dataset, tmp_path)
    obj = read_checkpoint(path)
    assert "backbone.global_proj.weight" in obj["state_dict"]
    lm = load_model(path)
    assert "backbone.global_proj.weight" not in lm.model.state_dict()
    with torch.no_grad():
        a, b = old(batch["images"], points=pts, textures=tex), lm.model(batch["images"], points=pts, textures=tex)
    for k in a:
        assert torch.equal(a[k], b[k]), k

    new = build_model(obj, path)
    fresh = torch.optim.AdamW(new.parameters(), lr=1e-3)
    fresh.load_state_dict(optimizer_state_for(new, obj))
    old_params = dict(old.named_parameters())
    for n, p in new.named_parameters():  # each parameter keeps its own Adam moments
        assert torch.equal(fresh.state[p]["exp_avg"], opt.state[old_params[n]]["exp_avg"]), n

    log = train(TrainConfig(data=dataset, config="tiny", resume=path, epochs=2, batch_size=2, max_scenes=2,
                            max_val_scenes=0, progress=False, out=tmp_path / "run"))
    assert log["status"] == "finished" and [e["epoch"] for e in log["epochs"]] == [2]


def test_only_retired_keys_are_dropped(tmp_path, narrow_paper):
    cfg = preset("paper")
    model = NeuralAssembler(cfg)
    state = dict(model.state_dict())
    state["backbone.vit.proj"] = torch.zeros(backbone.VIT_B16["width"], 8)  # what older paper checkpoints held
    p = save_checkpoint(tmp_path / "paper.pt", model, cfg, epoch=0, meta={"library": "clevr"})
    obj = read_checkpoint(p)
    obj["state_dict"] = state
    loaded = build_model(obj, p)
    assert loaded.state_dict().keys() == model.state_dict().keys()
    state["backbone.other.weight"] = torch.zeros(2)  # not a retired tensor: still refused
    with pytest.raises(CheckpointError, match=r"paper.pt: state_dict: .*unexpected backbone.other.weight"):
        build_model(obj, p)
