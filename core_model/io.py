"""Atomic file writing and the guarded reading of a user's files, shared by every package.

Every file written for a user goes through :func:`atomic_write_bytes` (a temporary
file in the same folder, fsync, then ``os.replace``), so an interrupted run never
leaves half a file behind.

Every JSON file a user gives goes through :func:`read_json_file` (a regular file of at most
:data:`MAX_JSON_BYTES`, UTF-8, bounded nesting) and every image through :func:`read_image`; both
raise :class:`UnreadableFileError` (an ``InputError``: one line "path: what is wrong") instead of
the decoder's own exception.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from .errors import InputError

MAX_JSON_BYTES = 64 * 2**20
"""The largest JSON file read (64 MiB): a scene.json of 200 bricks and 12 views is about 0.3 MB."""
MAX_INT_DIGITS = 300
"""Integers of more digits than this are beyond float64 (about 1.8e308) and are read as +-inf."""

_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (same-folder temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the permissions open() would
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps_json(obj: Any) -> str:
    return json.dumps(obj, indent=1, default=_json_default, allow_nan=False) + "\n"


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, dumps_json(obj))


def encode_png(array: np.ndarray) -> bytes:
    """PNG bytes of an (H, W) uint8/uint16 or (H, W, 3|4) uint8 array."""
    array = np.asarray(array)
    if array.dtype == np.uint16:
        img = Image.fromarray(array, mode="I;16")
    else:
        img = Image.fromarray(np.ascontiguousarray(array.astype(np.uint8)))
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False, compress_level=6)
    return buf.getvalue()


def write_png(path: str | os.PathLike, array: np.ndarray) -> Path:
    return atomic_write_bytes(path, encode_png(array))


class UnreadableFileError(InputError):
    """A user's file cannot be read as what it must be. ``str(err)`` is one line: ``"<path>: <reason>"``.

    ``path`` and ``reason`` are kept apart so a caller can re-raise it naming the field that named the file.
    """

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f"{path}: {reason}")


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a pipe"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a file"


def regular_file(path: str | os.PathLike, max_bytes: int | None = None) -> Path:
    """``path`` when it is (a link to) a regular file of at most ``max_bytes``; else :class:`UnreadableFileError`.

    Devices, pipes and folders are refused before they are opened, so ``/dev/zero`` or a FIFO named
    ``scene.json`` can neither exhaust memory nor block.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise UnreadableFileError(p, "file not found") from None
    except OSError as e:
        raise UnreadableFileError(p, f"cannot read: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise UnreadableFileError(p, f"is {_kind_of(st.st_mode)}, not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise UnreadableFileError(p, f"is {st.st_size:,} bytes, more than the limit of {max_bytes:,} bytes")
    return p


def _parse_int(text: str) -> int | float:
    """JSON integers: beyond float64's range (:data:`MAX_INT_DIGITS`) they become +-inf, which every
    numeric field check reports as not finite (and Python's 4300-digit limit is never reached)."""
    if len(text) - text.startswith("-") > MAX_INT_DIGITS:
        return float("-inf") if text.startswith("-") else float("inf")
    return int(text)


def parse_json_text(text: str) -> Any:
    """``json.loads`` with integers bounded (:func:`_parse_int`); ``NaN``/``Infinity`` stay floats for the
    field checks to name. Raises ``json.JSONDecodeError`` or ``RecursionError`` (nesting too deep)."""
    return json.loads(text, parse_int=_parse_int)


def is_json_int(x: Any) -> bool:
    """An integer that is not a bool (JSON ``true`` is no count, index or size)."""
    return isinstance(x, int) and not isinstance(x, bool)


def is_json_number(x: Any) -> bool:
    """A finite number that is not a bool (an int beyond float64's range is not finite)."""
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def read_json_file(path: str | os.PathLike, *, max_bytes: int | None = None) -> Any:
    """The parsed JSON of a user's file, or :class:`UnreadableFileError` with one line saying why.

    Refused: a missing path, anything but a regular file, more than ``max_bytes`` (default
    :data:`MAX_JSON_BYTES`), text that is not UTF-8, invalid JSON (line and column named) and nesting
    deeper than Python's recursion limit.
    """
    max_bytes = MAX_JSON_BYTES if max_bytes is None else max_bytes
    p = regular_file(path, max_bytes)
    try:
        with open(p, "rb") as f:  # read what the file holds, not a max_bytes buffer (64 MiB per read)
            raw = f.read(min(os.fstat(f.fileno()).st_size, max_bytes) + 1)
            while len(raw) <= max_bytes and (more := f.read(1 << 20)):  # it grew since the stat
                raw += more
    except OSError as e:
        raise UnreadableFileError(p, f"cannot read: {e.strerror or e}") from None
    if len(raw) > max_bytes:  # it grew since the stat
        raise UnreadableFileError(p, f"more than the limit of {max_bytes:,} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise UnreadableFileError(p, f"not UTF-8 text (byte {e.start})") from None
    try:
        return parse_json_text(text)
    except json.JSONDecodeError as e:
        raise UnreadableFileError(p, f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise UnreadableFileError(p, "invalid JSON: nested too deeply") from None
    except ValueError as e:  # any other refusal of the parser
        raise UnreadableFileError(p, f"invalid JSON: {e}") from None


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file to a numpy array (RGB uint8 for colour images, as stored for others).

    A file that is missing, not a regular file, or that the decoder refuses (truncated, corrupt, a
    decompression bomb) raises :class:`UnreadableFileError` naming it, never the decoder's exception.
    """
    p = regular_file(path)
    try:
        with Image.open(p) as img:
            if img.mode in ("RGB", "L", "I;16", "I", "P") or img.mode.startswith("I;16"):
                if img.mode == "P":
                    img = img.convert("RGB")
                return np.array(img)
            return np.array(img.convert("RGB"))
    except MemoryError:
        raise
    except Exception as e:  # noqa: BLE001 - PIL raises OSError, SyntaxError, ValueError, zlib.error, ...
        raise UnreadableFileError(p, f"cannot decode image: {type(e).__name__}: {e}") from None


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) from the file header, without decoding the pixels (:class:`UnreadableFileError` if
    unreadable)."""
    p = regular_file(path)
    try:
        with Image.open(p) as img:
            return img.size
    except MemoryError:
        raise
    except Exception as e:  # noqa: BLE001 - as read_image
        raise UnreadableFileError(p, f"cannot decode image: {type(e).__name__}: {e}") from None


def first_nonfinite(value: Any, where: str = "") -> str | None:
    """The JSON path (``a.b[2]``, relative to ``where``) of the first NaN or infinite number inside ``value``,
    or None. Iterative, so any nesting depth the parser accepted is walked; such a value could not be
    written back (``dumps_json`` refuses NaN), so the free-form parts of a file (``source``, ``generator``)
    are checked with it."""
    stack = [(where, value)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, float) and not np.isfinite(v):
            return path
        if isinstance(v, dict):
            stack.extend((f"{path}.{k}" if path else str(k), x) for k, x in reversed(list(v.items())))
        elif isinstance(v, list):
            stack.extend((f"{path}[{i}]", x) for i, x in reversed(list(enumerate(v))))
    return None
