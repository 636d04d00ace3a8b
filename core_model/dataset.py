"""Dataset folders, and the one listing of the scene folders under a path (see docs/format.md).

A dataset is a folder of scene folders with a ``dataset.json`` index (library, splits, generator
settings, counts); a folder of scene folders without an index is read as one split ``all``::

    from core_model.dataset import load_dataset, scene_dirs
    ds = load_dataset("sample_scenes/data/clevr")       # Dataset: ds.splits, ds.split("test"), iter(ds)
    scene_dirs("sample_scenes/data/clevr", "test")     # [Path, ...]: what predict/evaluate/train/playback run on
    scene_dirs(path, predictions=True)                 # the inspector: prediction-only folders count too

:func:`scene_dirs` is the one rule for "the scenes of PATH": every command lists scene folders with it,
so a path means the same scenes to ``predict``, ``evaluate``, ``train``, ``playback`` and ``view``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from .io import atomic_write_json
from .prediction import PREDICTION_FILE
from .scene import FORMAT_VERSION, Problem, Scene, SceneFormatError, is_scene_dir, load_scene, read_scene_json

DATASET_FORMAT = "neural-assembler-dataset"
DATASET_FILE = "dataset.json"


class SceneFolderError(SceneFormatError):
    """PATH holds no scene: it does not exist, or it is a folder with no scene, dataset or scene folders.

    ``str(err)`` is one line naming the path (``<path>: not found``).
    """

    def __init__(self, path: str | os.PathLike, message: str):
        super().__init__(Problem(str(path), "", message))


@dataclass
class Dataset:
    """A dataset folder: scene folders named by split in ``dataset.json``.

    Attributes:
        path: the dataset folder; scene ``name`` lives in ``path / name``.
        library: the brick library name of its scenes ("" when unknown).
        splits: split name -> scene folder names (a folder of scenes without an index: ``{"all": [...]}``).
        generator: the generator's settings (seed, counts, shard, ...) as written by ``sample_scenes``.
        counts: summary counts (``scenes``, ...).
        scene_names: every listed scene folder name once, in split order.

    Each scene follows :class:`core_model.scene.Scene`'s conventions: edges (i, j) = brick j rests on
    brick i; ``order`` lists the bricks in assembly order; units of the library (CLEVR: the smallest
    cube's edge; LEGO: one stud pitch); OpenCV cameras; quaternions (w, x, y, z).
    """

    path: Path
    library: str
    splits: dict[str, list[str]]
    generator: dict
    counts: dict
    scene_names: list[str]

    def scene_path(self, name: str) -> Path:
        return self.path / name

    def load(self, name: str) -> Scene:
        return load_scene(self.path / name)

    def split(self, name: str | None) -> list[str]:
        """The scene folder names of split ``name`` (``None``, ``""`` or ``"all"``: every scene)."""
        if not name or name == "all":
            return list(self.scene_names)
        if name not in self.splits:
            raise SceneFormatError(Problem(str(self.path / DATASET_FILE), "splits", f"no split named {name!r} "
                                           f"(has {', '.join(self.splits) or 'none'})"))
        return list(self.splits[name])

    def missing(self, names: list[str] | None = None, *, predictions: bool = False) -> list[str]:
        """The listed scene folders (of ``names``, default all) that hold no scene (see :func:`holds_scene`)."""
        return [n for n in (self.scene_names if names is None else names)
                if not holds_scene(self.path / n, predictions=predictions)]

    def __iter__(self) -> Iterator[Scene]:
        for n in self.scene_names:
            yield self.load(n)

    def __len__(self) -> int:
        return len(self.scene_names)


def is_dataset_dir(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder holding a ``dataset.json``."""
    return (Path(path) / DATASET_FILE).exists()


def holds_scene(folder: str | os.PathLike, *, predictions: bool = False) -> bool:
    """True when ``folder`` is a scene folder: it holds ``scene.json`` (or, with ``predictions``, a ``prediction.json``)."""
    folder = Path(folder)
    return is_scene_dir(folder) or (predictions and (folder / PREDICTION_FILE).exists())


def _folder_of_scenes(folder: Path, predictions: bool) -> Dataset:
    """A folder without ``dataset.json``: its sub-folders that hold a scene, sorted by name, as split ``all``."""
    names = sorted(d.name for d in folder.iterdir() if d.is_dir() and holds_scene(d, predictions=predictions))
    if not names:
        raise SceneFolderError(folder, "no scene.json, dataset.json or scene folders found")
    data, _ = read_scene_json(folder / names[0])
    lib = str(data.get("library", "")) if isinstance(data, dict) else ""
    return Dataset(folder, lib, {"all": names}, {}, {"scenes": len(names)}, names)


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Load a dataset folder (``dataset.json`` + scene folders).

    A folder of scene folders without ``dataset.json`` is accepted too: every scene is then in split
    ``all``. Raises :class:`SceneFolderError` for a missing path or a folder without scenes, and
    :class:`SceneFormatError` naming the field for a malformed ``dataset.json``.
    """
    folder = Path(path)
    f = folder / DATASET_FILE
    if not folder.exists():
        raise SceneFolderError(folder, "not found")
    if not folder.is_dir():
        raise SceneFolderError(folder, "not a folder")
    if not f.exists():
        return _folder_of_scenes(folder, predictions=False)
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise SceneFormatError(Problem(str(f), "", f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}")) from None
    if not isinstance(data, dict):
        raise SceneFormatError(Problem(str(f), "", "top level must be a JSON object"))
    problems: list[Problem] = []
    if data.get("format") != DATASET_FORMAT:
        problems.append(Problem(str(f), "format", f"expected '{DATASET_FORMAT}', got {data.get('format')!r}"))
    splits = data.get("splits", {})
    if not isinstance(splits, dict) or not all(isinstance(v, list) for v in splits.values()):
        problems.append(Problem(str(f), "splits", "expected an object of lists of scene folder names"))
        splits = {}
    for s, names in splits.items():
        for n in names:
            if not isinstance(n, str) or Path(n).is_absolute() or ".." in Path(n).parts or "/" in n:
                problems.append(Problem(str(f), f"splits.{s}", f"{n!r} is not a scene folder name inside the dataset"))
    if problems:
        raise SceneFormatError(problems)
    names = list(dict.fromkeys(n for listed in splits.values() for n in listed))
    return Dataset(folder, str(data.get("library", "")), {k: list(v) for k, v in splits.items()},
                   data.get("generator", {}), data.get("counts", {}), names)


def scene_dirs(
    path: str | os.PathLike, split: str | None = None, *, predictions: bool = False, missing_ok: bool = False,
) -> list[Path]:
    """The scene folders under ``path``: the one rule every command lists scenes with.

    ``path`` is, in this order of precedence:

    * a scene folder (``scene.json``; with ``predictions`` also a folder holding only ``prediction.json``)
      -> ``[path]``; a ``split`` other than None/""/"all" is then an error;
    * a dataset folder (``dataset.json``) -> the folders of ``split`` (default: every listed scene);
    * a folder of scene folders -> its sub-folders that hold a scene, sorted by name (split ``all``);
    * a file -> the same for the folder holding it (``scene/scene.json`` names the scene).

    Args:
        split: a split of the dataset's index; None, "" or "all" for every scene.
        predictions: folders holding a ``prediction.json`` but no ``scene.json`` count as scenes (the
            inspector shows them, each with its error line).
        missing_ok: return folders that ``dataset.json`` lists but that hold no scene (the inspector shows
            each as a broken entry) instead of raising.

    Raises:
        SceneFolderError: ``path`` does not exist, or holds no scene, dataset or scene folders; or a
            split is asked of a single scene.
        SceneFormatError: a malformed ``dataset.json``, an unknown split, or (without ``missing_ok``)
            a listed scene folder that is not there (naming ``dataset.json`` and the first such folder).
    """
    p = Path(path)
    if not p.exists():
        raise SceneFolderError(p, "not found")
    if p.is_file():
        p = p.parent
    if holds_scene(p, predictions=predictions):
        if split not in (None, "", "all"):
            raise SceneFolderError(p, f"is a single scene, it has no split {split!r}")
        return [p]
    ds = load_dataset(p) if is_dataset_dir(p) else _folder_of_scenes(p, predictions)
    names = ds.split(split)
    missing = [] if missing_ok else ds.missing(names, predictions=predictions)
    if missing:
        raise SceneFormatError(Problem(str(p / DATASET_FILE), "splits", f"scene folder {missing[0]!r} not found"))
    return [p / n for n in names]


def save_dataset_index(
    folder: str | os.PathLike, *, library: str, splits: dict[str, list[str]],
    generator: dict | None = None, counts: dict | None = None,
) -> Path:
    """Write ``dataset.json`` atomically."""
    folder = Path(folder)
    return atomic_write_json(
        folder / DATASET_FILE,
        {"format": DATASET_FORMAT, "version": FORMAT_VERSION, "library": library, "splits": splits,
         "generator": generator or {}, "counts": counts or {}},
    )
