"""Fixtures: a generated scene and the same scene as an unlabelled capture (labels dropped)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fixtures.scenes import capture_from_scene, generated_scene


@pytest.fixture(scope="session")
def clevr_scene(tmp_path_factory) -> Path:
    """A generated 3-4 brick CLEVR scene folder (3 views, 96 px), shared by the session."""
    return generated_scene(tmp_path_factory.mktemp("gen"), "clevr")


@pytest.fixture
def capture(clevr_scene, tmp_path) -> Path:
    """``tmp_path/capture``: :func:`clevr_scene` without its labels, ready to annotate."""
    return capture_from_scene(clevr_scene, tmp_path / "capture")
