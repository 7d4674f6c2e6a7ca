"""DistributedDataParallel on CPU: two gloo processes train and end with the same parameters."""
from __future__ import annotations

import os
import socket

import pytest
import torch
import torch.multiprocessing as mp

from model.network.config import ModelConfig, TrainConfig
from model.training.train import run_train
from model_shards import make_shards


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, shards: str, out: str, dump: str) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), LOCAL_WORLD_SIZE=str(world),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    config = TrainConfig(shards=shards, out=out, epochs=1, batch_size=2, device="cpu", threads=1, progress=False,
                         model=ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4))
    result = run_train(config)
    torch.save({"state": result.model.state_dict(), "windows": result.train_windows}, os.path.join(dump, f"rank{rank}.pt"))


@pytest.mark.slow
def test_two_gloo_ranks_agree_on_parameters(tmp_path):
    make_shards(tmp_path / "shards", tracks=5, length=80, val=1)
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path / "shards"), str(tmp_path / "run"), str(tmp_path)),
             nprocs=2, join=True)
    a = torch.load(tmp_path / "rank0.pt", weights_only=True)
    b = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert a["windows"] == b["windows"] == 8
    for k in a["state"]:
        torch.testing.assert_close(a["state"][k], b["state"][k], rtol=0, atol=0, msg=k)
    # rank 0 alone wrote the checkpoint, and it holds the trained (not the initial) parameters
    ckpt = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    torch.manual_seed(0)
    from model.network.ptinet import build_ptinet

    init = build_ptinet(TrainConfig.from_dict(ckpt["config"]).model).state_dict()
    assert any(not torch.equal(init[k], ckpt["model"][k]) for k in init if not k.endswith(("mean", "std", "vel_std")))
    for k in a["state"]:
        torch.testing.assert_close(a["state"][k], ckpt["model"][k], rtol=0, atol=0, msg=k)
