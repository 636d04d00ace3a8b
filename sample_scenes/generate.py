"""Generate a dataset of synthetic scenes in parallel, resumable and shardable.

Scene ``index`` is written to ``OUT/scene_{index:06d}`` and depends only on (seed, index), so the output
is byte-identical whatever the worker count or shard split. Complete scenes (``scene.json`` present) are
skipped; each scene is written to a temporary folder and renamed (``core_model.scene.save_scene``).
``dataset.json`` lists the train/val/test splits (a deterministic permutation of the indices from the seed)
of the scenes present, the generator settings and counts.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from core_model.dataset import DATASET_FILE, save_dataset_index
from core_model.scene import SCENE_FILE, save_scene

from .clevr import ClevrParams, generate_clevr_scene
from .common import Rendered, params_dict, scene_rng
from .lego import LegoParams, generate_lego_scene

KINDS = ("clevr", "lego")
SPLIT_FRACTIONS = (0.8, 0.04, 0.16)  # the paper: ~10K train, 500 val, 2000 test


def scene_name(index: int) -> str:
    return f"scene_{index:06d}"


def make_params(kind: str, **overrides) -> ClevrParams | LegoParams:
    """Default parameters of ``kind`` with ``overrides`` (None values ignored)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    base = ClevrParams() if kind == "clevr" else LegoParams()
    names = {f.name for f in fields(base)}
    unknown = set(overrides) - names
    if unknown:
        raise ValueError(f"unknown {kind} parameter(s): {', '.join(sorted(unknown))}")
    out = replace(base, **{k: v for k, v in overrides.items() if v is not None})
    if not 1 <= out.min_bricks <= out.max_bricks:
        raise ValueError(f"need 1 <= min_bricks <= max_bricks, got {out.min_bricks}..{out.max_bricks}")
    if not 1 <= out.views <= 8:
        raise ValueError(f"views must be 1..8, got {out.views}")
    if out.image_size < 16:
        raise ValueError(f"image_size must be at least 16, got {out.image_size}")
    return out


def generate_scene(kind: str, seed: int, index: int, params, world=None) -> Rendered:
    """Scene ``index`` of the dataset ``(kind, seed, params)`` (not written)."""
    rng = scene_rng(seed, index)
    src = {"seed": int(seed), "index": int(index)}
    gen = generate_clevr_scene if kind == "clevr" else generate_lego_scene
    return gen(rng, params, world=world, source=src)


def splits_for(count: int, seed: int) -> dict[str, list[int]]:
    """Deterministic train/val/test split of ``range(count)`` (fractions 0.8 / 0.04 / 0.16)."""
    perm = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5B117])).permutation(count)
    n_val = int(round(count * SPLIT_FRACTIONS[1]))
    n_test = int(round(count * SPLIT_FRACTIONS[2]))
    if count >= 3:
        n_val, n_test = max(n_val, 1), max(n_test, 1)
    val, test, train = perm[:n_val], perm[n_val:n_val + n_test], perm[n_val + n_test:]
    return {"train": sorted(map(int, train)), "val": sorted(map(int, val)), "test": sorted(map(int, test))}


# --------------------------------------------------------------------------- workers

_WORKER: dict = {}


def _init_worker(kind: str, seed: int, params, out: str) -> None:
    from core_model.library import load_library

    from core_model.sim.world import BrickWorld

    _WORKER.update(kind=kind, seed=seed, params=params, out=Path(out))
    _WORKER["world"] = BrickWorld(load_library(kind), **({"time_step": params.playback.time_step} if kind == "clevr" else {}))


def _work(index: int) -> tuple[int, dict]:
    w = _WORKER
    r = generate_scene(w["kind"], w["seed"], index, w["params"], world=w["world"])
    save_scene(r.scene, w["out"] / scene_name(index), images=r.images, masks=r.masks)
    return index, {"bricks": len(r.scene.bricks), **r.timings}


def parse_shard(shard: str | tuple[int, int] | None) -> tuple[int, int]:
    """``"I/N"`` (I in 0..N-1) -> (I, N); None -> (0, 1)."""
    if shard is None:
        return 0, 1
    if isinstance(shard, tuple):
        i, n = shard
    else:
        try:
            i, n = (int(x) for x in str(shard).split("/"))
        except ValueError:
            raise ValueError(f"--shard must look like I/N (e.g. 0/4), got {shard!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"--shard I/N needs N >= 1 and 0 <= I < N, got {i}/{n}")
    return i, n


@dataclass
class GenerateResult:
    """What a :func:`generate_dataset` run did. ``bricks``: brick count per scene index generated in this run;
    ``short``: brick count per scene name, for every scene of the dataset (this run's and earlier ones) with
    fewer bricks than ``min_bricks`` asked (the generator ran out of placements; see ``short_warning``)."""

    out: Path
    generated: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    bricks: dict[int, int] = field(default_factory=dict)
    short: dict[str, int] = field(default_factory=dict)
    min_bricks: int = 1

    def short_warning(self) -> str:
        """One line on the scenes short of ``min_bricks`` ("" when none)."""
        if not self.short:
            return ""
        n = sum(1 for _ in self.out.glob("scene_*/" + SCENE_FILE))
        return (f"warning: {len(self.short)} of {n} scene(s) have fewer bricks than --min-bricks {self.min_bricks} "
                f"(fewest {min(self.short.values())}, e.g. {min(self.short)}): the generator ran out of room or "
                f"placement attempts; dataset.json: generator.short_of_min_bricks")


def generate_dataset(kind: str, count: int, out: str | os.PathLike, *, seed: int = 0, workers: int = 1,
                     shard: str | tuple[int, int] | None = None, splits: str | None = None, progress: bool = True,
                     **overrides) -> GenerateResult:
    """Generate scenes ``0..count-1`` (those of the shard) into ``out`` and (re)write ``dataset.json``.

    ``overrides`` are generator parameters (``image_size``, ``views``, ``min_bricks``, ``max_bricks``, ...;
    see :class:`ClevrParams`, :class:`LegoParams`). ``workers`` processes share the work; output does not
    depend on it. Scenes already complete in ``out`` are skipped. ``splits`` (e.g. ``"val,test"``) generates only
    the scenes of those splits of the ``count``-scene dataset (the same scenes, byte for byte, as a full run
    writes), so a held-out split can be rebuilt without its training scenes; ``None`` or ``"all"``: every scene.
    """
    if count < 1:
        raise ValueError(f"--count must be at least 1, got {count}")
    params = make_params(kind, **overrides)
    si, sn = parse_shard(shard)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, kind, seed, params)
    wanted = set(range(count)) if splits in (None, "", "all") else _split_indices(count, seed, splits)
    mine = [i for i in range(count) if i % sn == si and i in wanted]
    todo = [i for i in mine if not (out / scene_name(i) / SCENE_FILE).exists()]
    res = GenerateResult(out, skipped=[i for i in mine if i not in set(todo)])
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(mine), initial=len(res.skipped), desc=f"generate {kind}", unit="scene")
    totals: dict = {}
    try:
        if workers <= 1 or len(todo) <= 1:
            _init_worker(kind, seed, params, str(out))
            it = map(_work, todo)
            for index, t in it:
                _account(res, totals, index, t, bar)
            _WORKER["world"].close()
        else:
            ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
            with ctx.Pool(workers, initializer=_init_worker, initargs=(kind, seed, params, str(out))) as pool:
                for index, t in pool.imap_unordered(_work, todo, chunksize=1):
                    _account(res, totals, index, t, bar)
    finally:
        if bar is not None:
            bar.close()
    res.timings = totals
    res.min_bricks = params.min_bricks
    write_index(out, kind, count, seed, params, (si, sn), bricks=res.bricks, short=res.short)
    return res


def _split_indices(count: int, seed: int, splits: str) -> set[int]:
    """The scene indices of the named splits (comma-separated names among train, val, test)."""
    table = splits_for(count, seed)
    names = [n.strip() for n in str(splits).split(",") if n.strip()]
    bad = [n for n in names if n not in table]
    if bad or not names:
        raise ValueError(f"--splits must name splits among {', '.join(table)} (comma-separated) or 'all', got {splits!r}")
    return {i for n in names for i in table[n]}


def _account(res: GenerateResult, totals: dict, index: int, t: dict, bar) -> None:
    res.generated.append(index)
    res.bricks[index] = int(t["bricks"])
    for k, v in t.items():
        totals[k] = totals.get(k, 0.0) + v
    if bar is not None:
        bar.update(1)


def _settings(kind: str, seed: int, params) -> dict:
    return {"kind": kind, "seed": int(seed), "parameters": params_dict(params)}


def _check_settings(out: Path, kind: str, seed: int, params) -> None:
    """Refuse to resume into a dataset made with other settings (the scenes would not match)."""
    import json

    f = out / DATASET_FILE
    if not f.exists():
        return
    try:
        old = json.loads(f.read_text()).get("generator", {})
    except (ValueError, AttributeError):
        return
    new = _settings(kind, seed, params)
    for key in ("kind", "seed", "parameters"):
        if key in old and old[key] != new[key]:
            raise ValueError(f"{f}: generator.{key} differs from this run's; use another --out or the same settings")


def write_index(out: Path, kind: str, count: int, seed: int, params, shard: tuple[int, int] = (0, 1), *,
                bricks: dict[int, int] | None = None, short: dict[str, int] | None = None) -> Path:
    """(Re)write ``dataset.json`` listing the complete scenes of ``range(count)`` by split.

    ``generator.short_of_min_bricks`` counts the scenes with fewer bricks than ``params.min_bricks``
    (``generator.fewest_bricks``: the smallest count). ``bricks`` gives the counts known from this run (by
    index); the other scenes' ``scene.json`` are read. ``short`` (name -> bricks) is filled in when given.
    """
    present = {i for i in range(count) if (out / scene_name(i) / SCENE_FILE).exists()}
    splits = {k: [scene_name(i) for i in v if i in present] for k, v in splits_for(count, seed).items()}
    counts = {"scenes": len(present), "requested": count, **{k: len(v) for k, v in splits.items()}}
    known = bricks or {}
    found = {i: n for i in sorted(present) if (n := known[i] if i in known else _bricks_in(out / scene_name(i))) is not None}
    low = {scene_name(i): n for i, n in found.items() if n < params.min_bricks}
    if short is not None:
        short.update(low)
    gen = {**_settings(kind, seed, params), "count": count, "shard": f"{shard[0]}/{shard[1]}",
           "split_fractions": list(SPLIT_FRACTIONS), "short_of_min_bricks": len(low),
           "fewest_bricks": min(found.values()) if found else None}
    return save_dataset_index(out, library=kind, splits=splits, generator=gen, counts=counts)


def _bricks_in(scene_dir: Path) -> int | None:
    """The number of bricks ``scene_dir/scene.json`` lists (None when it cannot be read)."""
    import json

    try:
        return len(json.loads((scene_dir / SCENE_FILE).read_text(encoding="utf-8"))["bricks"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
