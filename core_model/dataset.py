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

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from .io import UnreadableFileError, atomic_write_json, first_nonfinite, read_json_file
from .io import is_json_int as _is_int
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
    """True when ``path`` is a folder holding a ``dataset.json`` (even a broken link: loading names it)."""
    f = Path(path) / DATASET_FILE
    return f.exists() or f.is_symlink()


def holds_scene(folder: str | os.PathLike, *, predictions: bool = False) -> bool:
    """True when ``folder`` is a scene folder: it holds ``scene.json`` (or, with ``predictions``, a ``prediction.json``)."""
    folder = Path(folder)
    return is_scene_dir(folder) or (predictions and (folder / PREDICTION_FILE).exists())


def _folder_of_scenes(folder: Path, predictions: bool) -> Dataset:
    """A folder without ``dataset.json``: its sub-folders that hold a scene, sorted by name, as split ``all``.

    Hidden (dot) folders are no scenes: they are the temporary folders of an interrupted atomic write
    (``save_scene``'s ``.scene_000003.xxxx``, an export's staging folder).
    """
    names = sorted(d.name for d in folder.iterdir()
                   if not d.name.startswith(".") and d.is_dir() and holds_scene(d, predictions=predictions))
    if not names:
        if is_scene_dir(folder):  # load_dataset of one scene (scene_dirs takes it as itself)
            raise SceneFolderError(folder, "is a single scene folder (scene.json), not a dataset folder")
        raise SceneFolderError(folder, "no scene.json, dataset.json or scene folders found")
    data, _ = read_scene_json(folder / names[0])
    lib = data.get("library", "") if isinstance(data, dict) else ""
    lib = lib if isinstance(lib, str) else ""
    return Dataset(folder, lib, {"all": names}, {}, {"scenes": len(names)}, names)


_GENERATOR_TYPES = {"kind": (str, "a string"), "shard": (str, "a string"), "tool": (str, "a string"),
                    "parameters": (dict, "an object"), "split_fractions": (list, "a list of numbers")}


def _index_problems(data: Any, f: str) -> list[Problem]:
    """Every type problem of a parsed ``dataset.json`` (docs/format.md), each naming the field."""
    if not isinstance(data, dict):
        return [Problem(f, "", "top level must be a JSON object")]
    problems: list[Problem] = []
    add = lambda field_, msg: problems.append(Problem(f, field_, msg))  # noqa: E731
    if data.get("format") != DATASET_FORMAT:
        add("format", f"expected '{DATASET_FORMAT}', got {data.get('format')!r:.60}")
    version = data.get("version")
    if not _is_int(version) or not 1 <= version <= FORMAT_VERSION:
        add("version", f"expected an integer from 1 to {FORMAT_VERSION}, got {version!r:.60}")
    library = data.get("library")
    if not isinstance(library, str) or not library:
        add("library", f"expected a library name, got {library!r:.60}")
    splits = data.get("splits")
    if not isinstance(splits, dict) or not all(isinstance(v, list) for v in splits.values()):
        add("splits", "expected an object of lists of scene folder names")
    else:
        for s, names in splits.items():
            for k, n in enumerate(names):
                if not isinstance(n, str) or not n or n.startswith(".") or "/" in n or "\\" in n:
                    add(f"splits.{s}[{k}]", f"{n!r:.60} is not a scene folder name inside the dataset")
        if not problems and not any(splits.values()):
            add("splits", "lists no scene folder")
    for key in ("generator", "counts"):
        value = data.get(key, {})
        if not isinstance(value, dict):
            add(key, f"expected an object, got {value!r:.60}")
            continue
        bad = first_nonfinite(value, key)
        if bad:
            add(bad, "NaN or infinite number")
    gen = data.get("generator", {})
    if isinstance(gen, dict):
        for key, (kind, what) in _GENERATOR_TYPES.items():
            if key in gen and not isinstance(gen[key], kind):
                add(f"generator.{key}", f"expected {what}, got {gen[key]!r:.60}")
        for key in ("seed", "count", "short_of_min_bricks", "fewest_bricks"):
            if key in gen and not (key == "fewest_bricks" and gen[key] is None) and (not _is_int(gen[key]) or gen[key] < 0):
                add(f"generator.{key}", f"expected a non-negative integer, got {gen[key]!r:.60}")
        fr = gen.get("split_fractions", [])
        if isinstance(fr, list) and not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                            and 0 <= x <= 1 for x in fr):
            add("generator.split_fractions", "expected fractions in [0, 1]")
    counts = data.get("counts", {})
    if isinstance(counts, dict):
        for key, v in counts.items():
            if not _is_int(v) or v < 0:
                add(f"counts.{key}", f"expected a non-negative integer, got {v!r:.60}")
    return problems


def _library_problem(folder: Path, library: str, names: list[str]) -> Problem | None:
    """The index's library against the first listed scene that reads (one file, so loading stays cheap):
    the problem when they differ and the scene's library loads (else the scene's own check names it).
    Every scene is compared by :func:`core_model.validate.validate_path`."""
    from .library import LibraryError, load_library

    for n in names:
        data, problems = read_scene_json(folder / n)
        if problems:
            continue
        its = data.get("library") if isinstance(data, dict) else None
        if not isinstance(its, str) or its == library:
            return None
        try:
            load_library(folder / n / its if its.startswith(".") else its)
        except LibraryError:
            return None
        return Problem(str(folder / DATASET_FILE), "library", f"is {library!r:.60}, but its scene {n!r} uses {its!r:.60}")
    return None


def split_problems(ds: Dataset) -> list[Problem]:
    """Problems of a dataset's splits that loading lets through but that make a score wrong: a scene
    listed twice in one split, or in two splits (a test scene that is also trained on)."""
    f = str(ds.path / DATASET_FILE)
    problems: list[Problem] = []
    seen: dict[str, str] = {}
    for split, names in ds.splits.items():
        for n in names:
            if n not in seen:
                seen[n] = split
            elif seen[n] == split:
                problems.append(Problem(f, f"splits.{split}", f"scene {n!r} is listed twice"))
            else:
                problems.append(Problem(f, f"splits.{split}", f"scene {n!r} is also in split {seen[n]!r}"))
    return problems


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Load a dataset folder (``dataset.json`` + scene folders).

    A folder of scene folders without ``dataset.json`` is accepted too: every scene (hidden dot folders
    excepted) is then in split ``all``. Raises :class:`SceneFolderError` for a missing path or a folder
    without scenes, and :class:`SceneFormatError` naming the field for a ``dataset.json`` that is not a
    regular UTF-8 JSON file, has a field of the wrong type, lists no scene, or names another library than
    its first scene's.
    """
    folder = Path(path)
    f = folder / DATASET_FILE
    if not folder.exists():
        raise SceneFolderError(folder, "not found")
    if not folder.is_dir():
        raise SceneFolderError(folder, "not a folder")
    if not f.exists() and not f.is_symlink():
        return _folder_of_scenes(folder, predictions=False)
    try:
        data = read_json_file(f)
    except UnreadableFileError as e:
        raise SceneFormatError(Problem(e.path, "", e.reason)) from None
    problems = _index_problems(data, str(f))
    if problems:
        raise SceneFormatError(problems)
    splits = data["splits"]
    names = list(dict.fromkeys(n for listed in splits.values() for n in listed))
    wrong = _library_problem(folder, data["library"], names)
    if wrong:
        raise SceneFormatError(wrong)
    return Dataset(folder, data["library"], {k: list(v) for k, v in splits.items()},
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
