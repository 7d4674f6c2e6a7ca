"""Predictions of a tiny trained checkpoint, keyed by clip, pedestrian and frame, in .h5 and .jsonl."""
import json

import h5py
import numpy as np
import pytest
import torch

from model.checkpoint import load_checkpoint, model_from_checkpoint
from model.config import ModelConfig, TrainConfig
from model.infer import predict_windows
from model.predict import PredictConfig, run_predict
from model.train import run_train
from model.windows import WindowSpec, load_windows
from model_shards import make_shards
from pipeline.schema import list_shards

TINY = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("predict")
    make_shards(root / "shards", tracks=4, length=80)
    res = run_train(TrainConfig(shards=str(root / "shards"), out=str(root / "run"), epochs=1, threads=1,
                                progress=False, model=TINY))
    return root / "shards", res.best


def test_h5_and_jsonl_hold_the_same_predictions(trained, tmp_path):
    shards, ckpt = trained
    h5 = run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.h5"))
    js = run_predict(PredictConfig(checkpoint=ckpt, shards=tuple(list_shards(shards)), out=tmp_path / "p.jsonl"))
    assert h5.windows == js.windows == 4 * 2  # 80 frames: starts 0 and 16 for 16 + 45
    rows = [json.loads(line) for line in (tmp_path / "p.jsonl").read_text().splitlines()]
    with h5py.File(tmp_path / "p.h5") as f:
        assert f["boxes"].shape == (8, 45, 4) and f["crossing_prob"].shape == (8, 45)
        assert f.attrs["horizon"] == 45 and len(f.attrs["checkpoint_sha256"]) == 64
        clips = [c.decode() for c in f["clip"][()]]
        np.testing.assert_array_equal(f["first_future_frame"][()], f["obs_first_frame"][()] + 16)
        assert [r["clip"] for r in rows] == clips
        np.testing.assert_allclose([r["boxes"] for r in rows], f["boxes"][()], atol=1e-3)
        assert sorted(set(f["obs_first_frame"][()].tolist())) == [10, 26]  # the tracks start at frame 10


def test_predictions_are_the_models(trained, tmp_path):
    shards, ckpt = trained
    run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.h5", split="val"))
    model, config = model_from_checkpoint(load_checkpoint(ckpt))
    w = load_windows(list_shards(shards), WindowSpec(obs_len=16, horizon=45, stride=16), scheme="default", split="val")
    direct = predict_windows(model, config, w, horizon=45)
    with h5py.File(tmp_path / "p.h5") as f:
        np.testing.assert_allclose(f["boxes"][()], direct.boxes)
        np.testing.assert_allclose(f["crossing_prob"][()], direct.crossing_prob)


def test_bad_arguments(trained, tmp_path):
    shards, ckpt = trained
    with pytest.raises(ValueError, match="must end in .h5 or .jsonl"):
        PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.csv")
    with pytest.raises(ValueError, match="no such shard or folder"):
        run_predict(PredictConfig(checkpoint=ckpt, shards=(tmp_path / "nope",), out=tmp_path / "p.h5"))
    assert not (tmp_path / "p.h5").exists()


def test_the_command_line(trained, tmp_path):
    from click.testing import CliRunner

    from cli import main

    shards, ckpt = trained
    res = CliRunner().invoke(main, ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "p.jsonl"), "--split", "val"])
    assert res.exit_code == 0, res.output
    assert "2 windows (observe 16, predict 45 frames)" in res.output
    assert len((tmp_path / "p.jsonl").read_text().splitlines()) == 2
    bad = CliRunner().invoke(main, ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "p.csv")])
    assert bad.exit_code == 2 and "must end in .h5 or .jsonl" in bad.output
