import json
import shutil

import pytest

from app.cli import main as cli
from core_model.dataset import load_dataset
from core_model.validate import validate_path
from sample_scenes.generate import generate_dataset, scene_name, splits_for

SMALL = dict(image_size=64, min_bricks=3, max_bricks=5)


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
            and p.name != "dataset.json"}


@pytest.mark.parametrize("kind", ["clevr", "lego"])
def test_same_bytes_whatever_the_worker_count(tmp_path, kind):
    generate_dataset(kind, 3, tmp_path / "w1", seed=5, workers=1, progress=False, **SMALL)
    generate_dataset(kind, 3, tmp_path / "w2", seed=5, workers=2, progress=False, **SMALL)
    a, b = _files(tmp_path / "w1"), _files(tmp_path / "w2")
    assert a.keys() == b.keys() and len(a) == 3 * 9
    assert a == b
    other = generate_dataset(kind, 1, tmp_path / "s6", seed=6, workers=1, progress=False, **SMALL)
    assert (other.out / "scene_000000/scene.json").read_bytes() != a["scene_000000/scene.json"]


def test_resume_and_shards(tmp_path):
    full = tmp_path / "full"
    generate_dataset("lego", 4, full, seed=2, progress=False, **SMALL)
    # shards fill the same folder in two runs; together they equal one run
    sharded = tmp_path / "sharded"
    r0 = generate_dataset("lego", 4, sharded, seed=2, shard="0/2", progress=False, **SMALL)
    assert sorted(r0.generated) == [0, 2]
    assert sorted(p.name for p in sharded.iterdir() if p.is_dir()) == [scene_name(0), scene_name(2)]
    r1 = generate_dataset("lego", 4, sharded, seed=2, shard="1/2", progress=False, **SMALL)
    assert sorted(r1.generated) == [1, 3]
    assert _files(full) == _files(sharded)
    assert load_dataset(sharded).counts["scenes"] == 4
    # resume: complete scenes are skipped, a missing one is regenerated identically
    before = (full / scene_name(1) / "scene.json").read_bytes()
    shutil.rmtree(full / scene_name(1))
    r = generate_dataset("lego", 4, full, seed=2, progress=False, **SMALL)
    assert r.generated == [1] and sorted(r.skipped) == [0, 2, 3]
    assert (full / scene_name(1) / "scene.json").read_bytes() == before
    assert not [p for p in full.iterdir() if p.name.startswith(".")]  # no temporary folders left
    # resuming with other settings is refused
    with pytest.raises(ValueError, match="generator.seed"):
        generate_dataset("lego", 4, full, seed=3, progress=False, **SMALL)


def test_splits_are_deterministic_and_disjoint(tmp_path):
    s = splits_for(100, 7)
    assert s == splits_for(100, 7) and s != splits_for(100, 8)
    allx = s["train"] + s["val"] + s["test"]
    assert sorted(allx) == list(range(100)) and len(s["val"]) == 4 and len(s["test"]) == 16


def test_cli_generate_and_stats_end_to_end(tmp_path, capsys):
    out = tmp_path / "ds"
    assert cli(["generate", "--kind", "clevr", "--count", "3", "--out", str(out), "--seed", "1", "--workers", "2",
                "--image-size", "96", "--views", "2", "--min-bricks", "3", "--max-bricks", "4"]) == 0
    assert validate_path(out) == []
    ds = load_dataset(out)
    assert len(ds) == 3 and ds.generator["parameters"]["views"] == 2
    scene = ds.load(ds.scene_names[0])
    assert scene.num_views == 2 and scene.cameras[0].width == 96 and 3 <= len(scene.bricks) <= 4
    assert json.loads((out / "dataset.json").read_text())["generator"]["kind"] == "clevr"
    capsys.readouterr()
    assert cli(["stats", str(out)]) == 0
    text = capsys.readouterr().out
    assert "bricks per scene" in text and "7.51" in text and "graph depth" in text and "shapes:" in text


@pytest.mark.parametrize("args,needle", [
    (["--shard", "3/2"], "--shard"), (["--views", "9"], "views"), (["--min-bricks", "6", "--max-bricks", "4"], "min_bricks"),
])
def test_cli_bad_arguments_are_one_line(tmp_path, capsys, args, needle):
    assert cli(["generate", "--kind", "lego", "--count", "1", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


# A LEGO model of at most 2 plates on a 4 x 4 stud area holds few bricks: most scenes fall short of 12.
CRAMPED = dict(image_size=32, views=1, min_bricks=12, max_bricks=12, extent=2, max_level=2)


def test_scenes_short_of_min_bricks_are_counted_and_reported(tmp_path):
    out = tmp_path / "ds"
    res = generate_dataset("lego", 4, out, seed=0, progress=False, **CRAMPED)
    counts = {scene_name(i): len(json.loads((out / scene_name(i) / "scene.json").read_text())["bricks"])
              for i in range(4)}
    short = {n: c for n, c in counts.items() if c < 12}
    assert short and res.short == short
    gen = json.loads((out / "dataset.json").read_text())["generator"]
    assert gen["short_of_min_bricks"] == len(short) and gen["fewest_bricks"] == min(counts.values())
    line = res.short_warning()
    assert line.startswith(f"warning: {len(short)} of 4 scene(s) have fewer bricks than --min-bricks 12")
    assert f"fewest {min(counts.values())}" in line and "\n" not in line
    # resumed (nothing to generate), the earlier scenes are still counted, from their scene.json
    shutil.rmtree(out / scene_name(3))
    again = generate_dataset("lego", 4, out, seed=0, progress=False, **CRAMPED)
    assert again.generated == [3] and again.short == short
    assert json.loads((out / "dataset.json").read_text())["generator"]["short_of_min_bricks"] == len(short)
    # scenes that reach the minimum: no warning, a zero count
    ok = generate_dataset("lego", 2, tmp_path / "ok", seed=0, progress=False, **{**CRAMPED, "min_bricks": 1})
    assert ok.short == {} and ok.short_warning() == ""
    assert json.loads((tmp_path / "ok" / "dataset.json").read_text())["generator"]["short_of_min_bricks"] == 0


def test_cli_generate_prints_one_line_for_short_scenes(tmp_path, capsys, monkeypatch):
    import functools

    import sample_scenes.generate as gen_mod

    monkeypatch.setattr(gen_mod, "LegoParams", functools.partial(gen_mod.LegoParams, extent=2, max_level=2))
    assert cli(["generate", "--kind", "lego", "--count", "3", "--out", str(tmp_path / "ds"), "--image-size", "32",
                "--views", "1", "--min-bricks", "12", "--max-bricks", "12"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("warning:")]
    assert len(lines) == 1 and "have fewer bricks than --min-bricks 12" in lines[0]


def test_only_held_out_splits_are_generated_identically(tmp_path):
    full = tmp_path / "full"
    generate_dataset("lego", 25, full, seed=4, progress=False, **SMALL)
    part = tmp_path / "part"
    r = generate_dataset("lego", 25, part, seed=4, splits="val,test", progress=False, **SMALL)
    want = splits_for(25, 4)
    assert sorted(r.generated) == sorted(want["val"] + want["test"])
    names = {scene_name(i) for i in r.generated}
    assert {k: v for k, v in _files(full).items() if k.split("/")[0] in names} == _files(part)
    ds = load_dataset(part)
    assert ds.split("test") == [scene_name(i) for i in want["test"]] and ds.split("train") == []
    with pytest.raises(ValueError, match="--splits"):
        generate_dataset("lego", 25, tmp_path / "bad", seed=4, splits="tset", progress=False, **SMALL)
