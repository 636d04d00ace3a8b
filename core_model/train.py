"""Training loop: AdamW, lr x decay per epoch, checkpoints each epoch, resume, JSON log, validation.

    from core_model.train import TrainConfig, train
    summary = train(TrainConfig(data="data/clevr", config="small", epochs=10, out="runs/a"))

Distributed: launched by ``torchrun --nproc-per-node P -m core_model.train ...`` or
``torchrun ... $(which neural-assembler) train ...``, the loop wraps the model in
DistributedDataParallel (gloo on CPU, nccl on GPU) and shards the scenes with a DistributedSampler;
rank 0 validates and writes checkpoints and the log. See docs/model.md.

Files in ``out``: ``last.pt`` (every epoch, with optimizer and scheduler: resume from it),
``epoch_XXX.pt`` when ``keep_every_epoch``, ``model.pt`` at the end (weights only, float16: the file to
ship or predict with), ``log.json`` (config, per-epoch losses, validation losses and metrics, timing).
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field, fields
from functools import partial
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from .checkpoint import LoadedModel, git_commit, inference_device, optimizer_state_for, read_checkpoint, save_checkpoint
from .config import ModelConfig, preset
from .data import library_tensors
from .dataset import load_dataset
from .errors import InputError
from .io import atomic_write_json, is_json_int, is_json_number
from .prediction import DEFAULT_THRESHOLD
from .scene import is_scene_dir, load_scene


@dataclass
class TrainConfig:
    data: Path
    """Dataset folder (dataset.json + scene folders) or a folder of scene folders."""
    config: str = "small"
    """Model preset: small | paper | tiny | detr3d (the paper's DETR3D baseline) (ignored with --resume: the
    checkpoint's config is used)."""
    epochs: int = 10
    """Total number of epochs (a resumed run continues up to this number)."""
    batch_size: int = 8
    lr: float = 5e-4
    weight_decay: float = 1e-3
    lr_decay: float = 0.8
    """Learning rate factor applied after every epoch."""
    out: Path = Path("runs/train")
    """Run folder: checkpoints and log.json."""
    resume: Path | None = None
    """Checkpoint to continue from (weights, optimizer, scheduler, epoch count)."""
    init_from: Path | None = None
    """Start a new run (epoch 0, fresh optimizer and schedule, the --config preset) from this checkpoint's
    weights: tensors with the same name and shape are copied, the others keep their fresh initialisation
    and are listed in log.json (for a model that gained a module since the checkpoint was trained)."""
    head_weight: float | None = None
    """Loss weight of the rotation, shape and texture terms (gamma 1-3; the paper and the presets: 0.1).
    Ignored with --resume (the checkpoint's config is used)."""
    max_scenes: int | None = None
    """Use at most this many training scenes."""
    max_minutes: float | None = None
    """Stop (and checkpoint) after this many minutes of training."""
    train_split: str = "train"
    """Split for training; 'all' when the dataset has no such split."""
    val_split: str = "val"
    """Split for validation; skipped when the dataset has no such split."""
    max_val_scenes: int | None = 64
    """Validate on at most this many scenes of --val-split (0: no validation)."""
    seed: int = 0
    augment: bool = True
    """Random view subsets and colour jitter during training."""
    jitter: float = 0.2
    workers: int = 0
    backbone_weights: Path | None = None
    """CLIP ViT-B/16 weight file (OpenAI format) for the vit-b16 backbone (--config paper needs it, or
    --random-backbone)."""
    random_backbone: bool = False
    """--config paper without --backbone-weights: train the ViT-B/16 from random weights, not the paper's
    CLIP start (warned on stderr and in log.json; the checkpoint's meta says random_backbone: true)."""
    num_views: int | None = None
    """Ablation: K views per scene (2, 3 or 4)."""
    no_consensus: bool = False
    """Ablation: switch off the scene consensus."""
    no_pixel_cues: bool = False
    """Ablation: no PixelCues (the model as it was before them; docs/model.md)."""
    order_head: str | None = None
    """Ablation: gcn (the paper's relation GCN) | lstm: BiLSTM edge head over query slots (not the paper's
    sequence LSTM; docs/model.md)."""
    num_queries: int | None = None
    grad_clip: float = 1.0
    threshold: float = DEFAULT_THRESHOLD
    """Confidence threshold for the validation metrics."""
    keep_every_epoch: bool = False
    half: bool = False
    """Store checkpoint weights as float16 (smaller files)."""
    progress: bool = True
    device: str = "auto"
    """auto | cpu | cuda."""
    extra_meta: dict = field(default_factory=dict)


class TrainError(InputError):
    """A mistake in the training arguments; one line."""


#: (name, minimum, maximum, minimum allowed?) of the numeric TrainConfig arguments checked before training;
#: None stands for "no limit" (NaN fails every comparison, so it is refused too).
_ARG_BOUNDS = (
    ("epochs", 1, 100000, True), ("batch_size", 1, 4096, True), ("lr", 0.0, 10.0, False),
    ("weight_decay", 0.0, 10.0, True), ("lr_decay", 0.0, 1.0, False), ("max_scenes", 1, None, True),
    ("max_minutes", 0.0, None, False), ("max_val_scenes", 0, None, True), ("jitter", 0.0, 1.0, True),
    ("workers", 0, 256, True), ("grad_clip", 0.0, None, True), ("threshold", 0.0, 1.0, True),
    ("num_views", 1, 64, True), ("num_queries", 1, 256, True), ("head_weight", 0.0, None, True),
)


_TRAIN_TYPES = {f.name: str(f.type) for f in fields(TrainConfig)}


def check_args(tc: TrainConfig) -> None:
    """TrainError "--name: expected ..." for a numeric argument of the wrong type or out of range (NaN too)."""
    for name, lo, hi, lo_ok in _ARG_BOUNDS:
        v = getattr(tc, name)
        if v is None and "None" in _TRAIN_TYPES[name]:  # an optional argument left out
            continue
        integer = isinstance(lo, int)
        ok = is_json_int(v) if integer else is_json_number(v)  # no bools; numbers finite (NaN, inf refused)
        if not (ok and (v >= lo if lo_ok else v > lo) and (hi is None or v <= hi)):
            kind = "an integer" if integer else "a finite number"
            rng = f"{'>=' if lo_ok else '>'} {lo}" + (f" and <= {hi}" if hi is not None else "")
            raise TrainError(f"--{name.replace('_', '-')}: expected {kind} {rng}, got {v!r}")
    if Path(tc.out).exists() and not Path(tc.out).is_dir():
        raise TrainError(f"{tc.out}: --out: is a file; give the run folder (checkpoints and log.json go there)")


def _dist_info() -> tuple[bool, int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return world > 1, int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def _device(name: str, local_rank: int) -> torch.device:
    """The run's device, checked as predict/evaluate check theirs (``checkpoint.inference_device``); a bare
    ``cuda`` under torchrun is this rank's GPU."""
    dev = torch.device(inference_device(name))
    if dev.type == "cuda" and dev.index is None:
        return torch.device("cuda", local_rank)
    return dev


def _model_config(tc: TrainConfig, resumed: dict | None) -> ModelConfig:
    if resumed is not None:
        return resumed["config"]
    over = {}
    if tc.num_views is not None:
        over["num_views"] = tc.num_views
    if tc.no_consensus:
        over["use_consensus"] = False
    if tc.no_pixel_cues:
        over["pixel_cues"] = False
    if tc.order_head is not None:
        over["order_head"] = tc.order_head
    if tc.num_queries is not None:
        over["num_queries"] = tc.num_queries
    if tc.head_weight is not None:
        if not tc.head_weight >= 0:
            raise TrainError(f"head_weight: must be >= 0, got {tc.head_weight}")
        over.update(gamma_rotation=tc.head_weight, gamma_shape=tc.head_weight, gamma_texture=tc.head_weight)
    try:
        return preset(tc.config, **over)
    except ValueError as e:
        raise TrainError(str(e)) from None


def init_from_weights(model: torch.nn.Module, state: dict) -> list[str]:
    """Copy the tensors of ``state`` whose name and shape match the model's; return the names left fresh."""
    own = model.state_dict()
    fit = {k: v.to(own[k].dtype) for k, v in state.items() if k in own and tuple(v.shape) == tuple(own[k].shape)}
    model.load_state_dict(fit, strict=False)
    return sorted(k for k in own if k not in fit)


RANDOM_BACKBONE_WARNING = ("WARNING: the vit-b16 backbone starts from random weights (--random-backbone), not from the "
                           "paper's CLIP ViT-B/16: figures from this run are not the paper's setting")


def backbone_source(tc: TrainConfig, cfg: ModelConfig, prior: dict | None = None, fresh: list[str] | None = None) -> dict:
    """Meta entries saying where a vit-b16 backbone's weights come from: ``backbone_weights`` (the CLIP file,
    or None) and ``random_backbone``; {} for the small CNN (trained from scratch by design).

    ``prior`` is the --resume or --init-from checkpoint and ``fresh`` the tensors it did not fill: a backbone
    copied from ``prior`` keeps ``prior``'s record. TrainError when a ViT would start from random weights
    without --random-backbone (or with both --random-backbone and --backbone-weights).
    """
    if cfg.backbone != "vit-b16":
        if tc.random_backbone:
            raise TrainError("--random-backbone: applies to the vit-b16 backbone (--config paper) only")
        return {}
    if tc.random_backbone and tc.backbone_weights is not None:
        raise TrainError("--random-backbone: give it or --backbone-weights, not both")
    if prior is not None and not any(k.startswith("backbone.") for k in fresh or []):
        return {k: prior["meta"][k] for k in ("backbone_weights", "random_backbone") if k in prior["meta"]}
    if tc.backbone_weights is None and not tc.random_backbone:
        raise TrainError("--backbone-weights: the vit-b16 backbone (--config paper) starts from a CLIP ViT-B/16 "
                         "weight file; give one, or --random-backbone to train it from random weights")
    return {"backbone_weights": None if tc.backbone_weights is None else str(tc.backbone_weights),
            "random_backbone": tc.random_backbone}


def _splits(data: Path, tc: TrainConfig) -> tuple[str, str | None]:
    if is_scene_dir(data):
        return "all", None
    ds = load_dataset(data)
    train_split = tc.train_split if tc.train_split in ds.splits or tc.train_split == "all" else "all"
    val_split = tc.val_split if tc.val_split in ds.splits else None
    return train_split, val_split


def _data_seed(data: Path):
    if is_scene_dir(data):
        return load_scene(data).source.get("seed")
    return load_dataset(data).generator.get("seed")


def _mean(d: dict[str, list[float]]) -> dict[str, float]:
    return {k: float(np.mean(v)) for k, v in d.items() if v}


@torch.no_grad()
def validation_losses(model, criterion, loader, points, textures, device) -> dict[str, float]:
    from .network.architectures import forward_batch

    model.eval()
    acc: dict[str, list[float]] = {}
    for batch in loader:
        batch = {k: v.to(device) for k, v in batch.items()}
        out = forward_batch(model, batch, points, textures)
        for k, v in criterion(out, batch).items():
            acc.setdefault(k, []).append(float(v))
    return _mean(acc)


def validation_metrics(model, cfg: ModelConfig, library, paths: list[Path], threshold: float, device) -> tuple[dict | None, str]:
    """The paper's metrics on the validation scenes when core_model.predict/metrics exist; (metrics, note).

    Scored on the views the run trains with: the first ``cfg.num_views`` of each scene (as the validation
    losses), so a 2-view run's metrics are 2-view figures (``predict.scene_views``).
    """
    try:
        from .metrics import evaluate_predictions
        from .predict import predict_scene, resolve_views, scene_views
    except ImportError as e:
        return None, f"metrics skipped: {e}"
    try:
        lm = LoadedModel(model=model, config=cfg, meta={}, library=library, device=str(device))
        scenes = [load_scene(p) for p in paths]
        scenes = [scene_views(s, resolve_views(s.num_views, cfg.num_views, where=str(s.path))) for s in scenes]
        preds = []
        for i in range(0, len(scenes), 8):
            chunk = scenes[i: i + 8]
            preds += [predict_scene(r, s, library, threshold=threshold) for r, s in zip(lm.run_batch(chunk), chunk)]
        res = evaluate_predictions(preds, scenes, library)
        return {k: v for k, v in dict(res).items() if isinstance(v, (int, float, list))}, ""
    except Exception as e:  # noqa: BLE001 - a failing metric must not lose the training run
        return None, f"metrics failed: {type(e).__name__}: {e}"


def train(tc: TrainConfig) -> dict:
    """Run training; returns the summary written to ``out/log.json``."""
    from tqdm import tqdm

    from .network.architectures import architecture_parts, build_network, forward_batch

    check_args(tc)
    distributed, rank, world, local_rank = _dist_info()
    warnings.filterwarnings("ignore", message="Grad strides do not match bucket view strides")  # 1x1 convs, harmless
    device = _device(tc.device, local_rank)
    if distributed and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    main = rank == 0
    data = Path(tc.data)
    if tc.resume is not None and tc.init_from is not None:
        raise TrainError("give --resume (continue a run) or --init-from (start a new run from weights), not both")
    resumed = read_checkpoint(tc.resume) if tc.resume is not None else None
    initial = read_checkpoint(tc.init_from) if tc.init_from is not None else None
    cfg = _model_config(tc, resumed)
    source = backbone_source(tc, cfg, resumed, []) if initial is None else {}  # --init-from: once its copy is known
    train_split, val_split = _splits(data, tc)
    torch.manual_seed(tc.seed)

    dataset_cls, collate_fn, build_criterion = architecture_parts(cfg)
    train_ds = dataset_cls(data, cfg, split=train_split, augment=tc.augment, jitter=tc.jitter,
                            max_scenes=tc.max_scenes, seed=tc.seed)
    library = train_ds.library
    val_ds = (dataset_cls(data, cfg, split=val_split, library=library, max_scenes=tc.max_val_scenes)
              if val_split and tc.max_val_scenes != 0 else None)
    coll = partial(collate_fn, num_queries=cfg.num_queries)
    if distributed:
        sampler = torch.utils.data.DistributedSampler(train_ds, num_replicas=world, rank=rank, shuffle=True, seed=tc.seed)
    else:
        sampler = torch.utils.data.RandomSampler(train_ds, generator=torch.Generator().manual_seed(tc.seed))
    loader = torch.utils.data.DataLoader(train_ds, batch_size=tc.batch_size, sampler=sampler, collate_fn=coll,
                                         num_workers=tc.workers)
    val_loader = (torch.utils.data.DataLoader(val_ds, batch_size=tc.batch_size, collate_fn=coll, num_workers=tc.workers)
                  if val_ds is not None else None)

    if resumed is None:  # size the learned class weights of the shape / texture heads to the library
        cfg = cfg.replace(num_shapes=len(library.shapes), num_textures=len(library.textures))
    model = build_network(cfg, backbone_weights=tc.backbone_weights if resumed is None else None).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=tc.lr_decay)
    start_epoch, history = 0, []
    if resumed is not None:
        from .checkpoint import build_model

        model.load_state_dict(build_model(resumed, tc.resume).state_dict())
        if "optimizer" in resumed:
            optimizer.load_state_dict(optimizer_state_for(model, resumed))
        if "scheduler" in resumed:
            scheduler.load_state_dict(resumed["scheduler"])
        start_epoch = int(resumed["epoch"])
        history = list(resumed["meta"].get("history", []))
    init_meta = {"init_from": resumed["meta"]["init_from"]} if resumed is not None and "init_from" in resumed["meta"] else {}
    if initial is not None:
        fresh = init_from_weights(model, initial["state_dict"])
        init_meta = {"init_from": {"path": str(tc.init_from), "epoch": int(initial["epoch"]),
                                   "git_commit": initial["meta"].get("git_commit"),
                                   "history": initial["meta"].get("history", []), "fresh_tensors": fresh}}
        source = backbone_source(tc, cfg, initial, fresh)
    net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None) \
        if distributed else model
    criterion = build_criterion(cfg)
    points, textures = (t.to(device) for t in library_tensors(library, cfg))

    out = Path(tc.out)
    if main:
        out.mkdir(parents=True, exist_ok=True)
    meta = {"library": library.name, "git_commit": git_commit(), "data": str(data), "data_seed": _data_seed(data),
            "train_seed": tc.seed, "train_scenes": len(train_ds), "world_size": world, **source, **init_meta,
            **tc.extra_meta}
    log = {"train_config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(tc).items()},
           "model_config": cfg.to_dict(), "meta": meta, "epochs": history, "status": "running"}
    if source.get("random_backbone"):
        log["warnings"] = [RANDOM_BACKBONE_WARNING]
        if main:
            print(RANDOM_BACKBONE_WARNING, file=sys.stderr, flush=True)
    t_start = time.time()
    stop = False
    for epoch in range(start_epoch, tc.epochs):
        net.train()
        train_ds.set_epoch(epoch)
        if distributed:
            sampler.set_epoch(epoch)
        acc: dict[str, list[float]] = {}
        t_epoch = time.time()
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{tc.epochs}", disable=not (main and tc.progress), leave=False)
        steps = 0
        for batch in bar:
            batch = {k: v.to(device) for k, v in batch.items()}
            outputs = forward_batch(net, batch, points, textures)
            losses = criterion(outputs, batch)
            optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            if tc.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            optimizer.step()
            steps += 1
            for k, v in losses.items():
                acc.setdefault(k, []).append(float(v.detach()))
            bar.set_postfix({k: f"{np.mean(acc[k][-20:]):.3f}" for k in ("loss", "keypoint", "mask", "graph") if k in acc})
            if tc.max_minutes is not None:
                flag = torch.tensor(float(time.time() - t_start > tc.max_minutes * 60), device=device)
                if distributed:  # all ranks stop at the same step
                    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                if flag.item() > 0:
                    stop = True
                    break
        lr = optimizer.param_groups[0]["lr"]
        scheduler.step()
        record = {"epoch": epoch + 1, "lr": lr, "steps": steps, "train": _mean(acc),
                  "seconds": round(time.time() - t_epoch, 2)}
        if stop and steps < len(loader):
            record["partial"] = True  # cut by max_minutes: counted as an epoch, marked partial
        if main:
            if val_loader is not None:
                record["val"] = validation_losses(model, criterion, val_loader, points, textures, device)
                metrics, note = validation_metrics(model, cfg, library, val_ds.paths, tc.threshold, device)
                record["metrics"] = metrics
                if note:
                    record["note"] = note
                    tqdm.write(note) if tc.progress else None
            history.append(record)
            meta_e = {**meta, "epoch": epoch + 1, "metrics": record.get("metrics"), "val_losses": record.get("val"),
                      "history": history}
            save_checkpoint(out / "last.pt", model, cfg, optimizer=optimizer, scheduler=scheduler, epoch=epoch + 1,
                            meta=meta_e, half=tc.half)
            if tc.keep_every_epoch:
                save_checkpoint(out / f"epoch_{epoch + 1:03d}.pt", model, cfg, epoch=epoch + 1, meta=meta_e, half=tc.half)
            log["epochs"] = history
            atomic_write_json(out / "log.json", log)
            if tc.progress:
                msg = " ".join(f"{k}={v:.3f}" for k, v in record["train"].items() if k == "loss")
                val = f" val_loss={record['val']['loss']:.3f}" if "val" in record else ""
                tqdm.write(f"epoch {epoch + 1}/{tc.epochs}: {msg}{val} ({record['seconds']:.0f} s)")
        if distributed:
            dist.barrier()
        if stop:
            break
    log["status"] = "stopped (max_minutes)" if stop else "finished"
    log["seconds"] = round(time.time() - t_start, 2)
    log["epochs"] = history
    if main:
        if history:  # the shippable file: weights only, float16
            save_checkpoint(out / "model.pt", model, cfg, epoch=history[-1]["epoch"],
                            meta={**meta, "epoch": history[-1]["epoch"], "metrics": history[-1].get("metrics"),
                                  "val_losses": history[-1].get("val"), "history": history}, half=True)
        atomic_write_json(out / "log.json", log)
    if distributed:
        dist.barrier()
    return log


def main(argv: list[str] | None = None) -> int:
    """``python -m core_model.train --data DIR ...`` (what torchrun launches); a user's mistake is one line
    on stderr (from rank 0) and exit code 2, as with ``neural-assembler train``."""
    import tyro

    tc = tyro.cli(TrainConfig, args=argv)
    try:
        train(tc)
    except InputError as e:
        if _dist_info()[1] == 0:
            print(f"core_model.train: error: {e}", file=sys.stderr)
        return 2
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
