"""The render-and-compare score (core_model.sim.synthesis.score) on the bundled samples, clean and perturbed.

Each wrong hypothesis of a case SEARCH must fix scores worse than the true configuration: a texture of the
same colour but the other pattern, another colour, yaw off by 30 degrees, shifted 0.3 along x or y,
floating 0.5 above its place, removed, or an extra brick in empty space. Photos perturbed as a real camera
differs (``core_model.photometric`` at strength 1: gamma, gain, white balance, noise, blur, JPEG).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from core_model.geometry import quat_wxyz
from core_model.library import load_library
from core_model.photometric import perturb_folder
from core_model.scene import load_scene
from core_model.sim.synthesis.score import SceneScorer, ScoreConfig
from tests.fixtures.scenes import SAMPLES

CASES = {"clevr": ["scene_000000", "scene_000003", "scene_000006"], "lego": ["scene_000000", "scene_000002"]}


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """The bundled samples with perturbed photos (seed 11 / 12, strength 1)."""
    root = tmp_path_factory.mktemp("perturbed")
    for seed, lib in enumerate(CASES, start=11):
        perturb_folder(SAMPLES / lib, root / lib, seed=seed)
    return root


def _yawed(q: np.ndarray, deg: float) -> np.ndarray:
    a = math.radians(deg) / 2
    w1, z1 = math.cos(a), math.sin(a)
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - z1 * z2, w1 * x2 - z1 * y2, w1 * y2 + z1 * x2, w1 * z2 + z1 * w2])


def _stands_out(lib, texture: str, ground=ScoreConfig().ground_colour) -> bool:
    """A texture the photo can tell from the ground (a white or grey brick's sides look like the ground:
    the pose of such a brick is left to the network's masks, see test_network_masks_*)."""
    c, g = np.asarray(lib.textures[texture].color), np.asarray(ground)
    chroma = np.log(c + 1e-3) - np.log(c + 1e-3).mean() - (np.log(g) - np.log(g).mean())
    return np.abs(chroma).max() > 0.25 or c.mean() < 0.45


def _wrong(scene, lib) -> list[tuple[str, list]]:
    """(what, bricks) hypotheses that each differ from the truth by one mistake."""
    bricks, out = scene.bricks, []
    names = list(lib.textures)
    for i, b in enumerate(bricks):
        def swap(**kw):
            nb = copy.copy(b)
            for key, value in kw.items():
                setattr(nb, key, value)
            return [nb if j == i else x for j, x in enumerate(bricks)]

        col = np.asarray(lib.textures[b.texture].color)
        same = [t for t in names if t != b.texture and np.allclose(lib.textures[t].color, col, atol=0.02)]
        other = min((t for t in names if not np.allclose(lib.textures[t].color, col, atol=0.02)),
                    key=lambda t: np.linalg.norm(np.asarray(lib.textures[t].color) - col))
        out += [(f"{i} texture {t}", swap(texture=t)) for t in same[:1] + [other]]
        out.append((f"{i} removed", [x for j, x in enumerate(bricks) if j != i]))
        if not _stands_out(lib, b.texture):
            continue
        if lib.shapes[b.shape].symmetry != 0:
            out.append((f"{i} yaw +30", swap(quaternion=_yawed(b.quaternion, 30))))
        for d, what in (([0.3, 0, 0], "x +0.3"), ([0, 0.3, 0], "y +0.3"), ([0, 0, 0.5], "floating 0.5")):
            out.append((f"{i} {what}", swap(position=b.position + np.array(d))))
    centres = np.array([b.position[:2] for b in bricks])
    for xy in ([4.0, 4.0], [-4.0, 4.0], [4.0, -4.0], [-4.0, -4.0]):
        if np.linalg.norm(centres - xy, axis=1).min() > 2.5:
            extra = copy.copy(bricks[0])
            extra.position = np.array([*xy, lib.shapes[extra.shape].height / 2])
            out.append((f"extra at {xy}", [*bricks, extra]))
            break
    return out


@pytest.mark.parametrize("photos", ["clean", "perturbed"])
@pytest.mark.parametrize("lib_name", list(CASES))
def test_the_truth_scores_best(lib_name, photos, perturbed):
    lib = load_library(lib_name)
    root = SAMPLES if photos == "clean" else perturbed
    checked = 0
    for name in CASES[lib_name]:
        scene = load_scene(root / lib_name / name)
        scorer = SceneScorer.from_scene(scene, lib)
        truth = scorer.score(scene.bricks)
        for what, bricks in _wrong(scene, lib):
            assert scorer.score(bricks).total > truth.total, (name, what)
            checked += 1
    assert checked >= 60


def test_terms_add_up_and_name_the_culprit():
    lib = load_library("clevr")
    scene = load_scene(SAMPLES / "clevr" / "scene_000003")
    scorer = SceneScorer.from_scene(scene, lib)
    s = scorer.score(scene.bricks)
    n = len(scene.bricks)
    assert s.per_view.shape == (4,) and s.per_brick.shape == (n,) and s.colour.shape == (n, 4)
    assert math.isclose(s.total, s.per_view.sum()) and math.isclose(s.total, s.per_brick.sum() + s.unexplained.sum())
    assert np.allclose(s.per_brick, (s.silhouette + s.colour + s.pattern).sum(axis=1))
    empty = scorer.score([])
    assert math.isclose(empty.total, sum(e.foreground_total for e in scorer.evidence))
    # a wrong colour shows in that brick's colour term; a removed brick in the views' unexplained pixels
    i = int(np.argmax(s.visible.sum(axis=1)))
    bad = copy.copy(scene.bricks[i])
    bad.texture = "yellow" if scene.bricks[i].texture != "yellow" else "blue"
    w = scorer.score([bad if j == i else b for j, b in enumerate(scene.bricks)])
    assert int(np.argmax(w.per_brick - s.per_brick)) == i and w.colour[i].sum() > s.colour[i].sum() + 100
    gone = scorer.score([b for j, b in enumerate(scene.bricks) if j != i])
    assert gone.unexplained.sum() > s.unexplained.sum() + 0.5 * s.visible[i].sum()


def test_texture_costs_pick_the_textures(perturbed):
    for lib_name in CASES:
        lib = load_library(lib_name)
        for root in (SAMPLES, perturbed):
            scene = load_scene(root / lib_name / CASES[lib_name][0])
            scorer = SceneScorer.from_scene(scene, lib)
            costs = scorer.texture_costs(scene.bricks)
            assert costs.shape == (len(scene.bricks), len(lib.textures))
            s = scorer.score(scene.bricks)
            truth = [list(lib.textures).index(b.texture) for b in scene.bricks]
            assert np.allclose(costs[np.arange(len(truth)), truth], (s.colour + s.pattern).sum(axis=1))
            seen = s.visible.sum(axis=1) >= 150
            assert seen.sum() >= 3
            assert (costs.argmin(axis=1)[seen] == np.array(truth)[seen]).all(), (lib_name, str(root))


def test_no_ground_truth_is_read():
    """Stripping the scene's bricks, edges, order and mask files changes nothing."""
    lib = load_library("lego")
    scene = load_scene(SAMPLES / "lego" / "scene_000002")
    bricks = copy.deepcopy(scene.bricks)
    stripped = dataclasses.replace(scene, bricks=[], edges=[], order=[],
                                   cameras=[dataclasses.replace(c, mask=None, depth=None) for c in scene.cameras])
    a = SceneScorer.from_scene(scene, lib).score(bricks)
    b = SceneScorer.from_scene(stripped, lib).score(bricks)
    assert a.total == b.total and np.array_equal(a.per_brick, b.per_brick)


def test_network_masks_weigh_in():
    """A white plate shifted 0.3 looks like the ground to the photo; the network's masks (here: perfect
    ones, the scene's own, at confidence 0.9) tell."""
    lib = load_library("lego")
    scene = load_scene(SAMPLES / "lego" / "scene_000000")
    masks = [scene.mask(k) for k in range(scene.num_views)]
    pred = type("Pred", (), {"masks": masks, "bricks": [
        type("B", (), {"confidence": np.full(scene.num_views, 0.9)})() for _ in scene.bricks]})()
    i = next(j for j, b in enumerate(scene.bricks) if b.texture == "white" and b.shape.startswith("plate"))
    moved = copy.copy(scene.bricks[i])
    moved.position = moved.position + np.array([0.3, 0.0, 0.0])
    wrong = [moved if j == i else b for j, b in enumerate(scene.bricks)]
    with_net = SceneScorer.from_scene(scene, lib, pred)
    photo = SceneScorer.from_scene(scene, lib)
    gain_net = with_net.score(wrong).total - with_net.score(scene.bricks).total
    gain_photo = photo.score(wrong).total - photo.score(scene.bricks).total
    assert gain_net > max(gain_photo, 0) + 20
