"""Fixtures for the viewers' tests: a small dataset of rendered scenes with noisy predictions on disk."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fixtures.rendered import make_dataset
from tests.fixtures.viser import free_port


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    """Three scenes with prediction.json (scene 1 with a wrong brick) and one broken scene folder."""
    return make_dataset(tmp_path_factory.mktemp("viewers") / "ds", n=3, broken=True)


@pytest.fixture
def inspector(dataset):
    """An :class:`~viewers.inspector.Inspector` on :func:`dataset` (no model run), stopped after the test."""
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    ins = Inspector(open_path(dataset, run_model=False), port=free_port(), verbose=False)
    yield ins
    ins.stop()
