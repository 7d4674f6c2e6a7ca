"""Disk full while writing a shard or a checkpoint.

A shard is written only when its folder has room for it
(:func:`pipeline.schema.require_space`), since h5py cannot recover from ENOSPC
inside HDF5. The stage reports it (the clip fails, naming the reason), leaves no partial
shard under a final name and no temporary behind, and a rerun once space is
back ends with exactly the shards of an uninterrupted run. The disk fills in
two ways: ENOSPC raised from h5py's writes in this process (always runs), and
a real tmpfs too small for the shards, mounted in a private user and mount
namespace with ``unshare`` and then grown with ``mount -o remount`` (skipped
where the kernel does not allow unprivileged namespaces).
"""
from __future__ import annotations

import errno
import re
import shutil
from pathlib import Path

import h5py
import pytest
import torch
from click.testing import CliRunner

import cli
import model.network.checkpoint as checkpoint_mod
from faultkit import can_mount_tmpfs, run_on_full_disk, shard_temporaries, snapshot
from model.network.checkpoint import CheckpointWriteError, load_checkpoint
from model.network.config import ModelConfig, TrainConfig
from model.training.train import run_train
from model_shards import make_shards
from pipeline import schema
from pipeline.schema import list_shards
from pipeline.status import stage_status

NO_SPACE = "No space left on device"


def enospc() -> OSError:
    return OSError(errno.ENOSPC, NO_SPACE)


def assert_nothing_partial(out: Path, allowed: dict[str, str]) -> None:
    """Every shard under a final name verifies and is one the run may leave; no shard temporaries."""
    snap = snapshot(out)
    assert not snap.bad, snap.bad
    assert not shard_temporaries(snap), snap.temporaries
    assert all(allowed.get(k) == v for k, v in snap.checksums.items())


def test_extract_disk_full_mid_shard_fails_the_clip_and_the_rerun_completes(extract_scn, monkeypatch):
    out = extract_scn.fresh()
    real, calls = h5py.Group.create_dataset, []

    def filling(self, name, *args, **kw):
        if name == "frames":
            calls.append(name)
            if len(calls) >= 2:  # the second shard with frames finds the disk full, and so does every later one
                raise enospc()
        return real(self, name, *args, **kw)

    monkeypatch.setattr(h5py.Group, "create_dataset", filling)
    result = extract_scn.rerun_result(out)
    assert len(result.failed) == 2 and all(NO_SPACE in u.error and u.unit in u.error for u in result.failed)
    assert_nothing_partial(out, extract_scn.reference.checksums)
    assert sorted(stage_status(out)["stages"]["extract"]["failed"]) == [u.unit for u in result.failed]
    monkeypatch.setattr(h5py.Group, "create_dataset", real)
    assert extract_scn.rerun(out)
    assert snapshot(out) == extract_scn.reference


def test_a_shard_that_does_not_fit_is_refused_before_a_byte_is_written(extract_scn, monkeypatch):
    out = extract_scn.fresh()
    real = shutil.disk_usage
    monkeypatch.setattr(schema.shutil, "disk_usage", lambda p: real(p)._replace(free=10_000_000))
    result = extract_scn.rerun_result(out)
    assert len(result.failed) == 2
    for unit in result.failed:
        assert re.search(rf"{NO_SPACE} for {re.escape(str(out))}/jaad/{unit.unit}/\S+\.h5: it needs about "
                         r"\d+\.\d MB and 10\.0 MB are free", unit.error), unit.error
    assert not list_shards(out) and not snapshot(out).temporaries
    monkeypatch.setattr(schema.shutil, "disk_usage", real)
    assert extract_scn.rerun(out)
    assert snapshot(out) == extract_scn.reference


def test_flow_disk_full_mid_shard_leaves_every_shard_as_it_was(flow_scn, monkeypatch):
    out = flow_scn.fresh()
    real, calls = h5py.Dataset.__setitem__, []

    def filling(self, index, value):
        if self.name == "/flow":
            calls.append(index)
            if len(calls) == 20:
                raise enospc()
        return real(self, index, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", filling)
    result = flow_scn.rerun_result(out)
    assert not result.ok and NO_SPACE in result.failures[0][1]
    assert_nothing_partial(out, flow_scn.before)
    assert snapshot(out).checksums == flow_scn.before  # all or nothing per shard: the clip's shards are untouched
    monkeypatch.setattr(h5py.Dataset, "__setitem__", real)
    assert flow_scn.rerun(out)
    assert snapshot(out) == flow_scn.reference


def test_checkpoint_disk_full_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    make_shards(tmp_path / "shards", tracks=3, length=61, val=1)
    config = TrainConfig(shards=str(tmp_path / "shards"), out=str(tmp_path / "run"), epochs=1, batch_size=2, threads=1,
                         progress=False, model=ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4))
    run_train(config)
    good = (tmp_path / "run" / "last.pt").read_bytes()
    real = torch.save

    def filling(obj, fh, *args, **kw):
        fh.write(b"\0" * 1000)
        raise enospc()

    monkeypatch.setattr(checkpoint_mod.torch, "save", filling)
    resumed = TrainConfig(**{**config.__dict__, "epochs": 2, "resume": True})
    with pytest.raises(CheckpointWriteError, match=rf"best\.pt: cannot write the checkpoint \({NO_SPACE}\)"):
        run_train(resumed)
    assert (tmp_path / "run" / "last.pt").read_bytes() == good
    assert not list((tmp_path / "run").glob(".*.tmp"))
    monkeypatch.setattr(checkpoint_mod.torch, "save", real)
    assert load_checkpoint(run_train(resumed).last)["epoch"] == 2


def test_cli_train_on_a_full_disk_exits_1_naming_the_checkpoint(tmp_path, monkeypatch):
    make_shards(tmp_path / "shards", tracks=3, length=61, val=1)

    def full(obj, fh, *args, **kw):
        raise enospc()

    monkeypatch.setattr(checkpoint_mod.torch, "save", full)
    r = CliRunner().invoke(cli.main, ["train", str(tmp_path / "shards"), "--out", str(tmp_path / "run"), "--epochs", "1",
                                      "--batch-size", "2", "--hidden", "8", "--set", "decoder_hidden=8",
                                      "--threads", "1", "--no-progress"])
    assert r.exit_code == 1, r.output
    assert re.search(rf"error: \S*best\.pt: cannot write the checkpoint \({NO_SPACE}\)", r.output), r.output


# --- a real full disk ----------------------------------------------------------------------------

def test_extract_on_a_real_full_disk_reports_it_and_resumes_once_space_is_back(extract_scn, tmp_path):
    if not can_mount_tmpfs(tmp_path):
        pytest.skip("cannot mount a tmpfs in a user namespace here (unshare -U -m)")
    run = run_on_full_disk(extract_scn, tmp_path / "run", size_mb=30)
    assert run.rc == 1, run  # clips failed and were reported; not a crash
    assert "Traceback" not in run.stderr and NO_SPACE in run.stdout, run
    assert_nothing_partial(run.after_full, extract_scn.reference.checksums)
    assert run.rerun_rc == 0, run.rerun_stderr
    assert snapshot(run.after_rerun) == extract_scn.reference
