import pytest

from sample_scenes.generate import generate_dataset


@pytest.fixture(scope="session")
def clevr_ds(tmp_path_factory):
    out = tmp_path_factory.mktemp("clevr")
    generate_dataset("clevr", 4, out, seed=11, workers=1, progress=False)
    return out


@pytest.fixture(scope="session")
def lego_ds(tmp_path_factory):
    out = tmp_path_factory.mktemp("lego")
    generate_dataset("lego", 4, out, seed=12, workers=1, progress=False)
    return out
