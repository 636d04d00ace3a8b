"""Photometric perturbations (core_model.photometric) and the ``perturb`` command."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from PIL import Image

from app.cli import main
from core_model.io import read_image
from core_model.photometric import (PerturbError, Perturbation, background_model, invariant_features, perturb_folder,
                                    perturb_image, sample_perturbation)
from core_model.scene import load_scene
from tests.fixtures.scenes import SAMPLES

GREY = np.full((32, 48, 3), 128, np.uint8)


def _rng():
    return np.random.default_rng(5)


def test_identity_and_seeded_determinism():
    img = read_image(SAMPLES / "clevr" / "scene_000000" / "view_0.png")
    assert np.array_equal(perturb_image(img, Perturbation(), _rng()), img)
    assert sample_perturbation(_rng(), strength=0) == Perturbation()
    a = sample_perturbation(np.random.default_rng(1))
    assert a == sample_perturbation(np.random.default_rng(1)) != sample_perturbation(np.random.default_rng(2))
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    assert np.array_equal(perturb_image(img, a, r1), perturb_image(img, a, r2))


def test_sampled_ranges_scale_with_strength():
    rng = np.random.default_rng(0)
    draws = [sample_perturbation(rng) for _ in range(300)]
    assert all(1 / 1.25 <= d.gamma <= 1.25 and 1 / 1.25 <= d.gain <= 1.25 for d in draws)
    assert all(1 / 1.08 <= w <= 1.08 for d in draws for w in d.white_balance)
    assert all(0 <= d.noise <= 0.02 and 0 <= d.blur <= 1 and 50 <= d.jpeg <= 90 for d in draws)
    weak = [sample_perturbation(rng, 0.25) for _ in range(300)]
    assert max(abs(math.log(d.gamma)) for d in weak) <= math.log(1.25) * 0.25 + 1e-12
    assert max(d.noise for d in weak) <= 0.005 and min(d.jpeg for d in weak) >= 88
    with pytest.raises(PerturbError, match="strength"):
        sample_perturbation(rng, -1)
    with pytest.raises(PerturbError, match="strength"):
        sample_perturbation(rng, float("nan"))


def test_each_perturbation_does_what_it_says():
    rng = _rng()
    assert perturb_image(GREY, Perturbation(gamma=2.0), rng)[0, 0, 0] == round(255 * (128 / 255) ** 2)
    assert perturb_image(GREY, Perturbation(gain=1.5), rng)[0, 0, 0] == 192
    assert perturb_image(GREY, Perturbation(gain=3.0), rng)[0, 0, 0] == 255  # clipped
    wb = perturb_image(GREY, Perturbation(white_balance=(1.2, 1.0, 0.5)), rng)[0, 0]
    assert tuple(wb) == (154, 128, 64)
    noisy = perturb_image(GREY, Perturbation(noise=0.02), rng).astype(float)
    assert abs(noisy.std() / 255 - 0.02) < 0.002 and abs(noisy.mean() - 128) < 0.5
    checker = np.kron((np.indices((8, 8)).sum(0) % 2) * 255, np.ones((4, 4))).astype(np.uint8)[..., None].repeat(3, 2)
    soft = perturb_image(checker, Perturbation(blur=1.5), rng).astype(float)
    assert soft.std() < 0.8 * checker.std() and abs(soft.mean() - checker.mean()) < 2
    assert np.array_equal(perturb_image(checker, Perturbation(blur=0.0), rng), checker)
    photo = read_image(SAMPLES / "clevr" / "scene_000000" / "view_0.png")
    errs = []
    for q in (95, 60, 15):
        out = perturb_image(photo, Perturbation(jpeg=q), rng)
        buf = io.BytesIO()
        Image.fromarray(photo).save(buf, format="JPEG", quality=q)
        assert np.array_equal(out, np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB")))
        errs.append(np.abs(out.astype(float) - photo).mean())
    assert 0 < errs[0] < errs[1] < errs[2]
    with pytest.raises(ValueError, match="image"):
        perturb_image(GREY[..., 0], Perturbation(), rng)


def test_perturb_folder_changes_only_the_photos(tmp_path):
    src = SAMPLES / "lego"
    out = tmp_path / "out"
    record = perturb_folder(src, out, seed=4)
    again = perturb_folder(src, tmp_path / "again", seed=4)
    other = perturb_folder(src, tmp_path / "other", seed=5)
    assert record == again != other
    files = sorted(p.relative_to(src) for p in src.rglob("*") if p.is_file())
    photos = set(record["photos"])
    assert photos == {f.as_posix() for f in files if f.name.startswith("view_")} and photos
    for f in files:
        a, b = (src / f).read_bytes(), (out / f).read_bytes()
        if f.as_posix() in photos:
            assert a != b and (tmp_path / "again" / f).read_bytes() == b
            assert read_image(out / f).shape == read_image(src / f).shape
        else:
            assert a == b, f
    assert json.loads((out / "perturbation.json").read_text()) == record
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary folder left
    scene = load_scene(out / "scene_000000")
    assert len(scene.bricks) == len(load_scene(src / "scene_000000").bricks)
    # one scene: its photos get what they get inside the dataset (a photo depends on seed and path only)
    single = perturb_folder(src / "scene_000001", tmp_path / "single", seed=4)
    assert (tmp_path / "single" / "view_0.png").read_bytes() != (src / "scene_000001" / "view_0.png").read_bytes()
    assert single["photos"].keys() == {"view_0.png", "view_1.png", "view_2.png", "view_3.png"}
    empty = tmp_path / "empty"
    empty.mkdir()
    perturb_folder(src / "scene_000001", empty, seed=0, strength=0)
    assert np.array_equal(read_image(empty / "view_2.png"), read_image(src / "scene_000001" / "view_2.png"))


def test_cli_one_line_errors(tmp_path, capsys):
    src = SAMPLES / "clevr" / "scene_000000"
    assert main(["perturb", str(src), "--out", str(tmp_path / "a"), "--seed", "2"]) == 0
    assert "4 photos perturbed" in capsys.readouterr().out
    (tmp_path / "file").write_text("x")
    bad_scene = tmp_path / "bad"
    bad_scene.mkdir()
    (bad_scene / "scene.json").write_text(json.dumps({"cameras": [{"image": "../x.png"}]}))
    cases = [
        ([str(src), "--out", str(tmp_path / "a")], "not empty"),
        ([str(src), "--out", str(tmp_path / "file")], "is a file"),
        ([str(tmp_path / "nope"), "--out", str(tmp_path / "b")], "not found"),
        ([str(tmp_path / "a" / "view_0.png"), "--out", str(tmp_path / "b")], "not a folder"),
        ([str(tmp_path), "--out", str(tmp_path / "inside")], "inside the source folder"),
        ([str(tmp_path / "a"), "--out", str(tmp_path / "c"), "--strength", "-2"], "strength"),
        ([str(bad_scene), "--out", str(tmp_path / "d")], "cameras[0].image"),
        ([str(SAMPLES / "clevr" / "scene_000000" / ".."), "--out", str(tmp_path / "e"), "--seed", "1"], None),
    ]
    empty = tmp_path / "nothing"
    empty.mkdir()
    cases.append(([str(empty), "--out", str(tmp_path / "f")], "holds no scene"))
    for args, what in cases:
        code = main(["perturb", *args])
        err = capsys.readouterr().err
        if what is None:
            assert code == 0
            continue
        assert code == 2 and what in err and len(err.strip().splitlines()) == 1, (args, err)
    assert not (tmp_path / "b").exists() and not (tmp_path / "d").exists()


def test_invariants_survive_gain_white_balance_and_gamma():
    """Features relative to the photo's own background: gain and white balance cancel, gamma scales them."""
    photo = read_image(SAMPLES / "clevr" / "scene_000002" / "view_1.png")

    def feats(img):
        log_rgb = np.log(np.maximum(img.astype(np.float64) / 255.0, 1 / 255))
        model, bg = background_model(log_rgb, np.ones(img.shape[:2], bool))
        return invariant_features(log_rgb - model), bg

    f0, bg0 = feats(photo)
    assert bg0.mean() > 0.5 and np.abs(f0[bg0]).max() < 0.1  # the ground is most of the view, flat
    bright = ((photo.astype(float) / 255).max(axis=2) > 0.08) & ~bg0  # bricks away from the 1/255 floor
    f1, _ = feats(perturb_image(photo, Perturbation(gain=0.8, white_balance=(1.05, 0.95, 1.0)), _rng()))
    assert np.median(np.abs(f1 - f0)[bright]) < 0.02
    f2, _ = feats(perturb_image(photo, Perturbation(gamma=1.2), _rng()))
    ratio = np.linalg.norm(f2[bright], axis=1) / np.maximum(np.linalg.norm(f0[bright], axis=1), 1e-6)
    assert abs(np.median(ratio[np.linalg.norm(f0[bright], axis=1) > 0.3]) - 1.2) < 0.05
