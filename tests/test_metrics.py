"""Metrics against hand-computed cases, sklearn, and the pooled-versus-per-batch trap."""
import math

import numpy as np
import pytest
from sklearn import metrics as skm

from model.evaluation import metrics as M


def boxes(n_windows=3, steps=45, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 1000, (n_windows, steps, 2))
    wh = rng.uniform(20, 200, (n_windows, steps, 2))
    return np.concatenate([xy, xy + wh], axis=-1)


def test_perfect_predictor_scores_zero():
    t = boxes()
    got = M.trajectory_metrics(t.copy(), t, M.TRAJECTORY_METRICS)
    assert got == {name: 0.0 for name in M.TRAJECTORY_METRICS}


def test_known_offset_scores_exactly_that():
    t = boxes()
    shifted = t + np.array([3.0, 4.0, 3.0, 4.0])  # centre moves by (3, 4): distance 5
    got = M.trajectory_metrics(shifted, t, M.TRAJECTORY_METRICS)
    assert got["ADE"] == pytest.approx(5.0) and got["FDE"] == pytest.approx(5.0)
    assert got["MSE@15"] == pytest.approx((9 + 16) / 2)  # mean over x1, y1, x2, y2
    assert got["C_MSE"] == pytest.approx(12.5) and got["CF_MSE"] == pytest.approx(12.5)


def test_fde_and_mse_at_k_use_their_steps_only():
    t = np.zeros((2, 45, 4))
    p = t.copy()
    p[:, 30:, :] = 2.0  # error only after step 30
    p[:, -1, [0, 2]] = 6.0  # last step: centre x off by 6, y off by 2
    got = M.trajectory_metrics(p, t, ("MSE@15", "MSE@30", "MSE@45", "CF_MSE"))
    assert got["MSE@15"] == 0.0 and got["MSE@30"] == 0.0
    assert got["MSE@45"] == pytest.approx((14 * 4 * 4 + (36 + 4 + 36 + 4)) / (45 * 4))
    assert M.fde(p, t) == pytest.approx(math.hypot(6, 2))
    assert got["CF_MSE"] == pytest.approx((36 + 4) / 2)


def test_ade_pools_over_windows_and_steps():
    t = np.zeros((2, 2, 4))
    p = t.copy()
    p[0, 0, [0, 2]] = 8.0  # one step of one window off by 8
    assert M.ade(p, t) == pytest.approx(8 / 4)


def test_shape_mismatch_names_both_shapes():
    with pytest.raises(ValueError, match=r"\(2, 5, 4\)"):
        M.ade(np.zeros((2, 4, 4)), np.zeros((2, 5, 4)))
    with pytest.raises(ValueError, match="MSE@45 needs at least 45"):
        M.trajectory_metrics(np.zeros((1, 15, 4)), np.zeros((1, 15, 4)), ("MSE@45",))
    with pytest.raises(ValueError, match="unknown trajectory metric"):
        M.trajectory_metrics(np.zeros((1, 2, 4)), np.zeros((1, 2, 4)), ("RMSE",))


def test_best_of_k_takes_the_minimum_per_window_then_the_mean():
    t = np.zeros((2, 3, 4))
    samples = np.zeros((3, 2, 3, 4))
    samples[0, 0] += 10.0  # window 0: samples off by 10, 2, 6 -> best 2
    samples[1, 0] += 2.0
    samples[2, 0] += 6.0
    samples[0, 1] += 1.0  # window 1: off by 1, 4, 4 -> best 1
    samples[1:, 1] += 4.0
    got = M.best_of_k(samples, t, ("ADE", "MSE@3"))
    assert got["ADE"] == pytest.approx((2 + 1) / 2 * math.sqrt(2))  # every coordinate off: centre (d, d)
    assert got["MSE@3"] == pytest.approx((4 + 1) / 2)
    # the per-window minimum differs from the best sample overall
    overall = min(M.ade(samples[k], t) for k in range(3))
    assert got["ADE"] < overall


def test_binary_metrics_agree_with_sklearn():
    rng = np.random.default_rng(3)
    y = rng.integers(0, 2, 500)
    p = np.clip(y * 0.3 + rng.uniform(0, 0.7, 500), 0, 1).round(2)  # rounded: many ties
    y_with_unknown = np.r_[y, [-1] * 20]
    p_with_unknown = np.r_[p, rng.uniform(0, 1, 20)]
    got = M.binary_metrics(y_with_unknown, p_with_unknown)
    hard = p >= 0.5
    assert got["n"] == 500 and got["positives"] == int(y.sum())
    assert got["accuracy"] == pytest.approx(skm.accuracy_score(y, hard))
    assert got["balanced_accuracy"] == pytest.approx(skm.balanced_accuracy_score(y, hard))
    assert got["precision"] == pytest.approx(skm.precision_score(y, hard))
    assert got["recall"] == pytest.approx(skm.recall_score(y, hard))
    assert got["f1"] == pytest.approx(skm.f1_score(y, hard))
    assert got["roc_auc"] == pytest.approx(skm.roc_auc_score(y, p))
    assert got["average_precision"] == pytest.approx(skm.average_precision_score(y, p))


def test_undefined_metrics_are_nan():
    got = M.binary_metrics(np.zeros(4, int), np.full(4, 0.2))
    assert math.isnan(got["recall"]) and math.isnan(got["roc_auc"]) and math.isnan(got["average_precision"])
    assert got["accuracy"] == 1.0 and got["positive_rate"] == 0.0
    with pytest.raises(ValueError, match="1, 0 or -1"):
        M.binary_metrics(np.array([2, 0]), np.array([0.1, 0.2]))


def test_pooled_f1_differs_from_mean_of_per_batch_f1():
    # batch A: 1 positive, found (F1 1.0); batch B: 9 positives, 1 found, 1 false alarm.
    y_a, p_a = np.array([1, 0]), np.array([0.9, 0.1])
    y_b = np.array([1] * 9 + [0])
    p_b = np.array([0.9] + [0.1] * 8 + [0.9])
    per_batch = np.mean([M.binary_metrics(y_a, p_a)["f1"], M.binary_metrics(y_b, p_b)["f1"]])
    pooled = M.binary_metrics(np.r_[y_a, y_b], np.r_[p_a, p_b])["f1"]
    assert pooled == pytest.approx(skm.f1_score(np.r_[y_a, y_b], np.r_[p_a, p_b] >= 0.5))
    assert per_batch == pytest.approx((1.0 + 2 / 11) / 2)
    assert pooled == pytest.approx(2 * 2 / (2 * 2 + 1 + 8))
    assert abs(pooled - per_batch) > 0.2


def test_window_targets_and_scores():
    fc = np.array([[0, 0, 1], [0, 0, 0], [0, -1, 0], [-1, -1, -1]])
    np.testing.assert_array_equal(M.window_targets(fc), [1, 0, -1, -1])
    prob = np.array([[0.1, 0.2, 0.7], [0.1, 0.1, 0.3], [0.9, 0.9, 0.9], [0.5, 0.5, 0.5]])
    np.testing.assert_allclose(M.window_scores(prob), [0.7, 0.3, 0.9, 0.5])
    got = M.intention_metrics(fc, prob)
    assert got["per_window"]["n"] == 2 and got["per_window"]["accuracy"] == 1.0
    assert got["per_step"]["n"] == 8 and got["per_step"]["positives"] == 1


def test_f1_threshold_is_the_best_cut_between_distinct_scores():
    y = np.array([1, 0, 1, 0, 0, -1])
    p = np.array([0.9, 0.8, 0.7, 0.2, 0.2, 0.95])
    t = M.f1_threshold(y, p)
    assert t == 0.7  # predicts 0.9, 0.8, 0.7: F1 = 4/5, better than 0.9 alone (2/3) or everything (4/6)
    assert skm.f1_score(y[y != -1], p[y != -1] >= t) == pytest.approx(0.8)
    assert M.f1_threshold(np.zeros(3), np.array([0.1, 0.2, 0.3])) == 0.5


def test_endpoint_diversity_is_the_mean_pairwise_distance_of_the_last_centres():
    box = np.zeros((1, 3, 4))
    box[..., 2:] = 10.0  # a 10 x 10 box at the origin, three steps
    moved = box.copy()
    moved[:, -1, [0, 2]] += 6.0
    moved[:, -1, [1, 3]] += 8.0  # its last centre 10 px away
    assert M.endpoint_diversity(np.stack([box, moved])) == pytest.approx(10.0)
    assert M.endpoint_diversity(np.stack([box, box, box])) == 0.0
    three = np.stack([box, moved, box])  # pairs: 10, 0, 10 -> 20 / 3
    assert M.endpoint_diversity(three) == pytest.approx(20.0 / 3)
    assert np.isnan(M.endpoint_diversity(box[None]))
    with pytest.raises(ValueError, match=r"shape \(K, N, n, 4\)"):
        M.endpoint_diversity(box)
