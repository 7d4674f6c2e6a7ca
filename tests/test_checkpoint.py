"""Checkpoints: weights_only loading, clear errors for truncated or foreign files, rebuilding the model."""
from __future__ import annotations

import random
import shutil
import subprocess

import numpy as np
import pytest
import torch

from model.network import checkpoint as checkpoint_module
from model.network.checkpoint import CheckpointError, code_version, load_checkpoint, model_from_checkpoint, rng_state, save_checkpoint, set_rng_state
from model.network.config import ModelConfig, TrainConfig
from model.network.infer import predict_windows
from model.training.train import run_train
from model.windows.cut import WindowSpec, load_windows
from model_shards import make_shards



@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    make_shards(root / "shards", tracks=3, length=61, val=1)
    config = TrainConfig(shards=str(root / "shards"), out=str(root / "run"), epochs=1, batch_size=2, threads=1,
                         progress=False, model=ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4))
    return run_train(config), root


def test_loads_with_weights_only_and_holds_plain_config(run):
    result, _ = run
    raw = torch.load(result.last, weights_only=True)
    assert raw["format"] == "ptinet-checkpoint" and raw["epoch"] == 1
    assert isinstance(raw["config"], dict) and raw["config"]["lr"] == pytest.approx(1e-4)
    assert set(raw["rng"]) >= {"python", "numpy", "torch"} and raw["dataset"] == "jaad"
    assert raw["windows"]["train"] == 2 and len(raw["windows"]["train_hash"]) == 16
    assert raw["code"] == code_version() and raw["code"]["package"]  # what trained it, for a rerun at its commit


@pytest.mark.skipif(shutil.which("git") is None, reason="needs the git command")
def test_code_version_names_the_commit_and_whether_the_code_differs_from_it(tmp_path, monkeypatch):
    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True, text=True).stdout.strip()

    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "net.py").write_text("x = 1\n")
    (tmp_path / "notes.md").write_text("a\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    monkeypatch.setattr(checkpoint_module, "SOURCE", tmp_path)
    assert code_version()["commit"] == git("rev-parse", "HEAD") and code_version()["dirty"] is False
    (tmp_path / "notes.md").write_text("b\n")  # not code: the run's numbers cannot depend on it
    assert code_version()["dirty"] is False
    (tmp_path / "model" / "net.py").write_text("x = 2\n")
    assert code_version()["dirty"] is True


def test_code_version_outside_a_checkout_says_it_does_not_know(tmp_path, monkeypatch):
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    monkeypatch.setattr(checkpoint_module, "SOURCE", tmp_path)
    assert code_version()["commit"] is None and code_version()["dirty"] is None


def test_model_from_checkpoint_rebuilds_the_same_model(run):
    result, root = run
    model, config = model_from_checkpoint(load_checkpoint(result.last))
    assert isinstance(config, TrainConfig) and config.model == result.model_config
    assert not model.training and model.vel_std.ne(1).any()  # normalisation came with the state dict
    windows = load_windows(sorted((root / "shards").rglob("*.h5")), WindowSpec(obs_len=16, horizon=45))
    a = predict_windows(model, config, windows, horizon=45)
    b = predict_windows(model_from_checkpoint(load_checkpoint(result.best))[0], config, windows, horizon=45)
    np.testing.assert_array_equal(a.boxes, b.boxes)  # one epoch: best == last


def test_truncated_file_is_a_clear_error(run, tmp_path):
    result, _ = run
    bad = tmp_path / "cut.pt"
    bad.write_bytes(result.last.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match=r"cut\.pt: cannot be read as a checkpoint") as e:
        load_checkpoint(bad)
    assert not str(e.value).rstrip().endswith(":")  # the reason is named, never left empty


def test_foreign_files_are_clear_errors(tmp_path):
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(CheckpointError, match=r"other\.pt: not a ptinet checkpoint"):
        load_checkpoint(other)
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match=r"notes\.pt: not a torch file: it starts with b'hello' \(text\)"):
        load_checkpoint(text)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"empty\.pt: empty file \(0 bytes\), not a checkpoint"):
        load_checkpoint(empty)
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        load_checkpoint(tmp_path / "missing.pt")
    newer = tmp_path / "newer.pt"
    save_checkpoint(newer, {"config": {}, "model": {}, "epoch": 0})
    raw = torch.load(newer, weights_only=True)
    torch.save({**raw, "version": 99}, newer)
    with pytest.raises(CheckpointError, match="checkpoint version 99"):
        load_checkpoint(newer)


def test_save_is_atomic_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"config": {}, "model": {}, "epoch": 1})
    with pytest.raises((TypeError, AttributeError)):  # unpicklable: the write fails half-way
        save_checkpoint(path, {"config": {}, "model": {}, "epoch": 2, "bad": lambda: 0})
    assert load_checkpoint(path)["epoch"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_rng_state_round_trip():
    state = rng_state()
    a = (random.random(), np.random.rand(), torch.rand(1).item())
    set_rng_state(state)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == a
