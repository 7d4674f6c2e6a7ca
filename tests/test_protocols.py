"""Window counts of both protocols on small synthetic tracks written as shards."""
import math
from dataclasses import replace

import numpy as np
import pytest

from model.windows.protocols import (PCPA, PCPA_SHORT, PIE, PIE_SEGMENTS, PTINET, Protocol, get_protocol, register, unregister,
                             window_sets)
from model.windows.cut import cut_windows
from model.windows.cut import load_windows
from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def write_track(root, *, clip, ped, t, split="test", behavioural=True, crossing_frames=(), fps=30.0):
    x = np.linspace(100, 100 + 2 * t, t, dtype=np.float32)
    boxes = np.stack([x, x * 0 + 300, x + 40, x * 0 + 400], 1)
    crossing = np.zeros(t, np.int8)
    crossing[list(crossing_frames)] = 1
    seg = TrackSegment(
        dataset="jaad", clip=clip, ped_id=ped, segment=0, label="pedestrian" if behavioural else "ped",
        behavioural=behavioural, fps=fps, image_size=(1920, 1080), frames=np.arange(t, dtype=np.int32),
        boxes=boxes, occlusion=np.zeros(t, np.int8), crossing=crossing,
        groups={g: np.zeros((t, 1), np.float32) for g in PER_FRAME_GROUPS}, attributes=np.zeros(1, np.float32),
        intention=math.nan, splits={"default": split},
    )
    path = root / schema.shard_relpath("jaad", clip, ped, 0)
    schema.write_shard(path, seg, columns={}, manifest_version=1)
    return path


@pytest.fixture
def shards(tmp_path):
    return [
        write_track(tmp_path, clip="video_0001", ped="a", t=80, crossing_frames=range(20, 26)),
        write_track(tmp_path, clip="video_0001", ped="b", t=80, behavioural=False),
        write_track(tmp_path, clip="video_0002", ped="c", t=60),
        write_track(tmp_path, clip="video_0002", ped="d", t=61),
    ]


def test_ptinet_protocol_has_one_window_set_per_horizon():
    sets = window_sets(PTINET, 30.0)
    assert [(s.label, s.spec.horizon, s.spec.obs_len, s.spec.stride) for s in sets] == [
        ("0.5s", 15, 16, 16), ("1.0s", 30, 16, 16), ("1.5s", 45, 16, 16)]
    assert [s.spec.horizon for s in window_sets(PTINET, 10.0)] == [5, 10, 15]  # TITAN at 10 Hz


def test_ptinet_window_counts(shards):
    counts, dropped = {}, {}
    for ws in window_sets(PTINET, 30.0):
        w = load_windows(shards, ws.spec, scheme="default", split="test")
        counts[ws.label], dropped[ws.label] = len(w), w.dropped_crossing_in_obs
        assert set(w.ped_id) <= {"a", "c", "d"}  # the bystander is not scored
    # a (80 frames): starts 0,16,32,48 | 0,16,32 | 0,16; the start-16 observation crosses.
    # c (60): 0,16 | 0 | -; d (61): 0,16 | 0 | 0.
    assert counts == {"0.5s": 3 + 2 + 2, "1.0s": 2 + 1 + 1, "1.5s": 1 + 0 + 1}
    assert dropped == {"0.5s": 1, "1.0s": 1, "1.5s": 1}


def test_pie_window_counts(shards):
    (ws,) = window_sets(PIE, 30.0)
    assert (ws.spec.obs_len, ws.spec.horizon, ws.spec.stride, ws.spec.min_track_len) == (15, 45, 7, 61)
    w = load_windows(shards, ws.spec, scheme="default", split="test")
    # a and b (80 frames, bystander included): starts 0, 7, 14; c (60) is too short; d (61): 0.
    assert len(w) == 3 + 3 + 0 + 1 and w.dropped_crossing_in_obs == 0
    assert sorted(set(w.ped_id)) == ["a", "b", "d"]


def test_pie_protocol_is_defined_at_30_fps_only():
    with pytest.raises(ValueError, match="at 30 fps, the shards are at 10 fps"):
        window_sets(PIE, 10.0)
    with pytest.raises(ValueError, match="unknown protocol 'bitrap'"):
        get_protocol("bitrap")


def test_protocols_record_each_peers_pedestrian_selection():
    peers = PIE.to_dict()["peers"]
    assert {"PIEPredict", "BiTraP", "SGNet"} <= set(peers)
    assert all("unknown" in peers[p] for p in ("PIEPredict", "BiTraP", "SGNet"))  # JAAD selection not documented


def test_the_earlier_cuts_are_named_protocols_marked_not_published():
    assert PIE.published and PCPA.published and PTINET.published
    for old, of in ((PIE_SEGMENTS, PIE), (PCPA_SHORT, PCPA)):
        assert get_protocol(old.name) is old and not old.published and old.family == of.name
        assert old.to_dict()["published"] is False and not old.join_gaps and of.join_gaps
    assert PCPA.min_track_len == 76 and PCPA_SHORT.min_track_len == 16
    (pie,), (segments,) = window_sets(PIE, 30.0), window_sets(PIE_SEGMENTS, 30.0)
    assert pie.spec.join_gaps and not segments.spec.join_gaps
    assert [s.label for s in window_sets(PCPA_SHORT, 30.0)] == ["JAAD_beh", "JAAD_all"]


# ../shared/docs/PROTOCOLS.md: SGNet's and BiTraP's loaders over jaad_data.py give pie's, the cut at gaps pie_segments'
REAL_PIE_COUNTS = {"pie": {"train": 16991, "val": 2815, "test": 13624},
                   "pie_segments": {"train": 16923, "val": 2807, "test": 13606}}


def check_real_pie_counts(tracks, split):
    for name, counts in REAL_PIE_COUNTS.items():
        (ws,) = window_sets(get_protocol(name), 30.0)
        assert len(cut_windows(tracks, ws.spec, scheme="default", split=split)) == counts[split], (name, split)


def test_real_jaad_pie_test_windows_are_the_published_loaders(jaad_all_tracks):
    check_real_pie_counts(jaad_all_tracks, "test")


@pytest.mark.slow
@pytest.mark.parametrize("split", ["train", "val"])
def test_real_jaad_pie_train_and_val_windows_are_the_published_loaders(jaad_all_tracks, split):
    check_real_pie_counts(jaad_all_tracks, split)


# A protocol written as a fixture: its definition and its registration are all a new protocol takes.
TEN_TWENTY = Protocol(
    name="ten_twenty", description="A test's own: behavioural pedestrians, 10 frames observed, 20 predicted.",
    obs_len=10, stride=10, min_track_len=0, behavioural_only=True, drop_crossing_in_obs=False,
    trajectory_metrics=("ADE", "FDE"), intention=True, horizon_frames=20, defined_at_fps=30.0, published=False)


@pytest.fixture
def ten_twenty():
    register(TEN_TWENTY, trainable=True)
    yield TEN_TWENTY
    unregister(TEN_TWENTY.name)


def test_a_new_protocol_trains_evaluates_and_predicts_unchanged(ten_twenty, tmp_path):
    from model.network.checkpoint import load_checkpoint
    from model.network.config import ModelConfig, TrainConfig
    from model.evaluation.evaluate import EvaluateConfig, run_evaluate
    from model.evaluation.report import comparison_table, markdown
    from model.serving.predict import PredictConfig, run_predict
    from model.training.train import run_train

    import data_manifest
    from model_shards import make_segment

    manifest, rng, root = data_manifest.load("jaad"), np.random.default_rng(0), tmp_path / "shards"
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    for i, split in enumerate(("train", "train", "val", "test")):
        for ped, behavioural in ((f"0_{i}_{i}b", True), (f"0_{i}_{i}", False)):
            seg = replace(make_segment(rng, manifest, clip=f"video_{i + 1:04d}", ped=ped, length=70, split=split),
                          behavioural=behavioural, label="pedestrian" if behavioural else "ped")
            schema.write_shard(root / schema.shard_relpath(seg.dataset, seg.clip, seg.ped_id, seg.segment), seg,
                               columns=columns, manifest_version=manifest.version)
    # a 70-frame track, 10 + 20 frames a window, starts every 10 frames: starts 0, 10, ..., 40 -> 5 windows
    result = run_train(TrainConfig(shards=str(root), out=str(tmp_path / "run"), protocol="ten_twenty", epochs=1,
                                   batch_size=2, threads=1, progress=False,
                                   model=ModelConfig(hidden=16, latent=8, decoder_hidden=16, attributes_hidden=8)))
    assert (result.train_windows, result.val_windows) == (2 * 5, 5)  # behavioural pedestrians only
    ckpt = load_checkpoint(result.best)
    assert (ckpt["config"]["obs_len"], ckpt["horizon"]) == (10, 20)
    evaluated = run_evaluate(EvaluateConfig(shards=root, protocol="ten_twenty", checkpoint=result.best,
                                            baselines=("constant_velocity",), samples=0, progress=False))
    (ws,) = evaluated.window_sets
    assert ws["label"] == "20f" and ws["n_windows"] == {"train": 10, "val": 5, "test": 5}
    assert {r["method"] for r in evaluated.results} >= {"constant_velocity"} and len(evaluated.results) == 2
    comparison = comparison_table(evaluated)  # its report rows: the default layout, each figure of every row
    assert comparison.splitlines()[0] == "| method | inputs | protocol | decoding | split | ADE 20f | FDE 20f |"
    assert "not a published protocol" in markdown(evaluated)
    predicted = run_predict(PredictConfig(checkpoint=result.best, shards=(root,), out=tmp_path / "p.h5", split="test"))
    assert (predicted.windows, predicted.obs_len, predicted.horizon) == (5, 10, 20)


def test_registering_makes_a_protocol_known_and_unregistering_forgets_it(ten_twenty):
    assert get_protocol("ten_twenty") is ten_twenty
    unregister("ten_twenty")
    with pytest.raises(ValueError, match="unknown protocol 'ten_twenty'"):
        get_protocol("ten_twenty")


@pytest.mark.parametrize("caller", ["model/training/train.py", "model/evaluation/evaluate.py", "model/serving/predict.py"])
def test_the_callers_ask_their_protocol_rather_than_which_protocol_it_is(caller):
    from pathlib import Path

    source = (Path(__file__).resolve().parents[1] / caller).read_text(encoding="utf-8")
    for asks in ("is PCPA", "PCPA.family", "family ==", "protocol.name ==", '== "pcpa"', "isinstance(protocol"):
        assert asks not in source, f"{caller} asks which protocol it holds: {asks!r}"
