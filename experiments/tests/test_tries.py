"""experiments/jaad/tries.py: the val reports of the try studies as one table per protocol, checkpoint rows only."""
import json

from labkit import load_script

tries = load_script("experiments/jaad/tries.py")


def report(protocol, label, results, created="2026-12-21T10:00:00+0000"):
    return {"protocol": {"name": protocol}, "created": created,
            "window_sets": [{"label": label, "index_hash": {"val": "abc123"}}], "results": results}


def test_each_try_gives_its_checkpoint_row_with_windows_and_index_hash(tmp_path):
    mse = dict(zip(tries.PIE, (80.0, 330.0, 1100.0, 1000.0, 4100.0)))
    base = {"source": "baseline", "window_set": "45f", "n_windows": 7, "inputs": "observable", "trajectory": mse}
    (tmp_path / "pie_observable.json").write_text(json.dumps(report("pie", "45f", [
        base, {**base, "source": "checkpoint", "trajectory": {k: v + 1 for k, v in mse.items()}}])))
    metrics = {"roc_auc": 0.61, "f1": 0.7, "precision": 0.8, "recall": 0.9}
    (tmp_path / "pcpa-beh_observable.json").write_text(json.dumps(report("pcpa", "JAAD_beh", [
        {"source": "checkpoint", "window_set": "JAAD_beh", "n_windows": 5, "inputs": "observable", "threshold": 0.5,
         "intention": {"per_window": metrics}}])))
    pie, pcpa, ptinet = tries.rows(tmp_path)
    assert pie == ["| pie_observable | observable | 7 | abc123 | 81 | 331 | 1101 | 1001 | 4101 |"]
    assert pcpa == ["| pcpa-beh_observable | JAAD_beh | observable | 5 | abc123 | 0.610 | 0.700 | 0.800 | 0.900 | 0.500 |"]


def test_a_ptinet_try_sets_ade_beside_constant_velocity_and_crossing_beside_the_regressions(tmp_path):
    def row(method, source, ws, ade=None, auc=None, inputs="observable"):
        return {"method": method, "source": source, "window_set": ws, "n_windows": 9, "inputs": inputs,
                "trajectory": {"ADE": ade} if ade else None,
                "intention": {"per_window": {"roc_auc": auc, "f1": 0.5, "positive_rate": 0.25}} if auc else None}

    results = [row("constant_velocity", "baseline", "1.0s", ade=20.0), row("constant_velocity", "baseline", "1.5s", ade=40.0),
               row("ptinet[best]", "checkpoint", "1.0s", ade=17.0, auc=0.6), row("ptinet[best]", "checkpoint", "1.5s", ade=30.0, auc=0.7),
               row("logistic_regression_observable", "baseline", "1.5s", auc=0.62)]
    (tmp_path / "ptinet_observable.json").write_text(json.dumps(report("ptinet", "1.5s", results)))
    _, _, ptinet = tries.rows(tmp_path)
    assert ptinet == ["| ptinet_observable | observable | 9 | 17.00 (0.850) | 30.00 (0.750) | 0.700 | 0.500 | 0.250 | 0.620 | - |"]


def test_keep_earlier_carries_the_rows_of_tries_without_a_report_and_a_new_report_replaces_its_row(tmp_path, monkeypatch):
    folder, out = tmp_path / "tries", tmp_path / "tries.md"
    folder.mkdir()
    metrics = {"roc_auc": 0.61, "f1": 0.7, "precision": 0.8, "recall": 0.9}
    (folder / "pcpa-all_b.json").write_text(json.dumps(report("pcpa", "JAAD_all", [
        {"source": "checkpoint", "window_set": "JAAD_all", "n_windows": 5, "inputs": "observable", "threshold": 0.5,
         "intention": {"per_window": metrics}}])))
    out.write_text("# x\n\n## PCPA (goal)\n\n| try | subset |\n|---|---|\n"
                   "| pcpa-all_a | JAAD_beh | old a |\n| pcpa-all_a | JAAD_all | old a |\n| pcpa-all_b | JAAD_all | old b |\n")
    monkeypatch.setattr("sys.argv", ["tries.py", str(folder), "--out", str(out), "--keep-earlier"])
    tries.main()
    table = [line for line in out.read_text().splitlines() if line.startswith("| pcpa")]
    assert table == ["| pcpa-all_a | JAAD_beh | old a |", "| pcpa-all_a | JAAD_all | old a |",
                     "| pcpa-all_b | JAAD_all | observable | 5 | abc123 | 0.610 | 0.700 | 0.800 | 0.900 | 0.500 |"]
    assert "Tries kept from an earlier run of this command: 1 (" in out.read_text()


def test_a_pcpa_try_scored_before_the_per_sample_threshold_says_so(tmp_path):
    row = {"source": "checkpoint", "window_set": "JAAD_all", "n_windows": 5, "inputs": "observable", "threshold": 0.25,
           "intention": {"per_window": {"roc_auc": 0.9, "f1": 0.7, "precision": 0.8, "recall": 0.6}}}
    (tmp_path / "old.json").write_text(json.dumps(report("pcpa", "JAAD_all", [row], created="2026-12-20T10:28:15+0000")))
    (tmp_path / "new.json").write_text(json.dumps(report("pcpa", "JAAD_all", [row], created="2026-12-20T12:47:45+0000")))
    recorded = report("pcpa", "JAAD_all", [row], created="2026-12-20T10:28:15+0000")
    recorded["window_sets"][0]["threshold_on"] = "per_window"  # its own record outweighs its date
    (tmp_path / "recorded.json").write_text(json.dumps(recorded))
    _, pcpa, _ = tries.rows(tmp_path)
    assert [r.rsplit("|", 2)[1] for r in pcpa] == [" 0.250 ", " 0.250 (per step) ", " 0.250 "]
