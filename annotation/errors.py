"""Errors of the annotation tool, and the checks of typed-in numbers that raise them.

Every error is an :class:`core_model.errors.InputError`: the command line prints its one line (naming
the file or the field) and exits non-zero, the UI shows it in a notification.
"""

from __future__ import annotations

import numpy as np

from core_model.errors import InputError


class AnnotationError(InputError):
    """A bad operation or bad input (one line naming the field)."""


class CaptureLockedError(AnnotationError):
    """Another process is annotating the same capture."""


class ConflictError(AnnotationError):
    """``annotation.json`` was changed by someone else since it was loaded."""


def finite_vector(value, n: int, field_: str) -> np.ndarray:
    """``value`` as (n,) float64, or :class:`AnnotationError` naming ``field_`` when not n finite numbers."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise AnnotationError(f"{field_}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise AnnotationError(f"{field_}: expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise AnnotationError(f"{field_}: numbers must be finite, got {arr.tolist()}")
    return arr


def finite_number(value, field_: str) -> float:
    """``value`` as a float, or :class:`AnnotationError` naming ``field_`` when it is not one finite number."""
    return float(finite_vector([value], 1, field_)[0])
