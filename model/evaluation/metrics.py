"""Evaluation metrics: pure numpy functions over a whole split at once.

Every function takes all windows of a split together and pools over them;
nothing here is averaged per batch (a mean of per-batch F1 scores is not the
F1 of the split, see ``tests/test_metrics.py``). Definitions follow
``docs/PROTOCOLS.md``:

* boxes are ``[x1, y1, x2, y2]`` in original-image pixels, shaped (N, n, 4):
  N windows, n future steps; the centre is ``((x1 + x2) / 2, (y1 + y2) / 2)``;
* ``ADE`` / ``FDE``: mean Euclidean centre distance over all windows and steps /
  at the last step (pixels); ``MSE@k``: mean squared error over windows, the
  first k steps and the 4 coordinates; ``C_MSE`` / ``CF_MSE``: mean squared
  centre error over windows, all steps / the last step, and the 2 coordinates
  (pixels^2);
* best-of-K: per window the minimum over K sampled futures, then the mean;
* intention: crossing (1) is the positive class, unknown (-1) targets are left
  out; per future step and per window (crossing anywhere in the horizon).

Undefined values (e.g. recall with no positive target) are ``nan``.
"""
from __future__ import annotations

import re
from typing import Callable

import numpy as np

TRAJECTORY_METRICS = ("ADE", "FDE", "MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE")
_MSE_AT = re.compile(r"^MSE@(\d+)$")


def centres(boxes: np.ndarray) -> np.ndarray:
    """Box centres (..., 2) of boxes (..., 4) ``[x1, y1, x2, y2]``."""
    boxes = np.asarray(boxes, dtype=np.float64)
    return (boxes[..., :2] + boxes[..., 2:4]) / 2.0


def _check_boxes(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    if true.ndim != 3 or true.shape[-1] != 4:
        raise ValueError(f"true boxes must have shape (N, n, 4), got {true.shape}")
    if pred.shape != true.shape:
        raise ValueError(f"predicted boxes must have the shape of the true boxes {true.shape}, got {pred.shape}")
    return pred, true


def _per_window_fn(name: str) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The per-window error (N,) behind a metric name; the pooled metric is its mean."""
    if name == "ADE":
        return lambda p, t: np.linalg.norm(centres(p) - centres(t), axis=-1).mean(axis=1)
    if name == "FDE":
        return lambda p, t: np.linalg.norm(centres(p[:, -1]) - centres(t[:, -1]), axis=-1)
    if name == "C_MSE":
        return lambda p, t: ((centres(p) - centres(t)) ** 2).mean(axis=(1, 2))
    if name == "CF_MSE":
        return lambda p, t: ((centres(p[:, -1]) - centres(t[:, -1])) ** 2).mean(axis=1)
    m = _MSE_AT.match(name)
    if m:
        k = int(m.group(1))

        def mse_k(p, t):
            if not 1 <= k <= t.shape[1]:
                raise ValueError(f"{name} needs at least {k} future steps, got {t.shape[1]}")
            return ((p[:, :k] - t[:, :k]) ** 2).mean(axis=(1, 2))

        return mse_k
    raise ValueError(f"unknown trajectory metric {name!r}; expected one of {TRAJECTORY_METRICS} or MSE@k")


def per_window(pred: np.ndarray, true: np.ndarray, name: str) -> np.ndarray:
    """Per-window error (N,) of metric ``name`` for boxes (N, n, 4)."""
    pred, true = _check_boxes(pred, true)
    return _per_window_fn(name)(pred, true)


def _pooled(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else float("nan")


def ade(pred: np.ndarray, true: np.ndarray) -> float:
    """Average displacement error of box centres (pixels), pooled over windows and steps."""
    return _pooled(per_window(pred, true, "ADE"))


def fde(pred: np.ndarray, true: np.ndarray) -> float:
    """Final displacement error of box centres at the last step (pixels)."""
    return _pooled(per_window(pred, true, "FDE"))


def trajectory_metrics(pred: np.ndarray, true: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    """Each named metric (see :data:`TRAJECTORY_METRICS`) pooled over the split."""
    pred, true = _check_boxes(pred, true)
    return {name: _pooled(_per_window_fn(name)(pred, true)) for name in names}


def best_of_k(samples: np.ndarray, true: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    """Best-of-K metrics: per window the minimum over the K samples (K, N, n, 4), then the mean.

    The minimum is taken per metric, as BiTraP and SGNet do.
    """
    samples = np.asarray(samples, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    if samples.ndim != 4 or samples.shape[1:] != true.shape:
        raise ValueError(f"samples must have shape (K, *{true.shape}), got {samples.shape}")
    out = {}
    for name in names:
        fn = _per_window_fn(name)
        best = np.full(true.shape[0], np.inf)
        for k in range(samples.shape[0]):
            best = np.minimum(best, fn(*_check_boxes(samples[k], true)))
        out[name] = _pooled(best) if samples.shape[0] else float("nan")
    return out


def endpoint_diversity(samples: np.ndarray) -> float:
    """How far apart K sampled futures (K, N, n, 4) end: per window the mean distance between the box centres
    of every pair of samples at the last step, then the mean over windows, in px (0: the samples agree)."""
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != 4 or samples.shape[-1] != 4:
        raise ValueError(f"samples must have shape (K, N, n, 4), got {samples.shape}")
    k = samples.shape[0]
    if k < 2 or not samples.shape[1]:
        return float("nan")
    ends = centres(samples[:, :, -1])  # (K, N, 2)
    gaps = np.linalg.norm(ends[:, None] - ends[None, :], axis=-1)  # (K, K, N)
    return float(gaps.sum(axis=(0, 1)).mean() / (k * (k - 1)))


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks of ``x``, ties given the mean of their ranks."""
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    upper = np.cumsum(counts)
    return (upper - (counts - 1) / 2.0)[inverse]


def roc_auc(target: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney form, ties count half); nan with one class only."""
    target, score = np.asarray(target), np.asarray(score, dtype=np.float64)
    n_pos = int((target == 1).sum())
    n_neg = len(target) - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = _average_ranks(score)
    return float((ranks[target == 1].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def average_precision(target: np.ndarray, score: np.ndarray) -> float:
    """Average precision: sum over thresholds of (R_k - R_{k-1}) * P_k; nan without positives."""
    target, score = np.asarray(target), np.asarray(score, dtype=np.float64)
    n_pos = int((target == 1).sum())
    if n_pos == 0:
        return float("nan")
    order = np.argsort(-score, kind="stable")
    s, y = score[order], (target[order] == 1).astype(np.float64)
    last_of_tie = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]
    tp = np.cumsum(y)[last_of_tie]
    fp = np.cumsum(1.0 - y)[last_of_tie]
    precision = tp / (tp + fp)
    recall = tp / n_pos
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def binary_metrics(target: np.ndarray, prob: np.ndarray, *, threshold: float = 0.5) -> dict[str, float]:
    """Classification metrics of crossing probabilities ``prob`` against targets 1/0/-1 (-1 left out).

    Returns ``n`` (known targets), ``positives``, ``positive_rate`` (class
    balance), ``accuracy``, ``balanced_accuracy``, ``precision``, ``recall``,
    ``f1`` (at ``prob >= threshold``), ``roc_auc``, ``average_precision``, and
    how well the probabilities themselves mean what they say: ``ece``
    (:func:`expected_calibration_error`, 15 bins), ``brier`` (:func:`brier_score`)
    and ``f1_at_0.5`` (F1 at ``prob >= 0.5`` whatever ``threshold`` is).
    """
    target = np.asarray(target).reshape(-1)
    prob = np.asarray(prob, dtype=np.float64).reshape(-1)
    if target.shape != prob.shape:
        raise ValueError(f"targets and probabilities must have the same size, got {target.size} and {prob.size}")
    bad = ~np.isin(target, (-1, 0, 1))
    if bad.any():
        raise ValueError(f"targets must be 1, 0 or -1 (unknown), got {np.unique(target[bad])[:5].tolist()}")
    known = target != -1
    y, p = target[known].astype(np.int64), prob[known]
    if np.isnan(p).any():
        raise ValueError("crossing probabilities contain NaN where the target is known")
    n = len(y)
    pred = p >= threshold
    tp = int((pred & (y == 1)).sum())
    fp = int((pred & (y == 0)).sum())
    fn = int((~pred & (y == 1)).sum())
    tn = int((~pred & (y == 0)).sum())
    nan = float("nan")
    recall = tp / (tp + fn) if tp + fn else nan
    specificity = tn / (tn + fp) if tn + fp else nan
    precision = tp / (tp + fp) if tp + fp else nan
    f1 = 2.0 * tp / (2 * tp + fp + fn) if tp + fn else nan
    return {
        "n": n,
        "positives": tp + fn,
        "positive_rate": (tp + fn) / n if n else nan,
        "accuracy": (tp + tn) / n if n else nan,
        "balanced_accuracy": (recall + specificity) / 2.0,
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "roc_auc": roc_auc(y, p),
        "average_precision": average_precision(y, p),
        "ece": expected_calibration_error(y, p),
        "brier": brier_score(y, p),
        "f1_at_0.5": _f1(y, p >= 0.5),
    }


def _f1(y: np.ndarray, pred: np.ndarray) -> float:
    """F1 of decisions ``pred`` against known targets ``y`` (1/0); nan without a positive target."""
    tp, fp, fn = int((pred & (y == 1)).sum()), int((pred & (y == 0)).sum()), int((~pred & (y == 1)).sum())
    return 2.0 * tp / (2 * tp + fp + fn) if tp + fn else float("nan")


def expected_calibration_error(y: np.ndarray, p: np.ndarray, *, bins: int = 15) -> float:
    """ECE of probabilities ``p`` against targets ``y`` (1/0): ``bins`` equal-width bins over [0, 1]
    (the last closed), ``sum_b n_b / N * |mean(y in b) - mean(p in b)|``; nan when empty."""
    y, p = np.asarray(y, np.float64), np.asarray(p, np.float64)
    if not len(y):
        return float("nan")
    which = np.minimum((p * bins).astype(np.int64), bins - 1)
    gap = np.abs(np.bincount(which, y, minlength=bins) - np.bincount(which, p, minlength=bins))
    return float(gap.sum() / len(y))  # sum_b n_b/N |mean_y - mean_p| = sum_b |sum_y - sum_p| / N


def reliability(y: np.ndarray, p: np.ndarray, *, bins: int = 15) -> dict[str, np.ndarray]:
    """The reliability diagram's data: per equal-width bin its ``count``, mean ``predicted`` probability
    and ``observed`` frequency of crossing (nan in an empty bin)."""
    y, p = np.asarray(y, np.float64), np.asarray(p, np.float64)
    which = np.minimum((p * bins).astype(np.int64), bins - 1)
    n = np.bincount(which, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        return {"edges": np.linspace(0.0, 1.0, bins + 1), "count": n,
                "predicted": np.bincount(which, p, minlength=bins) / n,
                "observed": np.bincount(which, y, minlength=bins) / n}


def brier_score(y: np.ndarray, p: np.ndarray) -> float:
    """Mean squared difference between probabilities ``p`` and targets ``y`` (1/0); nan when empty."""
    y, p = np.asarray(y, np.float64), np.asarray(p, np.float64)
    return float(np.mean((p - y) ** 2)) if len(y) else float("nan")


def f1_threshold(target: np.ndarray, prob: np.ndarray) -> float:
    """The threshold ``t`` at which ``prob >= t`` has the highest F1 against targets 1/0/-1
    (-1 left out), the larger ``t`` on ties; 0.5 when there is no positive target.

    Meant for a validation split: the threshold is then applied to the test split.
    """
    target = np.asarray(target).reshape(-1)
    prob = np.asarray(prob, dtype=np.float64).reshape(-1)
    if target.shape != prob.shape:
        raise ValueError(f"targets and probabilities must have the same size, got {target.size} and {prob.size}")
    known = target != -1
    y, p = target[known] == 1, prob[known]
    if not y.any():
        return 0.5
    order = np.argsort(-p, kind="stable")
    p, y = p[order], y[order]
    last = np.r_[p[1:] != p[:-1], True]  # cut only between distinct scores
    tp = np.cumsum(y)[last]
    predicted = np.flatnonzero(last) + 1
    f1 = 2.0 * tp / (predicted + y.sum())
    return float(p[last][int(np.argmax(f1))])


def window_targets(future_crossing: np.ndarray) -> np.ndarray:
    """Per-window target (N,) from per-step targets (N, n): 1 if any step crosses,
    0 if every step is known and not crossing, else -1 (unknown)."""
    fc = np.asarray(future_crossing)
    if fc.ndim != 2:
        raise ValueError(f"future crossing must have shape (N, n), got {fc.shape}")
    out = np.where((fc == 0).all(axis=1), 0, -1).astype(np.int8)
    out[(fc == 1).any(axis=1)] = 1
    return out


def window_scores(prob: np.ndarray) -> np.ndarray:
    """Per-window crossing score (N,): the largest per-step probability of the horizon."""
    prob = np.asarray(prob, dtype=np.float64)
    if prob.ndim != 2:
        raise ValueError(f"crossing probabilities must have shape (N, n), got {prob.shape}")
    return prob.max(axis=1) if prob.shape[1] else np.zeros(len(prob))


def intention_metrics(future_crossing: np.ndarray, prob: np.ndarray, *, threshold: float = 0.5) -> dict[str, dict]:
    """``per_step`` (every known future step of every window) and ``per_window`` metrics; ``per_window``
    also holds its ``reliability`` diagram's bins (:func:`reliability`, 15 bins, as lists)."""
    fc = np.asarray(future_crossing)
    prob = np.asarray(prob, dtype=np.float64)
    if prob.shape != fc.shape:
        raise ValueError(f"crossing probabilities must have shape {fc.shape}, got {prob.shape}")
    targets, scores = window_targets(fc), window_scores(prob)
    known = targets != -1
    per_window = binary_metrics(targets, scores, threshold=threshold)
    per_window["reliability"] = {k: v.tolist() for k, v in reliability(targets[known], scores[known]).items()}
    return {"per_step": binary_metrics(fc, prob, threshold=threshold), "per_window": per_window}
