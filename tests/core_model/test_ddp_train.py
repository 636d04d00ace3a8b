"""``train`` under DistributedDataParallel: two gloo ranks, several steps, every preset and every ablation.

DDP raises "Expected to have finished reduction in the prior iteration" at the second step when a
parameter gets no gradient (``backbone.vit.proj`` of the paper preset, ``backbone.global_proj`` without
consensus did), so each case runs 3 steps per rank (6 training scenes, batch 1), through
:func:`core_model.train.train` as ``torchrun`` launches it (RANK / WORLD_SIZE / LOCAL_RANK set). The
ranks must end with identical weights that differ from the initial ones.

The paper preset keeps its structure (vit-b16 backbone at 224 px, 4x heatmap upsampling, dropout) with
narrow widths and a one-layer, 32-wide ViT (``backbone.VIT_B16``) so that it costs what the tiny preset does.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from core_model.config import PRESETS
from tests.fixtures.painted import make_dataset

#: case -> TrainConfig arguments: every ablation option, and every preset of core_model.config.PRESETS
#: (a preset added later joins as a case of its own name).
CASES = {
    "small": dict(config="small"),
    "tiny": dict(config="tiny", max_val_scenes=1),  # also rank 0 validating while rank 1 waits
    "paper": dict(config="paper", random_backbone=True),
    "no-consensus": dict(config="tiny", no_consensus=True),
    "paper-no-consensus": dict(config="paper", random_backbone=True, no_consensus=True),
    "num-views-2": dict(config="tiny", num_views=2),
    "num-views-3": dict(config="tiny", num_views=3),
    "order-head-lstm": dict(config="tiny", order_head="lstm"),
    "no-pixel-cues": dict(config="tiny", no_pixel_cues=True),
}
CASES.update({name: dict(config=name) for name in PRESETS if name not in {kw["config"] for kw in CASES.values()}})
STEPS = 3  # per rank and case: 6 training scenes shared by 2 ranks, batch 1


def narrow_paper_preset() -> None:
    """Shrink the vit-b16 backbone and the paper preset's widths in this process (structure unchanged)."""
    from core_model import config
    from core_model.network import backbone

    backbone.VIT_B16.update(width=32, layers=1, heads=2)
    config.PRESETS["paper"] = config.PRESETS["paper"].replace(
        d_model=32, nheads=2, dim_feedforward=64, num_queries=8, texture_size=32, texture_width=8, pointnet_width=32)


def _state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _worker(rank: int, world: int, root: str, out: str, init: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        from core_model.train import TrainConfig, train

        narrow_paper_preset()
        seen = []

        class RecordingDDP(torch.nn.parallel.DistributedDataParallel):
            """DDP that keeps the wrapped model, its weights right after DDP's broadcast from rank 0, and the
            number of forward passes (training steps: validation runs the bare model)."""

            def __init__(self, module, *args, **kw):
                super().__init__(module, *args, **kw)
                self.steps = 0
                seen.append((self, _state(module)))

            def forward(self, *args, **kw):
                self.steps += 1
                return super().forward(*args, **kw)

        torch.nn.parallel.DistributedDataParallel = RecordingDDP  # what train() looks up when it wraps
        results = {}
        for name, kw in CASES.items():
            kw = dict(kw)
            log = train(TrainConfig(data=Path(root), out=Path(out) / name, epochs=1, batch_size=1, progress=False,
                                    device="cpu", max_val_scenes=kw.pop("max_val_scenes", 0), **kw))
            net, initial = seen[-1]
            results[name] = {"steps": net.steps, "status": log["status"], "initial": initial,
                             "final": _state(net.module), "world_size": log["meta"]["world_size"],
                             "random_backbone": log["meta"].get("random_backbone"),
                             "epochs": [(e["steps"], "val" in e) for e in log["epochs"]]}  # rank 0 keeps the records
        torch.save(results, Path(out) / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def ranks(tmp_path_factory):
    """The two ranks' results per case (one spawn of 2 processes runs every case in turn)."""
    tmp = tmp_path_factory.mktemp("ddp_train")
    root = make_dataset(tmp / "ds", n_scenes=8)  # train 6, val 2
    mp.start_processes(_worker, args=(2, str(root), str(tmp), f"file://{tmp / 'rendezvous'}"), nprocs=2, join=True,
                       start_method="spawn")
    return [torch.load(tmp / f"rank{r}.pt") for r in (0, 1)]


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_two_gloo_ranks_train_several_steps(ranks, case):
    r0, r1 = ranks[0][case], ranks[1][case]
    assert r0["status"] == r1["status"] == "finished"
    assert r0["steps"] == r1["steps"] == STEPS and r0["world_size"] == 2
    assert r0["final"].keys() == r1["final"].keys()
    for k in r0["final"]:  # DDP: averaged gradients, identical steps, so identical weights bit for bit
        assert torch.equal(r0["final"][k], r1["final"][k]), k
    for k in r0["initial"]:  # DDP broadcasts rank 0's initial weights
        assert torch.equal(r0["initial"][k], r1["initial"][k]), k
    params = [k for k in r0["final"] if r0["final"][k].is_floating_point()]
    moved = sum(not torch.equal(r0["final"][k], r0["initial"][k]) for k in params)
    assert moved > 0.9 * len(params), (moved, len(params))  # (nearly) every tensor trained
    assert r0["epochs"] == [(STEPS, case == "tiny")] and r1["epochs"] == []
    if CASES[case]["config"] == "paper":
        assert r0["random_backbone"] is True

