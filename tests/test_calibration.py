"""model/network/calibration.py: Platt scaling of the crossing logit, fitted on val, stored, applied and monotone."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from click.testing import CliRunner

import cli
import data_manifest
from model.network import calibration
from model.evaluation import metrics as M
from model.network.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from model.network.config import ModelConfig, TrainConfig
from model.evaluation.evaluate import EvaluateConfig, run_evaluate
from model.training.train import calibrate_checkpoint, run_train
from model_shards import make_segment
from pipeline.record import PER_FRAME_GROUPS
from pipeline.schema import shard_relpath, write_shard

TINY = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4)


def test_platt_recovers_the_scale_and_shift_that_made_the_labels():
    rng = np.random.default_rng(0)
    logit = rng.normal(0, 2, size=20000)
    y = (rng.random(20000) < 1 / (1 + np.exp(-(0.5 * logit - 1.0)))).astype(np.int8)
    scale, shift = calibration.fit_platt(logit, y)
    assert scale == pytest.approx(0.5, abs=0.05) and shift == pytest.approx(-1.0, abs=0.06)
    y[:100] = -1  # unknown targets are left out
    assert calibration.fit_platt(logit, y)[0] == pytest.approx(scale, abs=0.02)


def test_separable_val_windows_get_a_finite_fit_from_platts_targets():
    logit = np.r_[np.linspace(-4, -2, 50), np.linspace(2, 4, 50)]  # every crossing above every other window
    y = np.r_[np.zeros(50), np.ones(50)]
    scale, shift = calibration.fit_platt(logit, y)
    assert 0 < scale < 3 and abs(shift) < 0.1  # plain likelihood has no maximum here: its scale would run off
    assert 1 / (1 + np.exp(-(scale * 3 + shift))) == pytest.approx(51 / 52, abs=0.02)  # Platt's target for 50


def test_platt_refuses_what_it_cannot_fit():
    with pytest.raises(ValueError, match="at least 5 of each"):
        calibration.fit_platt(np.arange(10.0), np.r_[np.zeros(8), np.ones(2)])
    with pytest.raises(ValueError, match="rank crossings below non-crossings"):
        calibration.fit_platt(np.arange(20.0), np.r_[np.ones(10), np.zeros(10)])
    with pytest.raises(ValueError, match="scale must be finite and > 0"):
        calibration.Calibration(scale=0.0)


def test_the_window_score_is_calibrated_and_the_ranking_kept():
    rng = np.random.default_rng(1)
    logits = rng.normal(-1, 1.5, size=(400, 5))
    fc = np.zeros((400, 5), np.int8)
    fc[rng.random(400) < 1 / (1 + np.exp(-(2.0 * logits.max(axis=1) + 1.5))), 3:] = 1
    c = calibration.fit(M.window_scores(logits), M.window_targets(fc), split="val", index_hash="h")
    assert c.fitted_on["nll_after"] < c.fitted_on["nll_before"] and c.fitted_on["windows"] == 400
    raw, calibrated = 1 / (1 + np.exp(-logits)), 1 / (1 + np.exp(-(c.scale * logits + c.shift)))
    assert M.roc_auc(M.window_targets(fc), M.window_scores(raw)) == M.roc_auc(M.window_targets(fc),
                                                                           M.window_scores(calibrated))
    record = calibration.as_record(c)
    assert calibration.from_record(json.loads(json.dumps(record))) == c  # plain data, round trip
    assert calibration.from_record(None) == calibration.IDENTITY


def test_ece_and_brier_by_hand():
    y = np.array([1, 0, 1, 1, 0])
    p = np.array([0.9, 0.1, 0.55, 0.4, 0.6])
    # 15 bins of width 1/15: each probability is alone in its bin (13, 1, 8, 6, 9)
    assert M.expected_calibration_error(y, p) == pytest.approx((0.1 + 0.1 + 0.45 + 0.6 + 0.6) / 5)
    assert M.brier_score(y, p) == pytest.approx((0.01 + 0.01 + 0.2025 + 0.36 + 0.36) / 5)
    # one bin holding two: |mean y - mean p| weighted by its share
    assert M.expected_calibration_error(np.array([1, 0]), np.array([0.51, 0.53])) == pytest.approx(abs(0.5 - 0.52))
    assert M.expected_calibration_error(np.array([1]), np.array([1.0])) == 0.0  # p = 1 is in the last bin
    m = M.binary_metrics(y, p, threshold=0.3)
    assert m["f1"] == pytest.approx(6 / 7) and m["f1_at_0.5"] == pytest.approx(2 / 3)
    r = M.reliability(y, p)
    assert r["count"].sum() == 5 and r["count"][13] == 1 and r["observed"][13] == 1.0


def write_tracks(root, splits: dict[str, int], *, flip_test: bool = False, length: int = 140):
    """Tracks of 140 frames that start crossing at frame 84: each val track gives two not-crossing and three
    crossing windows of 1.5 s (stride 16). ``flip_test`` inverts the test tracks' crossing labels."""
    manifest = data_manifest.load("jaad")
    rng = np.random.default_rng(0)
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    i = 0
    for split, n in splits.items():
        for _ in range(n):
            i += 1
            seg = make_segment(rng, manifest, clip=f"video_{i:04d}", ped=f"0_{i}_{i}b", length=length, split=split)
            if flip_test and split == "test":
                seg = replace(seg, crossing=(1 - seg.crossing).astype(np.int8))
            write_shard(root / shard_relpath(seg.dataset, seg.clip, seg.ped_id, 0), seg, columns=columns,
                        manifest_version=manifest.version)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("calibration")
    write_tracks(root / "shards", {"train": 4, "val": 4, "test": 2})
    result = run_train(TrainConfig(shards=str(root / "shards"), out=str(root / "run"), epochs=1, threads=1,
                                   train_stride=4, progress=False, model=TINY))
    return root, result


def test_training_ends_by_calibrating_best_pt_on_val(run):
    root, result = run
    assert result.calibration.startswith("crossing calibrated on") and "val windows" in result.calibration
    record = load_checkpoint(result.best)["calibration"]
    assert record["split"] == "val" and record["nll_after"] <= record["nll_before"]
    model, _ = model_from_checkpoint(load_checkpoint(result.best))
    assert model.crossing_calibration.tolist() == pytest.approx([record["scale"], record["shift"]])


def test_the_fit_reads_val_only_and_leaves_the_auc_alone(run, tmp_path):
    root, result = run
    again = tmp_path / "again.pt"
    calibrate_checkpoint(result.best, str(root / "shards"), out=again)
    first = load_checkpoint(again)["calibration"]
    # the test pedestrians with opposite labels: none is in the fit, so the same calibration comes out
    flipped = tmp_path / "flipped"
    write_tracks(flipped, {"train": 4, "val": 4, "test": 2}, flip_test=True)
    calibrate_checkpoint(result.best, str(flipped), out=tmp_path / "b.pt")
    assert load_checkpoint(tmp_path / "b.pt")["calibration"] == first
    # raw and calibrated probabilities rank the val windows alike
    raw = load_checkpoint(again)
    raw.pop("calibration")
    save_checkpoint(tmp_path / "raw.pt", raw)
    scores = {}
    for name in ("raw.pt", "again.pt"):
        report = run_evaluate(EvaluateConfig(shards=root / "shards", checkpoint=tmp_path / name, split="val",
                                             baselines=(), samples=0, progress=False)).to_dict()
        (row,) = [r for r in report["results"] if r["window_set"] == "1.5s"]
        scores[name] = row["intention"]["per_window"]
    assert scores["raw.pt"]["roc_auc"] == pytest.approx(scores["again.pt"]["roc_auc"], abs=1e-12)
    assert scores["again.pt"]["brier"] <= scores["raw.pt"]["brier"] + 1e-9
    assert {"ece", "brier", "f1_at_0.5"} <= set(scores["again.pt"])


def test_calibrate_refuses_shards_whose_val_windows_differ(run, tmp_path):
    root, result = run
    other = tmp_path / "other"
    write_tracks(other, {"train": 4, "val": 3, "test": 2})
    with pytest.raises(ValueError, match="not the ones the run was validated on"):
        calibrate_checkpoint(result.best, str(other), out=tmp_path / "x.pt")
    assert not (tmp_path / "x.pt").exists()


def test_the_command(run, tmp_path):
    root, result = run
    out = tmp_path / "c.pt"
    res = CliRunner().invoke(cli.main, ["calibrate", str(result.best), str(root / "shards"), "--out", str(out),
                                        "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "crossing calibrated on" in res.output and "calibration" in load_checkpoint(out)
    bad = CliRunner().invoke(cli.main, ["calibrate", str(root / "shards" / "nope.pt"), str(root / "shards")])
    assert bad.exit_code == 2


def test_every_path_from_the_checkpoint_applies_the_calibration(run, tmp_path):
    """predict_windows (evaluate, predict), the online Predictor and the TorchScript export: the stored
    scale and shift, not the raw logit."""
    from model.serving.export import export_checkpoint, load_exported
    from model.network.infer import array_batch
    from model.serving.online import Predictor
    from model.windows.cut import WindowSpec, load_windows
    from pipeline.schema import list_shards

    root, result = run
    ckpt = load_checkpoint(result.best)
    ckpt["calibration"] = {**ckpt["calibration"], "scale": 0.5, "shift": 1.25}
    save_checkpoint(tmp_path / "c.pt", ckpt)
    model, _ = model_from_checkpoint(ckpt)
    raw_model, _ = model_from_checkpoint({**ckpt, "calibration": None})
    w = load_windows(list_shards(root / "shards"), WindowSpec(obs_len=16, horizon=45), scheme="default", split="val")
    batch = array_batch(w, slice(0, 8))
    with torch.no_grad():
        raw = raw_model(batch, horizon=45, sample=False)["cross_logit"]
        expected = torch.sigmoid(0.5 * raw + 1.25)
        np.testing.assert_allclose(torch.sigmoid(model(batch, horizon=45, sample=False)["cross_logit"]), expected,
                                   rtol=0, atol=1e-6)
    online = Predictor.from_checkpoint(tmp_path / "c.pt")
    np.testing.assert_allclose(online.forward(batch)[1], expected, rtol=0, atol=1e-6)
    export_checkpoint(tmp_path / "c.pt", tmp_path / "c.ts", fmt="torchscript")
    forward, _ = load_exported(tmp_path / "c.ts")
    np.testing.assert_allclose(forward(batch)[1], expected, rtol=0, atol=1e-6)


def test_the_evaluate_report_says_which_calibration_it_scored(run, tmp_path):
    """A calibration fitted after a report was made changes its ECE and F1@0.5: the report records the one
    its probabilities had (None: raw), in the JSON and the Markdown."""
    from model.evaluation.report import markdown

    root, result = run
    ckpt = load_checkpoint(result.best)
    save_checkpoint(tmp_path / "raw.pt", {**ckpt, "calibration": None})
    save_checkpoint(tmp_path / "calibrated.pt", ckpt)
    scored = {name: run_evaluate(EvaluateConfig(shards=root / "shards", split="val", checkpoint=tmp_path / name,
                                                samples=0, baselines=(), progress=False))
              for name in ("raw.pt", "calibrated.pt")}
    assert scored["raw.pt"].to_dict()["checkpoint"]["calibration"] is None
    assert "raw crossing probabilities" in markdown(scored["raw.pt"])
    assert scored["calibrated.pt"].to_dict()["checkpoint"]["calibration"] == ckpt["calibration"]
    assert "crossing calibrated on" in markdown(scored["calibrated.pt"])
    eces = [next(r for r in s.results if r["window_set"] == "1.5s")["intention"]["per_window"]["ece"]
            for s in scored.values()]
    assert eces[0] != eces[1]  # what the record says made a difference to the figures
