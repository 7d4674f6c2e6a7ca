"""Fault injection: extract, flow and the trainer killed at random moments and at their commit points.

Each fault stops a real CLI run in a subprocess (SIGKILL after a random delay,
or ``os._exit`` just before/after its n-th ``os.replace``; see
``tests/faultkit.py``); the rerun must end with exactly the outputs of an
uninterrupted run: the same shard set with the same content checksums, or for
the trainer the same parameters in ``last.pt`` and ``best.pt`` and the same
``metrics.jsonl``. One random moment per stage runs by default; ``-m slow``
runs four more (seeds 0-2, moments 0-1) and every commit point.
``python bench/fault_report.py`` prints the table of all of them, with 20
moments for each of 3 seeds.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import h5py
import pytest

import model.training.train as train_mod
from faultkit import commit_crash, count_commits, random_kill, shard_temporaries, snapshot
from model.network.config import ModelConfig, TrainConfig
from model.training.train import run_train
from model_shards import make_shards
from pipeline.schema import ShardError, list_shards

SLOW_KILLS = [(1, 0), (2, 0), (0, 1), (1, 1)]  # (seed, moment) beyond the default (0, 0)


def assert_recovered(outcome) -> None:
    assert outcome.landed, f"{outcome.fault}: the run ended before the fault"
    assert not outcome.left_bad, f"{outcome.fault}: a half-written output under a final name"
    assert not outcome.left_foreign, f"{outcome.fault}: an output that is neither old nor final"
    assert outcome.rerun_ok and outcome.same, f"{outcome.fault}: {outcome.detail}"


# --- every stage ---------------------------------------------------------------------------------

@pytest.mark.parametrize("seed, moment", [(0, 0), *(pytest.param(*k, marks=pytest.mark.slow) for k in SLOW_KILLS)])
@pytest.mark.parametrize("scenario", ["extract_scn", "flow_scn", "train_scn"])
def test_killed_at_a_random_moment_reruns_to_the_same_outputs(request, scenario, seed, moment):
    assert_recovered(random_kill(request.getfixturevalue(scenario), seed, moment))


@pytest.mark.slow
@pytest.mark.parametrize("scenario, fewest", [("extract_scn", 4),  # 2 records "pending", then shards
                                              ("flow_scn", 2),
                                              ("train_scn", 6)])  # metrics.jsonl and last.pt each epoch, 3 epochs
def test_killed_at_every_commit(request, scenario, fewest):
    scn = request.getfixturevalue(scenario)
    total = count_commits(scn.group, scn.args(scn.fresh()))
    assert total >= fewest
    failures = []
    for n in range(1, total + 1):
        for mode in ("before", "after"):
            outcome = commit_crash(scn, n, mode=mode, total=total)
            if not outcome.recovered:
                failures.append(f"{outcome.fault}: {outcome.detail}")
    assert not failures, failures


# --- extract -------------------------------------------------------------------------------------

@pytest.mark.parametrize("n, mode", [(1, "before"), (3, "before"), (6, "after")])
def test_extract_killed_at_a_commit_reruns_to_the_same_shards(extract_scn, n, mode):
    outcome = commit_crash(extract_scn, n, mode=mode)  # commits 1-2: records "pending"; 3-9: shards
    assert_recovered(outcome)
    assert outcome.temporaries == ()  # the rerun removed the killed run's temporary record or shard


# --- flow ----------------------------------------------------------------------------------------

def test_flow_rerun_removes_temporaries_a_killed_run_left(flow_scn):
    out = flow_scn.fresh()
    shard = list_shards(out)[0]
    (shard.parent / f".{shard.name}.k1ll3d.tmp").write_bytes(shard.read_bytes()[:4096])  # as adding_flow leaves it
    assert flow_scn.rerun(out)
    assert not shard_temporaries(snapshot(out))


def test_flow_rerun_replaces_a_shard_whose_flow_is_corrupt(flow_scn):
    out = flow_scn.fresh(done=True)
    victim = list_shards(out)[0]
    with h5py.File(victim, "r") as f:
        chunk = f["flow"].id.get_chunk_info(len(f["flow"]) // 2)
    data = bytearray(victim.read_bytes())
    data[chunk.byte_offset + chunk.size // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    assert victim.relative_to(out).as_posix() in snapshot(out).bad
    assert flow_scn.rerun(out)
    assert snapshot(out).checksums == flow_scn.reference.checksums


# --- trainer -------------------------------------------------------------------------------------

class _Killed(BaseException):
    """Stands for SIGKILL in-process: nothing between the raise and the test catches a BaseException."""


@pytest.mark.parametrize("target", ["best.pt", "metrics.jsonl", "last.pt"])
def test_train_killed_between_the_writes_of_an_epoch_resumes_to_the_same_files(train_scn, monkeypatch, target):
    out = train_scn.fresh()
    real_save, real_log = train_mod.save_checkpoint, train_mod._log

    def save(path, ckpt):
        real_save(path, ckpt)
        if Path(path).name == target and ckpt["epoch"] == 2:
            raise _Killed

    def log(path, epoch_done, row):
        rows = real_log(path, epoch_done, row)
        if target == "metrics.jsonl" and row is not None and row["epoch"] == 2:
            raise _Killed
        return rows

    monkeypatch.setattr(train_mod, "save_checkpoint", save)
    monkeypatch.setattr(train_mod, "_log", log)
    with pytest.raises(_Killed):
        train_scn.rerun(out)
    monkeypatch.setattr(train_mod, "save_checkpoint", real_save)
    monkeypatch.setattr(train_mod, "_log", real_log)
    assert train_scn.rerun(out)
    same, detail, _ = train_scn.compare(out)
    assert same, detail


def _flip_a_frame_byte(path: Path) -> None:
    with h5py.File(path, "r") as f:
        chunk = f["frames"].id.get_chunk_info(3)
    data = bytearray(path.read_bytes())
    data[chunk.byte_offset + 1000] ^= 0xFF
    path.write_bytes(bytes(data))


def test_train_refuses_a_corrupt_shard_naming_it_before_any_epoch(tmp_path):
    paths = make_shards(tmp_path / "shards", tracks=3, length=31, val=1, frames=True)
    _flip_a_frame_byte(paths[1])
    tiny = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4, conv_filters=4, frame_feature=8,
                       frame_downsample=4)
    config = TrainConfig(shards=str(tmp_path / "shards"), out=str(tmp_path / "run"), epochs=1, batch_size=2,
                         threads=1, progress=False, horizon_s=0.5, frames=True, model=tiny)
    with pytest.raises(ShardError, match=f"{paths[1]}: checksum mismatch"):
        run_train(config)
    assert not (tmp_path / "run" / "last.pt").exists()
    paths[1].unlink()
    assert run_train(replace(config, out=str(tmp_path / "run2"))).epochs_done == 1  # the sound shards train
