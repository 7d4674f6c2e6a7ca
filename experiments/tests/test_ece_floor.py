"""experiments/jaad/ece_floor.py: the ECE of calibrated labels drawn into a report's bins."""
import json

import numpy as np
import pytest

from model.evaluation import metrics as M
from labkit import load_script


@pytest.fixture(scope="module")
def ef():
    return load_script("experiments/jaad/ece_floor.py")


def test_the_floor_is_the_ece_of_labels_drawn_from_the_probabilities(ef):
    # one bin of a single window at p: its ECE is |y - p|, so p(1 - p) + (1 - p) p = 2 p (1 - p) on average
    floor = ef.sampling_floor(np.array([1]), np.array([0.3]), rounds=20000)
    assert floor.mean() == pytest.approx(2 * 0.3 * 0.7, abs=0.01)
    # drawn labels scored by the metric itself give the same spread as the binned draw
    rng = np.random.default_rng(1)
    p = np.repeat([0.1, 0.5, 0.9], [200, 100, 50]) + 0.001
    direct = [M.expected_calibration_error(rng.random(len(p)) < p, p) for _ in range(2000)]
    rel = M.reliability(np.zeros(len(p)), p)
    binned = ef.sampling_floor(rel["count"], rel["predicted"])
    assert binned.mean() == pytest.approx(np.mean(direct), rel=0.05)
    # bins at 0 or 1 cost nothing; more windows, a lower floor
    assert ef.sampling_floor(np.array([50, 50]), np.array([0.0, 1.0])).max() == 0.0
    assert ef.sampling_floor(rel["count"] * 10, rel["predicted"]).mean() < binned.mean() / 2
    with pytest.raises(ValueError, match="one predicted probability per bin"):
        ef.sampling_floor(np.array([1, 2]), np.array([0.5]))


def test_platt_on_the_bins_undoes_a_monotone_miscalibration_but_not_a_ranking_one(ef):
    # windows whose true odds are the predicted odds squared and halved: a Platt map undoes it exactly
    p = np.array([0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95])
    z = np.log(p / (1 - p))
    n = np.full(len(p), 4000)
    true = 1 / (1 + np.exp(-(2 * z - np.log(2))))
    assert M.expected_calibration_error(np.repeat(true, n) > 0.5, np.repeat(p, n)) > 0.1  # far off as it is
    assert ef.platt_on_bins(n, p, np.rint(true * n) / n) < 0.005
    # observed frequencies that fall as the score rises in the middle: no monotone map fits them
    observed = np.array([0.05, 0.4, 0.1, 0.5, 0.2, 0.8, 0.9])
    assert ef.platt_on_bins(n, p, observed) > 0.05


def test_report_rows_read_the_per_window_reliability_at_1_5_s(ef, tmp_path):
    rel = {"count": [30, 0, 30], "predicted": [0.2, None, 0.6], "observed": [0.3, None, 0.5]}
    per_window = {"n": 60, "ece": 0.1, "reliability": rel}
    results = [{"window_set": "1.5s", "method": "ptinet[x]", "intention": {"per_window": per_window}},
               {"window_set": "1.0s", "method": "ptinet[x]", "intention": {"per_window": per_window}},
               {"window_set": "1.5s", "method": "majority_class", "intention": {"per_window": per_window}},
               {"window_set": "1.5s", "method": "constant_velocity", "intention": None}]
    few = {"count": [3, 0, 3], "predicted": [0.2, None, 0.6], "observed": [0.0, None, 1 / 3]}  # 1 crossing
    results.append({"window_set": "1.5s", "method": "ptinet[y]",
                    "intention": {"per_window": {"n": 6, "ece": 0.2, "reliability": few}}})
    path = tmp_path / "eval.json"
    path.write_text(json.dumps({"results": results}))
    row, unfitted = ef.report_rows(path)
    assert unfitted[0] == "ptinet[y]" and np.isnan(unfitted[4])  # too few crossings for a Platt map
    assert row[:3] == ("ptinet[x]", 60, 0.1) and len(row[3]) == ef.ROUNDS and np.isfinite(row[4])
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(SystemExit, match="bad.json: not an evaluate report"):
        ef.report_rows(bad)
