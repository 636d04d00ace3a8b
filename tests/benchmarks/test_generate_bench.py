"""pytest-benchmark suite of the scene generators (run with --benchmark-enable)."""

import pytest

from core_model.library import load_library
from sample_scenes.generate import generate_scene, make_params
from core_model.sim.world import BrickWorld


@pytest.mark.parametrize("kind", ["clevr", "lego"])
def test_generate_one_scene(benchmark, kind):
    """One 224x224, 4-view scene in a reused world (no PNG writing)."""
    params = make_params(kind)
    world = BrickWorld(load_library(kind), **({"time_step": params.playback.time_step} if kind == "clevr" else {}))
    counter = iter(range(10**6))
    out = benchmark(lambda: generate_scene(kind, 0, next(counter), params, world=world))
    assert len(out.scene.bricks) >= params.min_bricks - 2 and len(out.images) == 4
    world.close()


def test_render_four_views(benchmark):
    lib = load_library("clevr")
    params = make_params("clevr")
    world = BrickWorld(lib, time_step=params.playback.time_step)
    r = generate_scene("clevr", 0, 0, params, world=world)
    world.reset()
    for b in r.scene.bricks:
        world.add_brick(lib.shapes[b.shape], lib.textures[b.texture], b.position, b.quaternion, fixed=True)
    images, masks = benchmark(world.render, r.scene.cameras)
    assert len(images) == 4 and images[0].shape == (224, 224, 3)
    world.close()
