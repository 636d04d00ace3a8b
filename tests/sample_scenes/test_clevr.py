import math

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.library import load_library
from core_model.dataset import load_dataset
from core_model.validate import validate_path
from sample_scenes.clevr import ClevrParams, place_brick
from core_model.sim.world import BrickWorld


def test_overhanging_brick_is_rolled_back():
    lib = load_library("clevr")
    p = ClevrParams()
    with BrickWorld(lib, time_step=p.playback.time_step) as w:
        w.add_brick(lib.shapes["cube"], lib.textures["red"], (0, 0, 0.5))
        w.step_until_settled()
        before, _ = w.poses()
        # a 2 x 1 slab whose centre lies 0.9 beyond the cube's centre: its centre of mass overhangs, it topples
        kept, reason, edges = place_brick(w, lib.shapes["slab"], lib.textures["blue"], (0.9 + 0.5, 0.0), 0.0, p)
        assert not kept and reason and edges == []
        assert len(w) == 1
        np.testing.assert_allclose(w.poses()[0], before, atol=1e-9)
        # the same slab centred on the cube stays, resting on it
        kept, reason, edges = place_brick(w, lib.shapes["slab"], lib.textures["blue"], (0.2, 0.0), 0.3, p)
        assert kept, reason
        assert edges == [(0, 1)]
        pos, q = w.poses()
        assert abs(pos[1, 2] - 1.25) < 0.02


def _bottom_top(scene, lib, i):
    b = scene.bricks[i]
    h = lib.shapes[b.shape].size[2]
    return b.position[2] - h / 2, b.position[2] + h / 2


def _footprint(scene, lib, i):
    b = scene.bricks[i]
    s = lib.shapes[b.shape]
    R = np.array([[math.cos(b.yaw), -math.sin(b.yaw)], [math.sin(b.yaw), math.cos(b.yaw)]])
    v = s.mesh.vertices[:, :2] @ R.T + b.position[:2]
    return v.min(0), v.max(0)


def test_support_graph_matches_contact_geometry(clevr_ds):
    lib = load_library("clevr")
    ds = load_dataset(clevr_ds)
    n_edges = 0
    for scene in ds:
        parents = {j: [i for i, jj in scene.edges if jj == j] for j in range(len(scene.bricks))}
        for j, ps in parents.items():
            bottom, _ = _bottom_top(scene, lib, j)
            if not ps:
                assert abs(bottom) < 0.03, f"brick {j} without parent floats at {bottom}"
            for i in ps:
                n_edges += 1
                assert abs(bottom - _bottom_top(scene, lib, i)[1]) < 0.05
                (lo_i, hi_i), (lo_j, hi_j) = _footprint(scene, lib, i), _footprint(scene, lib, j)
                assert np.all(hi_i > lo_j) and np.all(hi_j > lo_i)  # footprints overlap
            if bottom > 0.1:
                assert ps, f"brick {j} is off the ground but rests on nothing"
        assert scene.order == list(range(len(scene.bricks)))
    assert n_edges > 0


@pytest.fixture(scope="module")
def clevr_ds12(tmp_path_factory):
    """12 CLEVR scenes of seed 11 (the first 4 are clevr_ds's): a share over 4 scenes is too noisy to test
    (81 % before the stand check became the player, 77 % after; 40 scenes: 82.8 % before, 85.2 % after)."""
    from sample_scenes.generate import generate_dataset

    out = tmp_path_factory.mktemp("clevr12")
    generate_dataset("clevr", 12, out, seed=11, workers=1, progress=False)
    return out


def test_keypoints_are_projections_and_fall_in_masks(clevr_ds12, lego_ds):
    for root in (clevr_ds12, lego_ds):
        hits = total = 0
        for scene in load_dataset(root):
            masks = [scene.mask(k) for k in range(scene.num_views)]
            for i, b in enumerate(scene.bricks):
                for k, cam in enumerate(scene.cameras):
                    uv = cam.project(b.position)[0, :2]
                    assert np.abs(uv - b.keypoints[k]).max() < 0.5
                    if b.visible_fraction[k] >= 0.5 and 0 <= uv[0] < cam.width and 0 <= uv[1] < cam.height:
                        total += 1
                        hits += masks[k][int(uv[1]), int(uv[0])] == i + 1
                    assert (masks[k] == i + 1).sum() == b.visible_pixels[k]
        assert total > 10 and hits / total > 0.8


def test_generated_scenes_validate(clevr_ds, lego_ds):
    assert validate_path(clevr_ds) == []
    assert validate_path(lego_ds) == []


def test_poses_are_yaw_only(clevr_ds):
    for scene in load_dataset(clevr_ds):
        for b in scene.bricks:
            np.testing.assert_allclose(b.quaternion, quat_from_yaw(b.yaw), atol=1e-9)
