"""The evaluate stage on synthetic shards: baselines, a fake model, the leakage audit."""
import math
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import f1_score

from model.network.checkpoint import load_checkpoint
from model.evaluation.evaluate import EvaluateConfig, LeakageError, Method, MethodOutput, run_evaluate
from pipeline.resume import sha256_file
from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def write_track(root, *, clip, ped, t, split, crossing_from=None, speed=2.0, walking=1.0):
    """A pedestrian moving right at ``speed`` px/frame; crossing from frame ``crossing_from`` on."""
    x = (100 + speed * np.arange(t)).astype(np.float32)
    boxes = np.stack([x, x * 0 + 300, x + 40, x * 0 + 400], 1)
    crossing = np.zeros(t, np.int8)
    if crossing_from is not None:
        crossing[crossing_from:] = 1
    groups = {g: np.zeros((t, 1), np.float32) for g in PER_FRAME_GROUPS}
    groups["behaviour"][:] = walking
    seg = TrackSegment(
        dataset="jaad", clip=clip, ped_id=ped, segment=0, label="pedestrian", behavioural=True, fps=30.0,
        image_size=(1920, 1080), frames=np.arange(t, dtype=np.int32), boxes=boxes,
        occlusion=np.zeros(t, np.int8), crossing=crossing, groups=groups, attributes=np.zeros(1, np.float32),
        intention=math.nan, splits={"default": split, "other": "train"},
    )
    schema.write_shard(root / schema.shard_relpath("jaad", clip, ped, 0), seg, columns={}, manifest_version=1)


@pytest.fixture
def shards(tmp_path):
    root = tmp_path / "shards"
    i = 0
    for split, n_clips in (("train", 4), ("val", 1), ("test", 2)):
        for c in range(n_clips):
            i += 1
            for p in range(3):
                crosses = p != 0
                write_track(root, clip=f"video_{i:04d}", ped=f"{p}b", t=64 + 16 * p, split=split,
                            crossing_from=40 if crosses else None, walking=float(crosses))
    return root


def test_baselines_on_the_ptinet_protocol(shards):
    result = run_evaluate(EvaluateConfig(shards=shards))
    sets = {w["label"]: w for w in result.window_sets}
    # per clip: tracks of 64, 80, 96 frames -> 0.5 s starts 0,16,32 | 0,...,48 | 0,...,64, less those
    # whose observation reaches frame 40 of the two crossing tracks (starts 32, 48 | 32, 48, 64).
    assert sets["0.5s"]["n_windows"] == {"train": 4 * 7, "val": 7, "test": 2 * 7}
    assert sets["0.5s"]["dropped_crossing_in_obs"]["test"] == 2 * 5
    assert all(len(h) == 16 for h in sets["1.5s"]["index_hash"].values())
    assert sets["1.5s"]["threshold_on"] is None  # one fixed threshold (0.5), chosen by no rule
    rows = {(r["method"], r["window_set"]): r for r in result.results}
    cv = rows[("constant_velocity", "1.0s")]
    assert cv["trajectory"]["ADE"] == pytest.approx(0.0, abs=1e-4)  # straight lines: exact
    assert rows[("stationary", "1.0s")]["trajectory"]["FDE"] == pytest.approx(2.0 * 30, rel=1e-5)
    assert cv["intention"] is None and rows[("majority_class", "0.5s")]["trajectory"] is None
    logistic = rows[("logistic_regression", "1.5s")]["intention"]["per_window"]
    assert logistic["n"] == 10 and logistic["accuracy"] == 1.0  # at 1.5 s walking separates the classes
    assert result.data["audit"]["clips"] == {"train": 4, "val": 1, "test": 2, "none": 0}


def test_pie_protocol_scores_mse_only(shards):
    result = run_evaluate(EvaluateConfig(shards=shards, protocol="pie", baselines=("stationary", "majority_class")))
    (ws,) = result.window_sets
    assert ws["label"] == "45f" and ws["kept_with_crossing_in_obs"]["test"] > 0
    (row,) = result.results  # the intention baseline has nothing to score under `pie`
    assert set(row["trajectory"]) == {"MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"}
    # stationary: x error 2k px at step k on x1 and x2; centre error 2k on x
    k = np.arange(1, 46)
    assert row["trajectory"]["MSE@45"] == pytest.approx(np.mean((2.0 * k) ** 2) / 2, rel=1e-5)
    assert row["trajectory"]["CF_MSE"] == pytest.approx((2.0 * 45) ** 2 / 2, rel=1e-5)


def test_the_evaluator_pools_intention_over_the_whole_split(shards):
    rng = np.random.default_rng(0)
    seen = {}

    def predict(w):
        p = rng.uniform(0, 1, w.future_crossing.shape)
        seen[w.spec.horizon] = (w.future_crossing.copy(), p)
        boxes = w.future_boxes.astype(np.float64) + 1.0
        samples = np.stack([w.future_boxes + d for d in (5.0, 0.5, 3.0)]).astype(np.float64)
        return MethodOutput(boxes=boxes, crossing_prob=p, sampled_boxes=samples)

    result = run_evaluate(EvaluateConfig(shards=shards, baselines=("stationary",), samples=3),
                          extra_methods=[Method("fake", "checkpoint", predict)])
    rows = {(r["method"], r["decoding"], r["horizon_frames"]): r for r in result.results}
    y, p = seen[15]
    known = y.reshape(-1) != -1
    expected = f1_score(y.reshape(-1)[known], p.reshape(-1)[known] >= 0.5)
    assert rows[("fake", "deterministic", 15)]["intention"]["per_step"]["f1"] == pytest.approx(expected)
    assert rows[("fake", "deterministic", 15)]["trajectory"]["ADE"] == pytest.approx(math.sqrt(2))
    assert rows[("fake", "best_of_3", 15)]["trajectory"]["ADE"] == pytest.approx(0.5 * math.sqrt(2), rel=1e-5)
    # the samples end 4.5, 2 and 2.5 px apart in x and in y: their mean pairwise distance is 3 * sqrt(2)
    assert rows[("fake", "best_of_3", 15)]["endpoint_diversity_px"] == pytest.approx(3 * math.sqrt(2), rel=1e-5)
    assert "endpoint_diversity_px" not in rows[("fake", "deterministic", 15)]


def test_leakage_is_refused(shards):
    write_track(shards, clip="video_0001", ped="9b", t=64, split="test")  # video_0001 is a train clip
    with pytest.raises(LeakageError, match="video_0001"):
        run_evaluate(EvaluateConfig(shards=shards))


def test_config_and_input_errors(tmp_path, shards):
    with pytest.raises(ValueError, match="no shards"):
        run_evaluate(EvaluateConfig(shards=tmp_path / "empty"))
    with pytest.raises(ValueError, match="no split for scheme 'ptinet70'"):
        run_evaluate(EvaluateConfig(shards=shards, split_scheme="ptinet70"))
    with pytest.raises(ValueError, match="split must be one of"):
        EvaluateConfig(shards=shards, split="dev")
    with pytest.raises(ValueError, match="unknown baseline"):
        EvaluateConfig(shards=shards, baselines=("kalman",))
    with pytest.raises(ValueError, match="nothing to evaluate"):
        EvaluateConfig(shards=shards, baselines=())


def test_an_empty_split_is_noted_and_scores_nan(shards):
    # under scheme "other" every clip is in train, so its test split is empty
    result = run_evaluate(EvaluateConfig(shards=shards, split_scheme="other", baselines=("stationary",)))
    assert sum("the test split has no window" in n for n in result.notes) == 3
    assert all(r["n_windows"] == 0 and math.isnan(r["trajectory"]["ADE"]) for r in result.results)


def test_a_baseline_that_cannot_fit_is_noted_not_fatal(tmp_path):
    for i, split in enumerate(("train", "test")):
        write_track(tmp_path, clip=f"video_{i:04d}", ped="0b", t=64, split=split)  # nobody crosses in train
    result = run_evaluate(EvaluateConfig(shards=tmp_path, baselines=("logistic_regression", "stationary")))
    assert [r["method"] for r in result.results] == ["stationary"] * 3
    assert sum("logistic_regression skipped: " in n and "one class only" in n for n in result.notes) == 3


def tiny_checkpoint(tmp_path, **train):
    """best.pt of a one-epoch run of a tiny model on shards written to ``tmp_path / "shards"``."""
    import torch

    from model.network.config import ModelConfig, TrainConfig
    from model.training.train import run_train
    from model_shards import make_shards

    torch.set_num_threads(1)
    make_shards(tmp_path / "shards", tracks=4, length=80)
    tiny = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4)
    return run_train(TrainConfig(shards=str(tmp_path / "shards"), out=str(tmp_path / "run"), epochs=1, threads=1,
                                 progress=False, model=tiny, **train)).best


def test_a_trained_checkpoint_is_scored_beside_the_baselines(tmp_path):
    ckpt = tiny_checkpoint(tmp_path)
    result = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", split="val", checkpoint=ckpt, samples=4,
                                         baselines=("constant_velocity",)))
    assert result.checkpoint["sha256"] == sha256_file(ckpt)
    assert result.checkpoint["trained_code"] == load_checkpoint(ckpt)["code"]  # the commit it was trained at
    rows = {(r["method"], r["decoding"], r["window_set"]) for r in result.results}
    assert ("ptinet[best]", "deterministic", "1.5s") in rows and ("ptinet[best]", "best_of_4", "0.5s") in rows
    assert any("trained or validated on the 'val' split itself" in n for n in result.notes)
    pie = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", split="val", checkpoint=ckpt, samples=0,
                                      protocol="pie", baselines=("stationary",)))
    assert any("trained on 16 observed frames; the 'pie' protocol observes 15" in n for n in pie.notes)
    assert not any("its decoder runs on" in n for n in result.notes)  # trained for 1.5 s, scored up to 1.5 s
    assert [r["decoding"] for r in pie.results if r["source"] == "checkpoint"] == ["deterministic"]
    model_rows = [r for r in result.results if r["method"] == "ptinet[best]"]
    for det, best in zip(model_rows[::2], model_rows[1::2]):
        assert det["decoding"] == "deterministic" and best["decoding"] == "best_of_4"
        assert det["n_windows"] == best["n_windows"] > 0 and det["intention"]["per_step"]["n"] > 0
        assert all(np.isfinite(v) and v > 0 for v in (*det["trajectory"].values(), *best["trajectory"].values()))


def test_horizons_past_the_trained_one_are_noted(tmp_path):
    ckpt = tiny_checkpoint(tmp_path, horizon_s=0.5)
    result = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", split="val", checkpoint=ckpt, samples=0,
                                         baselines=("constant_velocity",)))
    past = [n for n in result.notes if "its decoder runs on" in n]
    assert past == ["1.0s: the checkpoint was trained for 15 future frames; its decoder runs on to 30 here",
                    "1.5s: the checkpoint was trained for 15 future frames; its decoder runs on to 45 here"]
    assert {r["window_set"] for r in result.results if r["source"] == "checkpoint"} == {"0.5s", "1.0s", "1.5s"}


def test_the_checkpoints_training_clips_may_not_be_evaluated():
    from model.evaluation.evaluate import audit_checkpoint
    from pipeline.shard_index import ShardHeader, ShardIndex

    def header(clip, splits):
        return ShardHeader(path=Path(f"{clip}.h5"), dataset="jaad", clip=clip, ped_id="0_1_1b",
                           behavioural=True, fps=30.0, image_size=(1920, 1080),
                           n_frames=60, splits=splits, has_frames=False, flow_signature=None, has_checksum=True)

    index = ShardIndex((header("video_0001", {"default": "test", "ptinet70": "train"}),
                        header("video_0002", {"default": "train", "ptinet70": "test"})))
    ptinet70 = {"config": {"scheme": "ptinet70", "train_split": "train", "val_split": "val"}}
    with pytest.raises(LeakageError, match="trained with scheme 'ptinet70'.*'video_0001'"):
        audit_checkpoint(ptinet70, index, scheme="default", split="test", path="best.pt")
    ok = audit_checkpoint(ptinet70, index, scheme="ptinet70", split="test", path="best.pt")
    assert ok["checkpoint_clips_in_evaluated_split"] == 0 and not ok["evaluated_split_seen_in_training"]
    on_val = audit_checkpoint(ptinet70, index, scheme="ptinet70", split="train", path="best.pt")
    assert on_val["evaluated_split_seen_in_training"]


def test_the_command_line(shards, tmp_path):
    import json

    from click.testing import CliRunner

    from cli import evaluate_cmd, main
    from model.evaluation.baselines import BASELINES

    choices = next(p for p in evaluate_cmd.params if p.name == "baselines").type.choices
    assert tuple(choices) == BASELINES
    out = tmp_path / "e.json"
    res = CliRunner().invoke(main, ["evaluate", str(shards), "--baseline", "stationary", "--out", str(out),
                                    "--out", str(tmp_path / "e.md")])
    assert res.exit_code == 0, res.output
    assert "| stationary | observable | deterministic | 1.5s |" in res.output
    assert {r["method"] for r in json.loads(out.read_text())["results"]} == {"stationary"}
    assert (tmp_path / "e.md").read_text().startswith("# Evaluation")
    bad = CliRunner().invoke(main, ["evaluate", str(shards), "--split-scheme", "nope"])
    # refused as an option, before any shard is read: the manifests' schemes are the choices
    assert bad.exit_code == 2 and "'nope' is not one of 'all_videos', 'default'" in bad.output


def test_device_names_are_checked(shards):
    with pytest.raises(ValueError, match="device must be auto, cpu, cuda or cuda:N, got 'tpu'"):
        EvaluateConfig(shards=shards, device="tpu")
    assert EvaluateConfig(shards=shards, device="auto").device == "auto"


def test_a_threshold_chosen_on_val_is_applied_to_test(shards):
    def predict(w):  # crossing steps score 0.3, the others 0.1: only a threshold in (0.1, 0.3] separates them
        return MethodOutput(crossing_prob=np.where(w.future_crossing == 1, 0.3, 0.1))

    fixed = run_evaluate(EvaluateConfig(shards=shards, baselines=("stationary",)),
                         extra_methods=[Method("fake", "checkpoint", predict)])
    chosen = run_evaluate(EvaluateConfig(shards=shards, baselines=("stationary",), threshold=None),
                          extra_methods=[Method("fake", "checkpoint", predict)])
    at = {r["window_set"]: r for r in fixed.results if r["method"] == "fake"}
    val = {r["window_set"]: r for r in chosen.results if r["method"] == "fake"}
    assert at["1.5s"]["threshold"] == 0.5 and at["1.5s"]["intention"]["per_step"]["f1"] == 0.0
    assert val["1.5s"]["threshold"] == pytest.approx(0.3)
    assert val["1.5s"]["intention"]["per_step"]["f1"] == 1.0
    rule = {w["label"]: w["threshold_on"] for w in chosen.window_sets}
    assert rule == {"0.5s": "per_step", "1.0s": "per_step", "1.5s": "per_step"}  # the paper's, under ptinet
    with pytest.raises(ValueError, match="threshold must be in"):
        EvaluateConfig(shards=shards, threshold=1.5)


def test_the_command_line_takes_a_val_threshold(shards):
    from click.testing import CliRunner

    from cli import main

    res = CliRunner().invoke(main, ["evaluate", str(shards), "--baseline", "logistic_regression", "--threshold", "val"])
    assert res.exit_code == 0, res.output
    bad = CliRunner().invoke(main, ["evaluate", str(shards), "--threshold", "high"])
    assert bad.exit_code == 2 and "expected a probability in (0, 1) or 'val'" in bad.output


def test_reports_hold_no_absolute_paths(tmp_path, monkeypatch):
    from model.evaluation.evaluate import portable_path

    (tmp_path / "work" / "runs").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "work")
    assert portable_path(tmp_path / "work" / "runs" / "best.pt") == "runs/best.pt"
    assert portable_path("runs") == "runs"
    assert portable_path(tmp_path / "elsewhere" / "shards") == "shards"  # outside: the name; the hashes say the rest


def test_unknown_columns_blank_one_input_for_every_method(tmp_path):
    import data_manifest
    from model.evaluation.evaluate import set_unknown
    from model.windows.cut import WindowSpec, load_windows
    from model_shards import make_shards

    manifest = data_manifest.load("jaad")
    paths = make_shards(tmp_path / "s", tracks=3, length=80, val=1)
    w = load_windows(paths, WindowSpec(obs_len=16, horizon=15, stride=16))
    i = manifest.column_names("attributes").index("motion_direction")
    j = manifest.column_names("behaviour").index(manifest.column_names("behaviour")[0])
    blank = set_unknown(w, manifest, ("attributes.motion_direction", f"behaviour.{manifest.column_names('behaviour')[0]}"))
    assert (blank.attributes[:, i] == -1).all() and (w.attributes[:, i] >= 0).all()  # the input is left as it was
    assert (blank.groups["behaviour"][:, :, j] == -1).all()
    others = np.delete(np.arange(w.attributes.shape[1]), i)
    assert np.array_equal(blank.attributes[:, others], w.attributes[:, others])
    with pytest.raises(ValueError, match="jaad has no attributes column 'heading'"):
        set_unknown(w, manifest, ("attributes.heading",))
    with pytest.raises(ValueError, match="expected GROUP.COLUMN"):
        EvaluateConfig(shards=tmp_path, unknown_columns=("motion_direction",))

    seen = []
    probe = Method("probe", "baseline", lambda x: seen.append(x.attributes[:, i].copy()) or
                   MethodOutput(boxes=np.repeat(x.obs_boxes[:, -1:], x.spec.horizon, 1).astype(np.float64)))
    result = run_evaluate(EvaluateConfig(shards=tmp_path / "s", split="val", baselines=("constant_velocity",),
                                         unknown_columns=("attributes.motion_direction",), progress=False),
                          extra_methods=[probe])
    assert seen and all((a == -1).all() for a in seen)
    assert any("attributes.motion_direction set to unknown" in n for n in result.notes)


def test_the_progress_bar_counts_methods_on_each_window_set(shards, monkeypatch):
    import model.evaluation.evaluate as ev

    bars = []

    class Recorder:
        def __init__(self, *args, total=None, disable=False, **kwargs):
            self.total, self.n = total, 0
            bars.append(self)

        def update(self, n=1):
            self.n += n

        def set_postfix_str(self, *args, **kwargs):
            pass

        def close(self):
            pass

    monkeypatch.setattr(ev, "tqdm", Recorder)
    run_evaluate(EvaluateConfig(shards=shards, baselines=("constant_velocity", "stationary", "majority_class")))
    (bar,) = bars
    assert bar.total == 3 * 3 and bar.n == bar.total  # 3 window sets x 3 methods, each counted once


@pytest.mark.parametrize("split", ["test", "val"])
def test_each_split_is_predicted_once_per_window_set(shards, split):
    """With a threshold chosen on val: the evaluated split's predictions (sampled passes and all) once,
    val's once and without sampled passes; evaluating val itself reuses its predictions."""
    calls = []

    def predict(w):
        calls.append(("predict", w.index_hash()))
        return MethodOutput(crossing_prob=np.where(w.future_crossing == 1, 0.3, 0.1))

    def deterministic(w):
        calls.append(("deterministic", w.index_hash()))
        return MethodOutput(crossing_prob=np.where(w.future_crossing == 1, 0.3, 0.1))

    result = run_evaluate(EvaluateConfig(shards=shards, split=split, baselines=("stationary",), threshold=None),
                          extra_methods=[Method("fake", "checkpoint", predict, predict_deterministic=deterministic)])
    for ws in result.window_sets:
        hashes = ws["index_hash"]
        assert calls.count(("predict", hashes[split])) == 1
        assert calls.count(("deterministic", hashes["val"])) == (1 if split == "test" else 0)
    assert len(calls) == len(result.window_sets) * (2 if split == "test" else 1)


def test_a_checkpoint_without_vae_gets_no_sampled_pass_and_the_report_says_so(tmp_path):
    import torch

    from model.network.config import ModelConfig, TrainConfig
    from model.training.train import run_train
    from model_shards import make_shards

    torch.set_num_threads(1)
    make_shards(tmp_path / "shards", tracks=4, length=80)
    tiny = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4, use_vae=False)
    ckpt = run_train(TrainConfig(shards=str(tmp_path / "shards"), out=str(tmp_path / "run"), epochs=1, threads=1,
                                 progress=False, model=tiny)).best
    result = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", split="val", checkpoint=ckpt, samples=4,
                                         baselines=("constant_velocity",)))
    decodings = {r["decoding"] for r in result.results if r["source"] == "checkpoint"}
    assert decodings == {"deterministic"}
    assert any("ptinet[best] has neither a VAE nor a future latent: its 4 sampled passes would all equal the deterministic one" in n
               for n in result.notes)


@pytest.mark.parametrize("protocol", ["ptinet", "pcpa"])
def test_both_regressions_are_in_every_crossing_protocols_report(tmp_path, protocol):
    """The linear peers of each input set (issue 27): the annotated regression and the observable one, on the
    same windows, in the report of every protocol that scores crossing."""
    from model_shards import PCPA_TRACKS, make_pcpa_shards

    tracks = [replace_split(t, "test") if t[1] == "0_4_4b" else t for t in PCPA_TRACKS]
    tracks += [("video_0005", "0_5_5b", "val", 1.0, 10 + 150), ("video_0006", "0_6_6b", "val", 0.0, -1),
               ("video_0007", "0_7_7b", "test", 0.0, -1)]
    make_pcpa_shards(tmp_path / "shards", tracks=tracks)
    report = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", protocol=protocol, samples=0, progress=False))
    scored = {(r["method"], r["window_set"]): r for r in report.results if r["intention"]}
    sets = {r["window_set"] for r in report.results}
    for ws in sets:
        for name, inputs in (("logistic_regression", "annotated"), ("logistic_regression_observable", "observable")):
            assert scored[(name, ws)]["inputs"] == inputs, (protocol, ws, name)


def replace_split(track: tuple, split: str) -> tuple:
    clip, ped, _, intention, crossing_point = track
    return clip, ped, split, intention, crossing_point


def test_a_pcpa_threshold_is_chosen_on_vals_samples_not_their_steps(tmp_path):
    """PCPA scores each sample once, by its highest step probability: the val threshold is the one of best
    per-sample F1 (a per-step choice would cut inside the samples' rising probabilities)."""
    from model.evaluation import metrics as M
    from model_shards import PCPA_TRACKS, make_pcpa_shards

    tracks = [replace_split(t, "test") if t[1] == "0_4_4b" else t for t in PCPA_TRACKS]
    tracks += [("video_0005", "0_5_5b", "val", 1.0, 10 + 150), ("video_0006", "0_6_6b", "val", 0.0, -1)]
    make_pcpa_shards(tmp_path / "shards", tracks=tracks)

    def rising(w):  # crossing samples rise from 0.2 to 0.6 over the horizon, the others from 0.1 to 0.4
        top = np.where(w.future_crossing[:, :1] == 1, 0.6, 0.4)
        return MethodOutput(crossing_prob=np.linspace(0.0, 1.0, w.future_crossing.shape[1])[None] * (top - top / 3) + top / 3)

    calls = []

    def recording(w):  # called on test, then on val for the threshold
        calls.append(w)
        return rising(w)

    report = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", protocol="pcpa", baselines=("majority_class",),
                                         samples=0, threshold=None, progress=False),
                          extra_methods=[Method("rising", "checkpoint", recording)])
    rows = {r["window_set"]: r for r in report.results if r["method"] == "rising"}
    assert rows["JAAD_beh"]["threshold"] == pytest.approx(0.6)
    assert rows["JAAD_beh"]["intention"]["per_window"]["f1"] == 1.0
    val = calls[1]
    assert set(np.unique(val.future_crossing)) == {0, 1}
    per_step = M.f1_threshold(val.future_crossing, rising(val).crossing_prob)
    assert per_step != pytest.approx(0.6)  # what the threshold was before: the test tells the two apart
    assert {w["threshold_on"] for w in report.window_sets} == {"per_window"}  # the report says which rule it was


def test_a_model_that_samples_only_its_future_gets_best_of_k_rows_with_their_spread(tmp_path):
    from dataclasses import replace as swap

    import torch

    from model.network.config import ModelConfig, TrainConfig
    from model.training.train import run_train
    from model_shards import make_shards

    torch.set_num_threads(1)
    make_shards(tmp_path / "shards", tracks=4, length=80)
    tiny = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4, use_vae=False, future_latent=3)
    ckpt = run_train(TrainConfig(shards=str(tmp_path / "shards"), out=str(tmp_path / "run"), epochs=1, threads=1,
                                 progress=False, model=tiny)).best
    config = EvaluateConfig(shards=tmp_path / "shards", split="val", checkpoint=ckpt, samples=3, baselines=())
    rows = {(r["decoding"], r["window_set"]): r for r in run_evaluate(config).results}
    best, det = rows[("best_of_3", "1.5s")], rows[("deterministic", "1.5s")]
    assert best["endpoint_diversity_px"] > 0
    assert best["n_windows"] == det["n_windows"] > 0 and np.isfinite(best["trajectory"]["ADE"])
    assert not any("neither a VAE" in n for n in run_evaluate(swap(config, samples=2)).notes)
