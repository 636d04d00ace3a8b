"""The annotation file of a capture: ``CAPTURE/annotation.json`` and its history.

``annotation.json`` (format :data:`ANNOTATION_FORMAT`, version 1) holds the revision number, the
library, the bricks (shape, texture, centre position in world units, yaw in radians), the support
edges, whether they were edited by hand, the order and the undo/redo stacks (the last
:data:`UNDO_KEEP` each). Every save replaces it atomically and keeps a copy in
``.annotation_history/annotation.{revision:06d}.json`` (the last :data:`HISTORY_KEEP`), so an
unreadable file falls back to the newest readable copy.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from core_model.io import atomic_write_json, first_nonfinite, read_json_file
from core_model.library import BrickLibrary

ANNOTATION_FILE = "annotation.json"
ANNOTATION_FORMAT = "neural-assembler-annotation"
HISTORY_DIR = ".annotation_history"
HISTORY_KEEP = 10
UNDO_KEEP = 100


def read_annotation(f: Path, library: BrickLibrary) -> dict:
    """The data of one annotation file; ``ValueError`` (or ``KeyError``/``TypeError``) when it is not one for ``library``.

    Read with ``core_model.io.read_json_file`` (a regular file, bounded size and nesting); a NaN or
    infinite number anywhere is refused too (it could never be saved back), so :func:`restore` falls
    back to the history instead of opening a capture it cannot save.
    """
    data = read_json_file(f)
    if not isinstance(data, dict) or data.get("format") != ANNOTATION_FORMAT:
        raise ValueError(f"format is not {ANNOTATION_FORMAT!r}")
    bad = first_nonfinite(data)
    if bad:
        raise ValueError(f"{bad}: not a finite number")
    if not isinstance(data["bricks"], list):
        raise ValueError("bricks: expected a list")
    for b in data["bricks"]:
        if b["shape"] not in library.shapes or b["texture"] not in library.textures:
            raise ValueError(f"unknown shape or texture {b['shape']!r}/{b['texture']!r}")
    return data


def restore(folder: Path, library: BrickLibrary, apply: Callable[[dict], None]) -> tuple[dict | None, list[str]]:
    """Apply the newest readable version: ``annotation.json``, else the history copies newest first.

    ``apply(data)`` may raise ``KeyError``/``TypeError``/``ValueError`` to refuse a version. Returns
    (the data applied, or None when there is none; messages naming each file skipped and the copy used).
    """
    main = Path(folder) / ANNOTATION_FILE
    messages: list[str] = []
    for f in [main] + sorted((Path(folder) / HISTORY_DIR).glob("annotation.*.json"), reverse=True):
        if not f.exists():
            continue
        try:
            data = read_annotation(f, library)
            apply(data)
        except (OSError, ValueError, KeyError, TypeError) as e:
            messages.append(f"{f}: cannot read ({e}); trying an earlier version")
            continue
        if f != main:
            messages.append(f"{main}: restored revision {int(data.get('revision', 0))} from {f}")
        return data, messages
    return None, messages


def disk_revision(folder: Path) -> int | None:
    """The revision of ``annotation.json`` as it is on disk now, or None when it cannot be read."""
    try:
        return int(json.loads((Path(folder) / ANNOTATION_FILE).read_text(encoding="utf-8")).get("revision", 0))
    except (OSError, ValueError, AttributeError, TypeError, OverflowError):
        return None


def write_annotation(folder: Path, data: dict) -> Path:
    """Keep ``data`` as history copy ``data["revision"]``, then replace ``annotation.json`` (both atomic); prune old copies."""
    hist = Path(folder) / HISTORY_DIR
    atomic_write_json(hist / f"annotation.{int(data['revision']):06d}.json", data)
    atomic_write_json(Path(folder) / ANNOTATION_FILE, data)
    for old in sorted(hist.glob("annotation.*.json"))[:-HISTORY_KEEP]:
        old.unlink(missing_ok=True)
    return Path(folder) / ANNOTATION_FILE
