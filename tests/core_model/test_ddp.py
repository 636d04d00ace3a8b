"""DistributedDataParallel on the CPU: two gloo processes, different data, identical gradients after a step.

The synchronised gradient must also equal the mean of what each rank computes alone on its own
batch, which is what DDP promises.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from core_model.config import preset
from core_model.data import SceneDataset, collate, library_tensors
from core_model.network import NeuralAssembler
from core_model.network.criterion import build_criterion

from tests.fixtures.painted import make_dataset


def _batch(root: Path, rank: int):
    cfg = preset("tiny")
    ds = SceneDataset(root, cfg, split="all")
    return cfg, ds, collate([ds[2 * rank], ds[2 * rank + 1]], cfg.num_queries)


def _grads(model) -> dict[str, torch.Tensor]:
    return {n: p.grad.detach().clone() for n, p in model.named_parameters() if p.grad is not None}


def _worker(rank: int, world: int, root: str, out: str, init: str):
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        cfg, ds, batch = _batch(Path(root), rank)
        torch.manual_seed(0)  # same initial weights on both ranks (DDP also broadcasts rank 0's)
        net = torch.nn.parallel.DistributedDataParallel(NeuralAssembler(cfg))
        pts, tex = library_tensors(ds.library, cfg)
        loss = build_criterion(cfg)(net(batch["images"], points=pts, textures=tex), batch)["loss"]
        loss.backward()
        torch.save(_grads(net.module), Path(out) / f"grads_{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_gloo_ranks_agree_on_gradients(tmp_path):
    root = make_dataset(tmp_path / "ds", n_scenes=4)
    init = f"file://{tmp_path / 'rendezvous'}"
    mp.start_processes(_worker, args=(2, str(root), str(tmp_path), init), nprocs=2, join=True,
                       start_method="spawn")
    g0 = torch.load(tmp_path / "grads_0.pt")
    g1 = torch.load(tmp_path / "grads_1.pt")
    assert g0.keys() == g1.keys() and len(g0) > 50
    for n in g0:
        assert torch.allclose(g0[n], g1[n], atol=1e-6), n

    # reference: each rank's batch alone, without DDP; DDP's gradient is their mean
    torch.manual_seed(0)
    local = []
    for rank in (0, 1):
        cfg, ds, batch = _batch(root, rank)
        torch.manual_seed(0)
        model = NeuralAssembler(cfg)
        pts, tex = library_tensors(ds.library, cfg)
        build_criterion(cfg)(model(batch["images"], points=pts, textures=tex), batch)["loss"].backward()
        local.append(_grads(model))
    differ = sum(not torch.allclose(local[0][n], local[1][n], atol=1e-5) for n in g0)
    assert differ > len(g0) // 2  # the two ranks really saw different data
    for n in g0:
        assert torch.allclose(g0[n], (local[0][n] + local[1][n]) / 2, atol=1e-5, rtol=1e-4), n
