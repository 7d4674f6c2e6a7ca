"""experiments/jaad/cv.py: set-ups pooled over the cross-validation folds' val reports."""
import json

import pytest

from labkit import load_script


def _report(ade: float, auc: float, regression_auc: float, inputs: str = "annotated") -> dict:
    def intention(a):
        return {"per_window": {"roc_auc": a}}
    results = []
    for ws in ("1.0s", "1.5s"):
        results += [{"method": "constant_velocity", "window_set": ws, "source": "baseline", "trajectory": {"ADE": 10.0},
                     "intention": None, "inputs": "observable", "n_windows": 100},
                    {"method": "ptinet[x]", "window_set": ws, "source": "checkpoint", "trajectory": {"ADE": ade},
                     "intention": intention(auc), "inputs": inputs, "n_windows": 100}]
    results += [{"method": m, "window_set": "1.5s", "source": "baseline", "trajectory": None, "inputs": i,
                 "intention": intention(regression_auc if i == inputs else 0.5), "n_windows": 100}
                for m, i in (("logistic_regression", "annotated"), ("logistic_regression_observable", "observable"))]
    return {"results": results}


def test_each_set_up_gets_the_mean_min_and_max_over_its_folds(tmp_path):
    cv = load_script("experiments/jaad/cv.py")
    for fold, (ade, auc, lr) in enumerate([(8.0, 0.80, 0.75), (9.0, 0.70, 0.72)]):
        (tmp_path / f"base_f{fold}.json").write_text(json.dumps(_report(ade, auc, lr)))
    (tmp_path / "obs_f0.json").write_text(json.dumps(_report(9.5, 0.66, 0.60, inputs="observable")))
    rows = cv.table(tmp_path)
    base = next(r for r in rows if r.startswith("| base |"))
    cells = [c.strip() for c in base.strip("| ").split("|")]
    assert cells[1:4] == ["annotated", "0,1", "200"]
    assert cells[4] == "0.850 [0.800, 0.900]"  # ADE x CV at 1.0 s
    assert cells[6] == "0.750 [0.700, 0.800]" and cells[7] == "0.735 [0.720, 0.750]"
    assert cells[8] == "0.015 [-0.020, 0.050]"  # paired per fold, not the difference of the means' ends
    obs = next(r for r in rows if r.startswith("| obs |"))
    assert "0.600 [0.600, 0.600]" in obs  # the observable regression for an observable model


def test_a_report_not_named_by_its_fold_is_refused(tmp_path):
    cv = load_script("experiments/jaad/cv.py")
    (tmp_path / "base.json").write_text(json.dumps(_report(8.0, 0.8, 0.7)))
    with pytest.raises(SystemExit, match="base.json"):
        cv.table(tmp_path)
