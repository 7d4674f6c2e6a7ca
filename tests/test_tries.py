"""results/jaad/tries.py: the val reports of run.sh `tries` as one table per protocol, checkpoint rows only."""
import json

from scriptkit import load_script

tries = load_script("results/jaad/tries.py")


def report(protocol, label, results):
    return {"protocol": {"name": protocol}, "window_sets": [{"label": label, "index_hash": {"val": "abc123"}}], "results": results}


def test_each_try_gives_its_checkpoint_row_with_windows_and_index_hash(tmp_path):
    mse = dict(zip(tries.PIE, (80.0, 330.0, 1100.0, 1000.0, 4100.0)))
    base = {"source": "baseline", "window_set": "45f", "n_windows": 7, "inputs": "observable", "trajectory": mse}
    (tmp_path / "pie_observable.json").write_text(json.dumps(report("pie", "45f", [
        base, {**base, "source": "checkpoint", "trajectory": {k: v + 1 for k, v in mse.items()}}])))
    metrics = {"roc_auc": 0.61, "f1": 0.7, "precision": 0.8, "recall": 0.9}
    (tmp_path / "pcpa-beh_observable.json").write_text(json.dumps(report("pcpa", "JAAD_beh", [
        {"source": "checkpoint", "window_set": "JAAD_beh", "n_windows": 5, "inputs": "observable", "threshold": 0.5,
         "intention": {"per_window": metrics}}])))
    pie, pcpa = tries.rows(tmp_path)
    assert pie == ["| pie_observable | observable | 7 | abc123 | 81 | 331 | 1101 | 1001 | 4101 |"]
    assert pcpa == ["| pcpa-beh_observable | JAAD_beh | observable | 5 | abc123 | 0.610 | 0.700 | 0.800 | 0.900 | 0.500 |"]
