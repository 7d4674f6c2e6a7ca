"""Same command + seed -> same numbers: two training runs on a small slice score identically under
``ptinet evaluate`` (deterministic and sampled decoding); another seed scores differently."""
from __future__ import annotations

import json
import math

import pytest

from model.network.config import LossConfig, ModelConfig, TrainConfig
from model.evaluation.evaluate import EvaluateConfig, run_evaluate
from model.training.train import run_train
from model_shards import make_shards

TINY = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4, trajectory_output="residual_cv")


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    make_shards(root, tracks=4, length=80, val=1)
    return root


def scores(shards, out, *, seed: int) -> list[dict]:
    """Train 2 epochs with the switches of the lean preset's chosen run (denser stride, crossing-in-observation
    windows kept, displacement loss, onset-only weighted BCE, mirror, best.pt by val ADE) and evaluate on val."""
    loss = LossConfig(trajectory="displacement", onset_only=True, pos_weight=4.0, lambda_traj=10.0)
    ckpt = run_train(TrainConfig(shards=str(shards), out=str(out), epochs=2, batch_size=4, lr=1e-3, threads=1,
                                 progress=False, seed=seed, train_stride=8, drop_crossing_in_obs=False, mirror=True,
                                 best_by="val_ade", loss=loss, model=TINY)).best
    result = run_evaluate(EvaluateConfig(shards=shards, split="val", checkpoint=ckpt, samples=2, seed=0,
                                         baselines=("constant_velocity",), threshold=None, progress=False))
    return [r for r in result.results if r["source"] == "checkpoint"]


def numbers(rows: list[dict]) -> list[float]:
    out = []
    for r in rows:
        out += [float(v) for v in r["trajectory"].values()]
        if r["intention"]:
            out += [float(v) for v in r["intention"]["per_step"].values() if isinstance(v, (int, float))]
    return out


def test_same_seed_same_evaluation_numbers(shards, tmp_path):
    a, b = scores(shards, tmp_path / "a", seed=5), scores(shards, tmp_path / "b", seed=5)
    assert a and {r["decoding"] for r in a} == {"deterministic", "best_of_2"}
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)
    c = scores(shards, tmp_path / "c", seed=6)
    na, nc = numbers(a), numbers(c)
    assert any(math.isfinite(v) and v > 0 for v in na) and len(na) == len(nc)
    assert na != nc
