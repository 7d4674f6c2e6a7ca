"""The trainer: overfitting, end to end with frames and flow, resume, seeding, NaN stop, CLI."""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from click.testing import CliRunner

import cli
import data_manifest
import model.training.train as train_mod
from model.network.checkpoint import CheckpointError, load_checkpoint
from model.network.config import LossConfig, ModelConfig, TrainConfig
from model.windows.dataset import WindowDataset, window_loader
from model.network.ptinet import build_ptinet, ptinet_loss
from model.training.train import TrainingDiverged, run_train
from model.windows.cut import WindowSpec, load_windows
from model_shards import make_pcpa_shards, make_segment, make_shards
from pipeline.record import PER_FRAME_GROUPS
from pipeline.schema import shard_relpath, write_shard

TINY = ModelConfig(hidden=16, latent=8, decoder_hidden=16, attributes_hidden=8)


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    make_shards(root, tracks=4, length=80, val=1)
    return root


def tiny(shards, out, **kw) -> TrainConfig:
    return TrainConfig(shards=str(shards), out=str(out), epochs=1, batch_size=2, threads=1, progress=False,
                       model=TINY, **kw)


def params(path) -> dict:
    return load_checkpoint(path)["model"]


def test_loss_falls_when_overfitting_a_few_windows(shards):
    torch.manual_seed(0)
    windows = load_windows(sorted(shards.rglob("*.h5")), WindowSpec(obs_len=16, horizon=15, stride=16))
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), hidden=16, latent=8, decoder_hidden=16, attributes_hidden=8)
    net = build_ptinet(cfg)
    net.fit_normalisation(windows)
    batch = next(iter(window_loader(WindowDataset(windows), batch_size=len(windows), shuffle=False)))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    history = []
    for _ in range(50):
        terms = ptinet_loss(net(batch, horizon=15), batch, LossConfig())
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        history.append({k: float(v.detach()) for k, v in terms.items()})
    first, last = history[0], history[-1]
    assert last["loss"] < 0.5 * first["loss"], (first, last)
    assert last["traj"] < 0.5 * first["traj"], (first, last)
    assert last["bce"] < first["bce"] and last["kl"] < first["kl"], (first, last)


def test_one_epoch_writes_checkpoints_and_log(shards, tmp_path):
    result = run_train(tiny(shards, tmp_path / "run"))
    assert result.train_windows == 6 and result.val_windows == 2
    assert result.last.exists() and result.best.exists() and (tmp_path / "run" / "config.json").exists()
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1]
    for key in ("train_loss", "val_loss", "val_ade", "val_fde", "val_f1", "lr", "time_s", "samples_per_s"):
        assert key in rows[0]
    assert rows[0]["val_ade"] > 0 and rows[0]["lr"] == pytest.approx(1e-4)
    ckpt = torch.load(result.last, weights_only=True)
    assert ckpt["epoch"] == 1 and tuple(ckpt["config"]["model"]["behaviour_columns"]) == (2, 2, 2, 5, 4)
    assert not result.model_config.use_frames and not result.model_config.use_flow  # the shards have none


def test_a_rerun_deletes_the_temporaries_a_killed_run_left(shards, tmp_path):
    run_train(tiny(shards, tmp_path / "run"))
    left = [tmp_path / "run" / name for name in (".config.json.x1.tmp", ".metrics.jsonl.x2.tmp", ".best.pt.x3.tmp")]
    for p in left:
        p.write_text("half")
    run_train(replace(tiny(shards, tmp_path / "run"), epochs=2, resume=True))
    assert not any(p.exists() for p in left)


def test_resume_continues_exactly(shards, tmp_path):
    straight = run_train(replace(tiny(shards, tmp_path / "a"), epochs=2))
    run_train(tiny(shards, tmp_path / "b"))
    resumed = run_train(replace(tiny(shards, tmp_path / "b"), epochs=2, resume=True))
    assert resumed.epochs_done == 2
    pa, pb = params(straight.last), params(resumed.last)
    for k in pa:
        torch.testing.assert_close(pa[k], pb[k], rtol=0, atol=0, msg=k)
    rows = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(r)["epoch"] for r in rows] == [1, 2]
    assert load_checkpoint(resumed.last)["optimizer"]["state"]  # the optimiser state travelled


def test_same_seed_same_parameters(shards, tmp_path):
    a = params(run_train(tiny(shards, tmp_path / "a", seed=3)).last)
    b = params(run_train(tiny(shards, tmp_path / "b", seed=3)).last)
    c = params(run_train(tiny(shards, tmp_path / "c", seed=4)).last)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_refuses_to_overwrite_and_to_resume_a_different_run(shards, tmp_path):
    run_train(tiny(shards, tmp_path / "run"))
    with pytest.raises(ValueError, match="last.pt exists: pass --resume"):
        run_train(tiny(shards, tmp_path / "run"))
    with pytest.raises(CheckpointError, match="different configuration: lr: 0.0001 != 0.001"):
        run_train(replace(tiny(shards, tmp_path / "run"), lr=1e-3, resume=True, epochs=2))
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        run_train(replace(tiny(shards, tmp_path / "other"), resume=True))


def test_init_from_starts_from_that_checkpoints_weights_and_records_it(shards, tmp_path):
    first = run_train(tiny(shards, tmp_path / "first", seed=3))
    # a step of 1e-12 leaves the weights where they started: the initial checkpoint's, not seed 5's draw
    still = replace(tiny(shards, tmp_path / "b", seed=5), lr=1e-12)
    started = run_train(replace(still, init_from=str(first.last)))
    fresh = params(run_train(replace(still, out=str(tmp_path / "c"))).last)
    a, b = params(first.last), params(started.last)
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=0, atol=1e-9, msg=k)
    assert not all(torch.allclose(fresh[k], a[k], atol=1e-6) for k in a if a[k].is_floating_point())
    init = load_checkpoint(started.last)["init"]
    assert init == {"path": str(first.last), "sha256": hashlib.sha256(first.last.read_bytes()).hexdigest()}
    resumed = run_train(replace(still, init_from=str(first.last), epochs=2, resume=True))
    assert load_checkpoint(resumed.last)["init"] == init  # a resumed run keeps what it started from


def test_frozen_encoders_keep_the_initial_checkpoints_and_the_decoders_learn(shards, tmp_path):
    first = run_train(tiny(shards, tmp_path / "first", seed=3))
    frozen = run_train(replace(tiny(shards, tmp_path / "frozen", seed=5), init_from=str(first.last), freeze_encoders=True,
                               lr=1e-2, epochs=2))
    a, b = params(first.last), params(frozen.last)
    assert any(k.startswith("encoders.context.") for k in a) and any(k.startswith("encoders.attributes.") for k in a)
    for k in a:
        if k.startswith("encoders."):
            torch.testing.assert_close(b[k], a[k], rtol=0, atol=0, msg=k)
    moved = [k for k in a if k.startswith(("trajectory_decoder.", "crossing_head.")) and not torch.equal(a[k], b[k])]
    assert moved  # the decoders trained
    assert load_checkpoint(frozen.last)["config"]["freeze_encoders"] is True
    with pytest.raises(ValueError, match="freeze_encoders needs init_from"):
        tiny(shards, tmp_path / "x", freeze_encoders=True)


def test_init_from_a_model_of_another_configuration_names_the_differences(shards, tmp_path):
    other = run_train(replace(tiny(shards, tmp_path / "small"), model=replace(TINY, hidden=8)))
    with pytest.raises(CheckpointError, match=r"small/last.pt: cannot start from a model of another "
                                              r"configuration .*model.hidden: 8 != 16"):
        run_train(replace(tiny(shards, tmp_path / "run"), init_from=str(other.last)))
    assert not (tmp_path / "run" / "last.pt").exists()


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(shards, tmp_path, monkeypatch):
    run_train(tiny(shards, tmp_path / "run"))
    good = params(tmp_path / "run" / "last.pt")

    def poisoned(out, batch, weights, **kw):
        terms = ptinet_loss(out, batch, weights, **kw)
        terms["loss"] = terms["loss"] * float("nan")
        return terms

    monkeypatch.setattr(train_mod, "ptinet_loss", poisoned)
    with pytest.raises(TrainingDiverged, match=r"non-finite loss \(nan\) at epoch 2 step 1.*epoch 1\) is kept"):
        run_train(replace(tiny(shards, tmp_path / "run"), epochs=2, resume=True))
    after = load_checkpoint(tmp_path / "run" / "last.pt")
    assert after["epoch"] == 1 and all(torch.equal(good[k], after["model"][k]) for k in good)


def test_frames_required_but_absent_names_the_shard(shards, tmp_path):
    with pytest.raises(ValueError, match=r"\.h5: the model uses frames but this shard has none"):
        run_train(tiny(shards, tmp_path / "run", frames=True))


def test_no_training_windows_is_a_clear_error(shards, tmp_path):
    with pytest.raises(ValueError, match="no 'test' windows of scheme 'default'"):
        run_train(tiny(shards, tmp_path / "run", train_split="test"))


def test_end_to_end_with_frames_and_flow(tmp_path):
    root = tmp_path / "shards"
    make_shards(root, tracks=3, length=31, val=1, frames=True, flow=True)
    model = replace(TINY, conv_filters=4, frame_feature=8, frame_downsample=4, flow_backbone="resnet18",
                    flow_feature=8, flow_downsample=4)
    config = replace(tiny(root, tmp_path / "run", horizon_s=0.5), model=model)
    result = run_train(config)
    assert result.model_config.use_frames and result.model_config.use_flow  # auto: every shard has them
    assert result.train_windows == 2 and result.val_windows == 1
    ckpt = load_checkpoint(result.last)
    assert ckpt["horizon"] == 15 and any(k.startswith("encoders.flow.backbone") for k in ckpt["model"])
    assert any(k.startswith("encoders.frames.cells") for k in ckpt["model"])


def test_cli_train_runs_and_reports(shards, tmp_path):
    runner = CliRunner()
    args = ["train", str(shards), "--out", str(tmp_path / "run"), "--epochs", "1", "--batch-size", "3", "--hidden", "8",
            "--set", "decoder_hidden=8", "--no-vae", "--set", "use_ego=false", "--threads", "1", "--no-progress"]
    res = runner.invoke(cli.main, args)
    assert res.exit_code == 0, res.output
    # one epoch, not "1 epochs"; 30 windows: the lean preset's stride 2 (the protocol's 16 gives 6)
    assert "trained 1 epoch on 30 windows (val 2)" in res.output
    assert "val_ade" in res.output and " px" in res.output and "samples/s" in res.output  # the metrics' units
    cfg = load_checkpoint(tmp_path / "run" / "last.pt")["config"]
    assert cfg["model"]["use_vae"] is False and cfg["model"]["use_ego"] is False and cfg["batch_size"] == 3
    assert cfg["train_stride"] == 2 and cfg["lr"] == 1e-3 and cfg["mirror"] is True  # the lean preset's
    again = runner.invoke(cli.main, args)
    assert again.exit_code == 2 and "pass --resume" in again.output


def test_cli_help_explains_the_switches():
    out = CliRunner().invoke(cli.main, ["train", "--help"]).output
    for flag in ("--no-frames", "--no-flow", "--no-vae", "--set FIELD=VALUE", "--config", "--resume", "--init-from",
                 "--train-stride", "--horizon"):
        assert flag in out
    fields = CliRunner().invoke(cli.main, ["fields"]).output  # what --set takes
    for name in ("use_behaviour", "use_scene", "use_attributes", "use_ego", "use_appearance", "trajectory_output",
                 "residual_cv"):
        assert name in fields


def test_multi_horizon_training_adds_windows_and_best_by_picks_the_metric(shards, tmp_path):
    result = run_train(replace(tiny(shards, tmp_path / "run", train_min_horizon_s=0.5, best_by="val_ade"), epochs=2))
    shorter = load_windows(sorted(shards.rglob("*.h5")), WindowSpec(obs_len=16, horizon=45, stride=16, min_horizon=15),
                           scheme="default", split="train")
    assert result.train_windows == len(shorter) > 6 and result.val_windows == 2  # 6 with whole horizons only
    assert result.best_by == "val_ade"
    ades = [r["val_ade"] for r in result.history]
    assert result.best_score == pytest.approx(min(ades))
    assert load_checkpoint(result.best)["epoch"] == 1 + int(np.argmin(ades))
    with pytest.raises(ValueError, match="best_by"):
        tiny(shards, tmp_path / "x", best_by="val_f1")  # higher is better: not a choice
    with pytest.raises(ValueError, match="train_min_horizon_s"):
        run_train(tiny(shards, tmp_path / "x", train_min_horizon_s=2.0))  # resolved before any window is cut


def test_loss_horizons_train_and_must_be_shorter_than_the_horizon(shards, tmp_path):
    plain = run_train(tiny(shards, tmp_path / "plain", loss=LossConfig(trajectory="displacement")))
    short = run_train(tiny(shards, tmp_path / "short", loss=LossConfig(trajectory="displacement", horizons_s=(0.5, 1.0))))
    assert short.history[0]["val_traj"] != pytest.approx(plain.history[0]["val_traj"])
    assert load_checkpoint(short.best)["config"]["loss"]["horizons_s"] == (0.5, 1.0)
    with pytest.raises(ValueError, match="horizons_s"):
        run_train(tiny(shards, tmp_path / "x", loss=LossConfig(horizons_s=(1.5,))))
    with pytest.raises(ValueError, match="whole number of frames"):
        run_train(tiny(shards, tmp_path / "y", loss=LossConfig(horizons_s=(0.51,))))


def test_mirror_augmentation_trains_reproducibly(shards, tmp_path):
    a = run_train(tiny(shards, tmp_path / "a", mirror=True))
    b = run_train(tiny(shards, tmp_path / "b", mirror=True))
    plain = run_train(tiny(shards, tmp_path / "plain"))
    pa, pb, pp = params(a.last), params(b.last), params(plain.last)
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert any(not torch.equal(pa[k], pp[k]) for k in pa)


def test_bystanders_join_the_training_windows_only_when_asked(tmp_path):
    manifest = data_manifest.load("jaad")
    root = tmp_path / "shards"
    make_shards(root, tracks=4, length=80, val=1)
    rng = np.random.default_rng(7)
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    for clip, split in (("video_0001", "train"), ("video_0004", "val")):  # one bystander in each split
        seg = make_segment(rng, manifest, clip=clip, ped=f"0_9_{split}", length=80, split=split)
        seg = replace(seg, label="ped", behavioural=False, crossing=np.full(80, -1, np.int8), intention=math.nan,
                      attributes=np.full_like(seg.attributes, -1),
                      groups={**seg.groups, "behaviour": np.full_like(seg.groups["behaviour"], -1)})
        write_shard(root / shard_relpath(seg.dataset, seg.clip, seg.ped_id, 0), seg, columns=columns,
                    manifest_version=manifest.version)
    behavioural = run_train(tiny(root, tmp_path / "behavioural"))
    everyone = run_train(tiny(root, tmp_path / "everyone", train_all_pedestrians=True))
    assert behavioural.train_windows == 6  # 3 tracks of 80 frames: 2 windows each
    assert everyone.train_windows == 8  # + the train bystander's 2
    assert everyone.val_windows == behavioural.val_windows == 2  # validation stays the protocol's pedestrians
    assert all(np.isfinite(r["train_loss"]) for r in everyone.history)


def test_observable_inputs_turn_every_annotated_group_off_and_are_recorded(shards, tmp_path):
    from model.network.config import ANNOTATED_GROUPS

    result = run_train(tiny(shards, tmp_path / "obs", inputs="observable"))
    assert result.model_config.input_set == "observable"
    assert not any(result.model_config.active(g) for g in ANNOTATED_GROUPS) and result.model_config.active("ego")
    stored = load_checkpoint(result.best)["config"]
    assert stored["inputs"] == "observable" and not stored["model"]["use_behaviour"]
    annotated = run_train(tiny(shards, tmp_path / "ann"))
    assert annotated.model_config.input_set == "annotated"


def test_the_pie_protocol_trains_and_validates_on_its_own_windows(tmp_path):
    root = tmp_path / "shards"
    make_shards(root, tracks=4, length=80, val=1)
    result = run_train(tiny(root, tmp_path / "pie", protocol="pie"))
    # obs 15 + 45 future, starts every 7 frames: range(0, 80 - 60 + 1, 7) -> 3 windows per 80-frame track
    assert (result.train_windows, result.val_windows) == (9, 3)
    stored = load_checkpoint(result.best)["config"]
    assert (stored["protocol"], stored["obs_len"], stored["train_stride"]) == ("pie", 15, 7)
    assert not stored["drop_crossing_in_obs"] and stored["train_all_pedestrians"]
    short = tmp_path / "short"
    make_shards(short, tracks=4, length=60, val=1)  # the pie protocol skips tracks shorter than 61 frames
    with pytest.raises(ValueError, match="no 'train' windows"):
        run_train(tiny(short, tmp_path / "pie_short", protocol="pie"))


def test_the_pcpa_protocol_trains_on_its_samples_with_class_weights(tmp_path):
    root = tmp_path / "shards"
    make_pcpa_shards(root)
    result = run_train(tiny(root, tmp_path / "pcpa", protocol="pcpa"))
    # 11 samples per pedestrian (starts n-76 .. n-46, every 3 frames): 1 crosser and 2 not in train, 1 in val
    assert (result.train_windows, result.val_windows) == (33, 11)
    stored = load_checkpoint(result.best)["config"]
    assert (stored["protocol"], stored["obs_len"], stored["horizon_s"], stored["class_weights"]) == ("pcpa", 16, 2.0, True)
    assert stored["loss"]["pos_weight"] == pytest.approx(2.0)  # 22 not-crossing samples / 11 crossing, per step
    assert load_checkpoint(result.best)["horizon"] == 60
    with pytest.raises(ValueError, match="leave these unset: horizon_s 1.5"):
        run_train(tiny(root, tmp_path / "x", protocol="pcpa", horizon_s=1.5))
    # PCPA's code takes the observation length as a parameter: 15 frames end 30-60 frames before the event too
    obs15 = run_train(tiny(root, tmp_path / "obs15", protocol="pcpa", obs_len=15))
    assert (obs15.train_windows, obs15.val_windows) == (48, 16)  # starts n-75 .. n-45, every int((1-0.8) * 15) = 2
    assert load_checkpoint(obs15.best)["config"]["obs_len"] == 15
    # earlier training samples of the same tracks (ending up to 90 frames before the event), the benchmark's val
    earlier = run_train(tiny(root, tmp_path / "earlier", protocol="pcpa", train_max_time_to_event=90))
    assert (earlier.train_windows, earlier.val_windows) == (3 * len(range(0, 61, 3)), 11)
    assert load_checkpoint(earlier.best)["config"]["train_max_time_to_event"] == 90
    assert stored["train_max_time_to_event"] == 60  # the benchmark's, written out
    # training samples every frame in place of the benchmark's 3 (the same 30-60 frames), the benchmark's val
    dense = run_train(tiny(root, tmp_path / "dense", protocol="pcpa", train_stride=1))
    assert (dense.train_windows, dense.val_windows) == (3 * 31, 11)
    assert load_checkpoint(dense.best)["config"]["train_stride"] == 1
    assert stored["train_stride"] == 0  # the benchmark's step
    with pytest.raises(ValueError, match="train_stride must be >= 0"):
        tiny(root, tmp_path / "x", protocol="pcpa", train_stride=-1)
    with pytest.raises(ValueError, match="train_max_time_to_event must be >= 30"):
        run_train(tiny(root, tmp_path / "x", protocol="pcpa", train_max_time_to_event=20))
    with pytest.raises(ValueError, match="applies to protocol pcpa's samples only"):
        run_train(tiny(root, tmp_path / "x", protocol="ptinet", train_max_time_to_event=90))
    plain = run_train(tiny(root, tmp_path / "plain", protocol="pcpa", class_weights=False, loss=LossConfig(pos_weight=3.0)))
    assert load_checkpoint(plain.best)["config"]["loss"]["pos_weight"] == 3.0
