"""Checkpoints: save, load, and run a trained Neural Assembler.

    from core_model.checkpoint import load_model, save_checkpoint, bundled_checkpoint_path
    lm = load_model("runs/a/last.pt")        # or load_model() for the bundled default
    raw = lm.run(scene)                      # -> core_model.prediction.RawOutputs
    raws = lm.run_batch(scenes)

A checkpoint is a ``torch.save`` dict, loaded with ``weights_only=True`` (plain tensors and types only)::

    format: "neural-assembler-checkpoint", version: 1
    model_config: ModelConfig.to_dict()    state_dict: weights (float16 when saved with half=True)
    epoch: int    meta: {library, git_commit, data_seed, metrics, ...}
    optimizer / scheduler: state dicts (training checkpoints only)

Any missing, corrupt or incompatible file raises :class:`CheckpointError`, one line naming the file.
"""

from __future__ import annotations

import io
import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .config import ModelConfig
from .errors import InputError
from .io import UnreadableFileError, atomic_write_bytes, regular_file
from .library import BrickLibrary, LibraryError, load_library
from .prediction import RawOutputs

CHECKPOINT_FORMAT = "neural-assembler-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINTS_DIR = Path(__file__).resolve().parent / "checkpoints"


class CheckpointError(InputError):
    """A checkpoint file is missing, corrupt or does not fit this code; one line naming the file."""


def bundled_checkpoint_path(library: str = "clevr") -> Path:
    """The shipped checkpoint for a bundled library: core_model/checkpoints/<library>_small.pt."""
    return CHECKPOINTS_DIR / f"{library}_small.pt"


def git_commit(repo: str | os.PathLike | None = None) -> str:
    """The current git commit of the code (hex), or "unknown" outside a checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo or Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return model.module if hasattr(model, "module") else model


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, model_config: ModelConfig, *, optimizer=None,
                    scheduler=None, epoch: int, meta: dict, half: bool = False) -> Path:
    """Write a checkpoint atomically. ``half`` stores floating weights as float16 (for shipped files)."""
    state = _unwrap(model).state_dict()
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    obj = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "model_config": model_config.to_dict(),
           "state_dict": {k: v.detach().cpu().contiguous() for k, v in state.items()}, "epoch": int(epoch),
           "meta": dict(meta)}
    if optimizer is not None:
        obj["optimizer"] = optimizer.state_dict()
    if scheduler is not None:
        obj["scheduler"] = scheduler.state_dict()
    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(path, buf.getvalue())


def read_checkpoint(path: str | os.PathLike) -> dict:
    """The checkpoint dict, checked for format and config; raises CheckpointError."""
    p = Path(path)
    try:
        regular_file(p)  # a folder, /dev/zero or a pipe is refused before torch opens it
    except UnreadableFileError as e:
        raise CheckpointError(f"{p}: checkpoint {e.reason}") from None
    if p.stat().st_size == 0:
        raise CheckpointError(f"{p}: not a readable checkpoint (the file is empty)")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is one line
        first = (str(e).strip().splitlines() or [""])[0][:120]
        raise CheckpointError(f"{p}: not a readable checkpoint ({type(e).__name__}{': ' + first if first else ''})") from None
    if not isinstance(obj, dict) or obj.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{p}: format: not a Neural Assembler checkpoint")
    if obj.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{p}: version: {obj.get('version')!r:.40} is not supported (expected {CHECKPOINT_VERSION})")
    for key in ("model_config", "state_dict", "epoch", "meta"):
        if key not in obj:
            raise CheckpointError(f"{p}: {key}: missing")
    _check_types(obj, p)
    try:
        obj["config"] = ModelConfig.from_dict(obj["model_config"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{p}: model_config: {e}") from None
    return obj


def _check_types(obj: dict, p: Path) -> None:
    """CheckpointError unless every top-level field has its type (see the module docstring)."""
    state = obj["state_dict"]
    if not isinstance(state, dict):
        raise CheckpointError(f"{p}: state_dict: expected a dict of tensors, got {type(state).__name__}")
    for k, v in state.items():
        if not isinstance(k, str) or not isinstance(v, torch.Tensor):
            raise CheckpointError(f"{p}: state_dict: {k!r:.60}: expected a named tensor, got {type(v).__name__}")
    epoch = obj["epoch"]
    if not isinstance(epoch, int) or isinstance(epoch, bool) or epoch < 0:
        raise CheckpointError(f"{p}: epoch: expected an integer >= 0, got {epoch!r:.40}")
    meta = obj["meta"]
    if not isinstance(meta, dict):
        raise CheckpointError(f"{p}: meta: expected a dict, got {type(meta).__name__}")
    if not isinstance(meta.get("library", "clevr"), str):
        raise CheckpointError(f"{p}: meta.library: expected a library name, got {meta['library']!r:.40}")
    for key in ("optimizer", "scheduler"):
        if key in obj and not isinstance(obj[key], dict):
            raise CheckpointError(f"{p}: {key}: expected a state dict, got {type(obj[key]).__name__}")


#: Tensors older checkpoints hold that the model no longer creates because no loss reached them
#: (DistributedDataParallel refuses unused parameters): CLIP's joint-embedding projection, and the small
#: CNN's global head in a no-consensus model. Dropped on load only when the model lacks them.
RETIRED_KEYS = frozenset({"backbone.vit.proj", "backbone.global_proj.weight", "backbone.global_proj.bias"})


def build_model(obj: dict, path: str | os.PathLike, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The checkpoint's network (:func:`build_network`) with its weights (float32), in eval mode (RETIRED_KEYS ignored)."""
    from .network.architectures import build_network

    model = build_network(obj["config"])
    own = model.state_dict()
    state = {k: v.float() if v.is_floating_point() else v for k, v in obj["state_dict"].items()
             if k in own or k not in RETIRED_KEYS}
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    bad = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or extra or bad:
        what = (f"missing {missing[0]}" if missing else f"unexpected {extra[0]}" if extra else
                f"{bad[0]} has shape {list(state[bad[0]].shape)}, expected {list(own[bad[0]].shape)}")
        n = len(missing) + len(extra) + len(bad)
        raise CheckpointError(f"{path}: state_dict: weights do not fit the model config ({what}; {n} tensor(s) differ)")
    try:
        model.load_state_dict(state)
    except RuntimeError as e:  # e.g. a tensor of another dtype kind that cannot be copied
        raise CheckpointError(f"{path}: state_dict: {(str(e).splitlines() or [''])[0][:120]}") from None
    return model.to(device).eval()


def optimizer_state_for(model: torch.nn.Module, obj: dict) -> dict:
    """The checkpoint's optimizer state dict for ``model``: entries of RETIRED_KEYS parameters the model lacks
    are removed and the others renumbered (an optimizer numbers parameters in ``model.parameters()`` order,
    which is the order of the parameters among the state-dict keys)."""
    opt, saved = obj["optimizer"], obj["state_dict"]
    own = dict(model.named_parameters())
    old = [k for k in saved if k in own or k in RETIRED_KEYS]  # the saved model's parameters, in order
    gone = {i for i, k in enumerate(old) if k not in own}
    groups = opt.get("param_groups", [])
    if not gone or sum(len(g.get("params", [])) for g in groups) != len(old):
        return opt  # nothing retired, or not this layout: load_state_dict judges it
    new = {i: i - sum(j < i for j in gone) for i in range(len(old)) if i not in gone}
    return {**opt, "state": {new[i]: v for i, v in opt.get("state", {}).items() if i in new},
            "param_groups": [{**g, "params": [new[i] for i in g["params"] if i in new]} for g in groups]}


@dataclass
class LoadedModel:
    """A model ready for inference. ``run``/``run_batch`` use every view, the first ``num_views`` or ``views``."""

    model: torch.nn.Module
    config: ModelConfig
    meta: dict
    library: BrickLibrary
    path: Path | None = None
    device: str = "cpu"
    _templates: tuple | None = field(default=None, repr=False)

    def templates(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Cached template features ((S, d), (T, d)) of the library."""
        if self._templates is None:
            from .data import library_tensors

            pts, tex = library_tensors(self.library, self.config)
            with torch.no_grad():
                self._templates = self.model.encode_templates(pts.to(self.device), tex.to(self.device))
        return self._templates

    def run(self, scene, num_views: int | None = None, views: list[int] | None = None) -> RawOutputs:
        return self.run_batch([scene], num_views, views)[0]

    @torch.no_grad()
    def run_batch(self, scenes: list, num_views: int | None = None, views: list[int] | None = None) -> list[RawOutputs]:
        """RawOutputs per scene, for views 0..K-1 (``num_views`` = K) or for the views ``views``, in that order.

        Without either, every view of the scene is used (the network does not depend on the view count:
        consensus and object features are means/sums over views), so a capture with more views than the
        model was trained with still gets a prediction for each of its views. K larger than a scene's
        views, or a bad index, raises ``core_model.predict.PredictError`` (``predict.resolve_views``).
        Pass the outputs to ``predict.predict_scene(raw, scene, library, views=...)``.
        """
        from .data import scene_images
        from .network.postprocess import to_raw_outputs
        from .predict import resolve_views

        if not scenes:
            return []
        chosen = [resolve_views(s.num_views, num_views, views, where=f"scene {s.name}") for s in scenes]
        if len({len(v) for v in chosen}) != 1:  # scenes with different view counts: run one by one
            return [r for s in scenes for r in self.run_batch([s], num_views, views)]
        views = chosen
        for s in scenes:
            if s.library != self.library.name:
                raise CheckpointError(f"{self.path}: the model was trained on library '{self.library.name}', "
                                      f"scene {s.name} uses '{s.library}'")
        images = torch.stack([scene_images(s, v, self.config.image_size) for s, v in zip(scenes, views)]).to(self.device)
        if self.config.architecture == "detr3d":  # DETR3D reads the cameras, not the library's templates
            from .network.detr3d_io import CAMERA_KEYS, camera_tensors, detr3d_raw_outputs

            cams = [camera_tensors([s.cameras[k] for k in v]) for s, v in zip(scenes, views)]
            out = self.model(images, *(torch.stack([c[key] for c in cams]).to(self.device) for key in CAMERA_KEYS))
            return detr3d_raw_outputs({k: v.cpu() for k, v in out.items()}, scenes, views, self.library)
        out = self.model(images, self.templates())
        out = {k: v.cpu() for k, v in out.items()}
        sizes = [[(s.cameras[k].width, s.cameras[k].height) for k in v] for s, v in zip(scenes, views)]
        return to_raw_outputs(out, sizes)


def inference_device(name: str) -> str:
    """``name`` ("cpu", "cuda", "cuda:1", "mps", or "auto" = cuda when available, else cpu, as ``train``)
    checked: CheckpointError (one line) for a name torch does not know or a device this machine lacks."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError):
        raise CheckpointError(f"device: {name!r} is not a torch device (cpu, cuda, cuda:N, mps)") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise CheckpointError(f"device: {name} requested but no CUDA GPU is available (use --device cpu)")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise CheckpointError(f"device: {name}: this machine has {torch.cuda.device_count()} CUDA GPU(s)")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise CheckpointError(f"device: {name} requested but MPS is not available (use --device cpu)")
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise CheckpointError(f"device: {name!r}: only cpu, cuda[:N] and mps are supported")
    return str(dev)


def load_model(path: str | os.PathLike | None = None, device: str = "cpu", library: str = "clevr") -> LoadedModel:
    """Load a checkpoint for inference (None = the bundled checkpoint of ``library``). Raises CheckpointError."""
    p = Path(path) if path is not None else bundled_checkpoint_path(library)
    if path is None and not p.exists():
        raise CheckpointError(f"{p}: no bundled checkpoint for library '{library}' yet; train one with 'neural-assembler train' "
                              "and pass --checkpoint")
    obj = read_checkpoint(p)
    meta = dict(obj["meta"])
    lib_name = meta.get("library", "clevr")
    try:
        library = load_library(lib_name)
    except (LibraryError, FileNotFoundError, OSError) as e:
        raise CheckpointError(f"{p}: meta.library: cannot load library {lib_name!r} ({e})") from None
    device = inference_device(str(device))
    model = build_model(obj, p, device)
    meta.setdefault("epoch", obj["epoch"])
    return LoadedModel(model=model, config=obj["config"], meta=meta, library=library, path=p, device=str(device))


def load_model_for_data(path: str | os.PathLike | None, data: str | os.PathLike, split: str | None = None,
                        device: str = "cpu") -> LoadedModel:
    """``load_model(path)``; without a path, the bundled checkpoint of the library the data's scenes use."""
    if path is not None:
        return load_model(path, device)
    from .dataset import scene_dirs
    from .scene import read_scene_json

    dirs = scene_dirs(data, split)
    raw, _ = read_scene_json(dirs[0] / "scene.json") if dirs else ({}, [])
    library = raw.get("library") if isinstance(raw, dict) else None
    return load_model(None, device, library=library if isinstance(library, str) and library else "clevr")
