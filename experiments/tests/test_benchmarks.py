"""experiments/jaad/benchmarks.py: each protocol's table of every run, its rows, baselines and calibration column."""
import json

import pytest
import torch

from model.network.checkpoint import FORMAT, VERSION
from pipeline.resume import sha256_file
from labkit import load_script

benchmarks = load_script("experiments/jaad/benchmarks.py")


def _pcpa_report(obs_len: int, n: int, auc: float, baseline_auc: float) -> dict:
    """A pcpa report as ``ptinet evaluate`` writes it, cut to what the table reads."""
    def row(source, method, inputs, value):
        return {"source": source, "method": method, "inputs": inputs, "decoding": "deterministic",
                "window_set": s, "intention": {"per_window": {"roc_auc": value, "f1": value, "f1_at_0.5": value,
                                                              "ece": 0.1}}}
    results = []
    for s in benchmarks.PCPA_SETS:
        results += [row("checkpoint", "ptinet[x]", "observable", auc),
                    row("baseline", "logistic_regression_observable", "observable", baseline_auc)]
    return {"data": {"split": "test"}, "results": results, "checkpoint": {"calibration": None},
            "window_sets": [{"label": s, "n_windows": {"test": n}, "index_hash": {"test": f"h{n}"},
                             "spec": {"obs_len": obs_len}} for s in benchmarks.PCPA_SETS]}


def test_pcpa_rows_on_other_samples_say_so_and_the_baselines_come_from_the_benchmarks_own():
    by_inputs = {("observable", "pie windows"): {"s0": _pcpa_report(15, 300, 0.5, 0.11)},
                 ("observable", "PCPA samples of JAAD_all"): {"s0": _pcpa_report(16, 200, 0.9, 0.84)}}
    lines = benchmarks.pcpa_section(by_inputs)
    text = "\n".join(lines)
    assert "Samples (16 frames observed, the benchmark's): JAAD_beh: 200 windows" in text
    assert "the rows scored on 15-frame samples: JAAD_beh: 300 windows" in text
    assert "| ours, trained on pie windows (1 run), scored on 15-frame samples | observable | 0.50 |" in text
    assert "| ours, trained on PCPA samples of JAAD_all (1 run) | observable | 0.90 |" in text
    assert "| logistic_regression_observable | observable | 0.84 |" in text
    assert "0.11" not in text


def test_a_rows_calibrated_count_is_read_from_the_report_or_from_the_checkpoint_it_names(tmp_path):
    for name, record in (("raw.pt", None), ("fitted.pt", {"method": "platt", "scale": 0.5, "shift": -1.0})):
        torch.save({"format": FORMAT, "version": VERSION, "config": {}, "model": {}, "epoch": 1,
                    "calibration": record}, tmp_path / name)
    raw, fitted = str(tmp_path / "raw.pt"), str(tmp_path / "fitted.pt")
    recorded = {"path": raw, "sha256": "0" * 64, "calibration": {"method": "platt"}}  # the record wins
    older = {"path": fitted, "sha256": sha256_file(fitted)}  # a report before the record: the file it names
    changed = {"path": raw, "sha256": "0" * 64}  # the file named is not the one scored: cannot tell
    gone = {"path": str(tmp_path / "gone.pt"), "sha256": "0" * 64}
    assert benchmarks.calibrated_count({"s0": {"checkpoint": recorded}, "s1": {"checkpoint": older}}) == "2/2"
    assert benchmarks.calibrated_count({"s0": {"checkpoint": {**recorded, "calibration": None}},
                                        "s1": {"checkpoint": older}}) == "1/2"
    assert benchmarks.calibrated_count({"s0": {"checkpoint": older}, "s1": {"checkpoint": changed}}) == "?"
    assert benchmarks.calibrated_count({"s0": {"checkpoint": gone}}) == "?"


def test_the_calibrated_column_closes_each_pcpa_row():
    by_inputs = {("observable", "PCPA samples of JAAD_all"): {"s0": _pcpa_report(16, 200, 0.9, 0.84),
                                                              "s1": _pcpa_report(16, 200, 0.9, 0.84)}}
    lines = benchmarks.pcpa_section(by_inputs)
    head = next(line for line in lines if line.startswith("| method"))
    ours = next(line for line in lines if line.startswith("| ours"))
    baseline = next(line for line in lines if line.startswith("| logistic_regression_observable"))
    assert head.endswith("| calibrated |") and ours.endswith("| 0/2 |") and baseline.endswith("| - |")


def test_a_report_whose_checkpoint_moved_into_the_zoo_finds_it_there_by_sha256(tmp_path, monkeypatch):
    from model import zoo

    monkeypatch.setattr(zoo, "ZOO", tmp_path)
    torch.save({"format": FORMAT, "version": VERSION, "config": {}, "model": {}, "epoch": 1,
                "calibration": {"method": "platt", "scale": 0.5, "shift": -1.0}}, tmp_path / "named.pt")
    sha = sha256_file(tmp_path / "named.pt")
    (tmp_path / "named.json").write_text(json.dumps({k: None for k in zoo.CARD_KEYS} | {
        "name": "named", "file": "named.pt", "sha256": sha}), encoding="utf-8")
    moved = {"path": str(tmp_path / "gone" / "best.pt"), "sha256": sha}
    assert benchmarks.committed_file(moved) == tmp_path / "named.pt"
    assert benchmarks.calibrated_count({"s0": {"checkpoint": moved}}) == "1/1"
    assert benchmarks.committed_file({**moved, "sha256": "0" * 64}) is None


def test_reports_of_an_unpublished_protocol_never_reach_the_tables(tmp_path):
    import json

    for seed, protocol in (("s0", {"name": "pie", "published": True}), ("s1", {"name": "pie_segments", "published": False}),
                           ("s2", {"name": "pie"})):  # s2: a report written before protocols said so
        (tmp_path / f"eval_pie_observable_{seed}.json").write_text(json.dumps({"protocol": protocol}))
    assert sorted(benchmarks.runs(tmp_path)["pie"][("observable", "pie windows")]) == ["s0", "s2"]
