"""CPU threads for torch: one home for the default that is never pathological, on any machine.

The bundled ``small`` model is a few small convolutions and attention layers on 4 views of 128 px. On
a 2-core machine whose other core is busy (another process, a noisy VM neighbour), torch's default of one
thread per core with OpenMP's *active* wait policy (idle threads spin, waiting for the next parallel
region) made a forward pass or a training epoch 2-3x slower here, up to 18x on an Intel VM (figures in
docs/model.md, "Any machine"). Two things,
applied by the CLI before anything imports torch:

* :func:`prepare_environment` sets ``OMP_WAIT_POLICY=PASSIVE`` (idle OpenMP threads sleep) unless the
  user set it. OpenMP reads it once, when torch's runtime loads, so it must run before ``import torch``.
* :func:`use_threads` sets torch's intra-op threads: ``--threads N`` when given, else ``OMP_NUM_THREADS``
  when the user (or ``torchrun``, which sets 1) set it, else :data:`DEFAULT_THREADS` = 1, the fastest
  or within noise of it for this model on the machines measured, and never pathological.

Library use (a script, a notebook) gets torch's own defaults unless it calls these itself:

    from core_model import threads
    threads.prepare_environment()   # before the first ``import torch``
    threads.use_threads(None)       # 1 thread (or OMP_NUM_THREADS); use_threads(4) for 4

This module imports nothing heavy (no numpy, no torch at import time).
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

from .errors import InputError

DEFAULT_THREADS = 1
"""Torch intra-op threads when neither ``--threads`` nor ``OMP_NUM_THREADS`` says otherwise."""

WAIT_POLICY = "PASSIVE"
"""``OMP_WAIT_POLICY`` set before torch loads unless the user set it (idle OpenMP threads sleep, not spin)."""

MAX_THREADS = 1024
"""Largest accepted ``--threads`` (a bound against typos such as 10000)."""


def prepare_environment(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set ``OMP_WAIT_POLICY`` to :data:`WAIT_POLICY` in ``environ`` (default ``os.environ``) unless it is set.

    Returns the variables it set ({} when the user's value was kept). Effective only before torch's
    OpenMP runtime loads, i.e. before the first ``import torch`` of the process (it is also inherited by
    child processes: DataLoader workers, ``torchrun`` ranks started from here).
    """
    env = os.environ if environ is None else environ
    if env.get("OMP_WAIT_POLICY"):
        return {}
    env["OMP_WAIT_POLICY"] = WAIT_POLICY
    return {"OMP_WAIT_POLICY": WAIT_POLICY}


def torch_loaded() -> bool:
    """Whether torch is already imported in this process (then :func:`prepare_environment` comes too late)."""
    return "torch" in sys.modules


def resolve_threads(threads: int | None, environ: MutableMapping[str, str] | None = None) -> int | None:
    """The thread count to give torch: ``threads`` (checked), else None when ``OMP_NUM_THREADS`` is set
    (torch already follows it), else :data:`DEFAULT_THREADS`.

    Raises InputError ("--threads: expected an integer >= 1 and <= 1024, got 0") for a bad ``threads``.
    """
    env = os.environ if environ is None else environ
    if threads is None:
        return None if env.get("OMP_NUM_THREADS", "").strip() else DEFAULT_THREADS
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= MAX_THREADS:
        raise InputError(f"--threads: expected an integer >= 1 and <= {MAX_THREADS}, got {threads!r}")
    return threads


def use_threads(threads: int | None, environ: MutableMapping[str, str] | None = None) -> int:
    """Give torch the thread count of :func:`resolve_threads`; returns ``torch.get_num_threads()`` after.

    Imports torch (call :func:`prepare_environment` first). Sets intra-op threads only: the inter-op
    pool cannot change once torch has run work, and this model has no inter-op parallelism to gain.
    """
    n = resolve_threads(threads, environ)
    import torch

    if n is not None:
        torch.set_num_threads(n)
    return torch.get_num_threads()


def describe() -> str:
    """One line for reports: torch's threads now and the OpenMP wait policy of this process's environment."""
    import torch

    return f"{torch.get_num_threads()} torch threads, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}"
