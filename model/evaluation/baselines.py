"""Baselines scored in the same run, on the same windows, as the model.

Trajectory baselines map observed boxes (N, m, 4) to future boxes (N, n, 4),
in original-image pixels, each coordinate ``[x1, y1, x2, y2]`` on its own:

* ``constant_velocity``: the mean displacement per frame over the observation
  (``(b[m-1] - b[0]) / (m - 1)``), continued from the last observed box;
* ``linear_regression``: per coordinate a least-squares line over the observed
  frame indices, extrapolated;
* ``stationary``: the last observed box, repeated.

Intention baselines are fitted on the train split and give a crossing
probability per future step (N, n):

* ``majority_class``: the more frequent per-step target of the train split;
* ``logistic_regression``: L2-regularised logistic regression (sklearn's
  objective with ``C = 1``, solved by Newton's method in numpy) on the
  observed context features of :class:`ContextEncoder`, fitted on per-window
  targets (crossing anywhere in the horizon); its probability is given to
  every future step.
* ``logistic_regression_observable``: the same on what a car has online
  (the ``observable`` input set): the ego vehicle's state, the motion cues and
  where the last observed box is; what a network on those inputs must beat.
"""
from __future__ import annotations

from functools import partial
from typing import Callable

import numpy as np

from pipeline.record import PER_FRAME_GROUPS

from model.network.config import INPUT_SETS
from .metrics import window_targets
from model.windows.cut import Windows


def _check_obs(obs_boxes: np.ndarray, horizon: int) -> np.ndarray:
    obs = np.asarray(obs_boxes, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[-1] != 4 or obs.shape[1] < 1:
        raise ValueError(f"observed boxes must have shape (N, m >= 1, 4), got {obs.shape}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 frame, got {horizon}")
    return obs


def constant_velocity(obs_boxes: np.ndarray, horizon: int) -> np.ndarray:
    """Future boxes (N, horizon, 4) at the observation's mean velocity per frame."""
    obs = _check_obs(obs_boxes, horizon)
    m = obs.shape[1]
    velocity = (obs[:, -1] - obs[:, 0]) / (m - 1) if m > 1 else np.zeros_like(obs[:, -1])
    steps = np.arange(1, horizon + 1, dtype=np.float64)[None, :, None]
    return obs[:, -1:, :] + velocity[:, None, :] * steps


def linear_regression(obs_boxes: np.ndarray, horizon: int) -> np.ndarray:
    """Future boxes (N, horizon, 4) from a least-squares line per coordinate over the observation."""
    obs = _check_obs(obs_boxes, horizon)
    m = obs.shape[1]
    t = np.arange(m, dtype=np.float64)
    t_mean = t.mean()
    y_mean = obs.mean(axis=1, keepdims=True)
    tc = (t - t_mean)[None, :, None]
    denom = float((tc**2).sum())
    slope = (tc * (obs - y_mean)).sum(axis=1, keepdims=True) / denom if denom else np.zeros_like(y_mean)
    future_t = np.arange(m, m + horizon, dtype=np.float64)[None, :, None]
    return y_mean + slope * (future_t - t_mean)


def stationary(obs_boxes: np.ndarray, horizon: int) -> np.ndarray:
    """Future boxes (N, horizon, 4): the last observed box at every step."""
    obs = _check_obs(obs_boxes, horizon)
    return np.repeat(obs[:, -1:, :], horizon, axis=1)


TRAJECTORY: dict[str, Callable[[np.ndarray, int], np.ndarray]] = {
    "constant_velocity": constant_velocity,
    "linear_regression": linear_regression,
    "stationary": stationary,
}


class ContextEncoder:
    """Observed context of each window as a feature matrix (N, F), its layout fitted on train windows.

    Raw columns, ``inputs="annotated"``: the last observed step of every
    per-frame group (behaviour, scene, ego, appearance), the static attributes,
    and three motion cues (centre velocity per frame in x and y over the
    observation and the log ratio of last to first box height, all relative to
    the mean box height). ``inputs="observable"``: the last step of the ego
    group, the motion cues, and the last observed box's centre and height in
    pixels (where the pedestrian is and how near; without the annotated groups
    that is most of what is left to go on).
    A raw column whose train values are at most ``max_levels`` small integers
    is one-hot encoded over the values seen in train (unknown or unseen: all
    zeros); any other column is standardised, with unknown (NaN) set to the
    train mean.
    """

    def __init__(self, *, inputs: str = "annotated", max_levels: int = 12):
        if inputs not in INPUT_SETS:
            raise ValueError(f"ContextEncoder.inputs: expected one of {tuple(INPUT_SETS)}, got {inputs!r}")
        self.inputs, self.max_levels = inputs, max_levels
        self.layout: list[tuple[str, np.ndarray | tuple[float, float]]] = []

    def raw(self, windows: Windows) -> np.ndarray:
        observable = self.inputs == "observable"
        groups = INPUT_SETS["observable"] if observable else PER_FRAME_GROUPS
        parts = [windows.groups[g][:, -1, :] for g in groups if g in windows.groups]
        obs = windows.obs_boxes.astype(np.float64)
        height = np.maximum(obs[..., 3] - obs[..., 1], 1.0)
        scale = height.mean(axis=1)
        centre = (obs[..., :2] + obs[..., 2:4]) / 2.0
        m = obs.shape[1]
        velocity = (centre[:, -1] - centre[:, 0]) / max(m - 1, 1) / scale[:, None]
        growth = np.log(height[:, -1] / height[:, 0])
        parts.append(np.column_stack([centre[:, -1], height[:, -1]]) if observable else windows.attributes)
        parts.append(np.column_stack([velocity, growth]))
        return np.concatenate([np.asarray(p, dtype=np.float64).reshape(len(windows), -1) for p in parts], axis=1)

    def fit(self, windows: Windows) -> "ContextEncoder":
        if len(windows) == 0:
            raise ValueError("cannot fit the context encoder on 0 windows")
        x = self.raw(windows)
        self.layout = []
        for j in range(x.shape[1]):
            col = x[:, j]
            known = col[np.isfinite(col) & (col != -1)]
            levels = np.unique(known)
            if len(levels) <= self.max_levels and np.all(levels == np.round(levels)):
                self.layout.append(("onehot", levels))
            else:
                mean = float(known.mean()) if known.size else 0.0
                std = float(known.std()) if known.size else 1.0
                self.layout.append(("numeric", (mean, std if std > 0 else 1.0)))
        return self

    def transform(self, windows: Windows) -> np.ndarray:
        if not self.layout:
            raise ValueError("ContextEncoder.transform called before fit")
        x = self.raw(windows)
        if x.shape[1] != len(self.layout):
            raise ValueError(f"windows have {x.shape[1]} raw context columns, the encoder was fitted on {len(self.layout)}")
        cols = []
        for j, (kind, info) in enumerate(self.layout):
            col = x[:, j]
            if kind == "onehot":
                cols.append((col[:, None] == info[None, :]).astype(np.float64))
            else:
                mean, std = info
                cols.append(((np.where(np.isfinite(col), col, mean) - mean) / std)[:, None])
        return np.concatenate(cols, axis=1) if cols else np.zeros((len(windows), 0))


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


class LogisticRegression:
    """Binary logistic regression minimising ``0.5 |w|^2 + C * sum(log loss)`` (intercept not penalised).

    The objective of scikit-learn's ``LogisticRegression(C=C)``; solved by
    Newton's method. ``fit(x (N, F), y (N,) in {0, 1})``, ``predict_proba(x) -> (N,)``.
    """

    def __init__(self, *, c: float = 1.0, tol: float = 1e-10, max_iter: int = 100):
        if c <= 0:
            raise ValueError(f"C must be > 0, got {c}")
        self.c, self.tol, self.max_iter = c, tol, max_iter
        self.coef = np.zeros(0)
        self.intercept = 0.0

    def fit(self, x: np.ndarray, y: np.ndarray) -> "LogisticRegression":
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if x.ndim != 2 or y.shape != (x.shape[0],):
            raise ValueError(f"expected x (N, F) and y (N,), got {x.shape} and {y.shape}")
        if not np.isin(y, (0.0, 1.0)).all():
            raise ValueError("targets must be 0 or 1")
        xb = np.column_stack([x, np.ones(len(x))])
        reg = np.ones(xb.shape[1])
        reg[-1] = 0.0
        w = np.zeros(xb.shape[1])
        for _ in range(self.max_iter):
            p = _sigmoid(xb @ w)
            grad = self.c * xb.T @ (p - y) + reg * w
            hess = self.c * (xb.T * (p * (1 - p))) @ xb + np.diag(reg) + 1e-12 * np.eye(len(w))
            step = np.linalg.solve(hess, grad)
            w -= step
            if np.max(np.abs(step)) < self.tol:
                break
        self.coef, self.intercept = w[:-1], float(w[-1])
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(self.coef):
            raise ValueError(f"expected x (N, {len(self.coef)}), got {x.shape}")
        return _sigmoid(x @ self.coef + self.intercept)


class MajorityClass:
    """Predicts the more frequent known per-step target of the train windows, as probability 1 or 0."""

    def __init__(self):
        self.positive_rate = float("nan")

    def fit(self, train: Windows) -> "MajorityClass":
        fc = train.future_crossing
        known = fc[fc != -1]
        if known.size == 0:
            raise ValueError("majority class: the train split has no known crossing target")
        self.positive_rate = float((known == 1).mean())
        return self

    def predict(self, windows: Windows) -> np.ndarray:
        """Crossing probability (N, n)."""
        value = 1.0 if self.positive_rate > 0.5 else 0.0
        return np.full(windows.future_crossing.shape, value)


class LogisticIntention:
    """Logistic regression on :class:`ContextEncoder` features of ``inputs``, one probability per window."""

    def __init__(self, *, inputs: str = "annotated", c: float = 1.0):
        self.encoder = ContextEncoder(inputs=inputs)
        self.model = LogisticRegression(c=c)

    def fit(self, train: Windows) -> "LogisticIntention":
        y = window_targets(train.future_crossing)
        keep = y != -1
        if not keep.any():
            raise ValueError("logistic regression: the train split has no window with a known target")
        if len(np.unique(y[keep])) < 2:
            raise ValueError("logistic regression: the train split has windows of one class only")
        self.encoder.fit(train.subset(np.flatnonzero(keep)))
        self.model.fit(self.encoder.transform(train.subset(np.flatnonzero(keep))), y[keep])
        return self

    def predict(self, windows: Windows) -> np.ndarray:
        """Crossing probability (N, n): the window's probability at every future step."""
        p = self.model.predict_proba(self.encoder.transform(windows)) if len(windows) else np.zeros(0)
        return np.repeat(p[:, None], windows.future_crossing.shape[1], axis=1)


INTENTION = {"majority_class": MajorityClass, "logistic_regression": LogisticIntention,
             "logistic_regression_observable": partial(LogisticIntention, inputs="observable")}
# The input set each intention baseline needs (the trajectory ones read boxes alone: observable).
# The majority class reads nothing but the training labels' prior.
INTENTION_INPUTS = {"majority_class": "observable", "logistic_regression": "annotated",
                    "logistic_regression_observable": "observable"}
BASELINES = (*TRAJECTORY, *INTENTION)


def check_names(names) -> tuple[str, ...]:
    """Validate baseline names; an empty selection means all."""
    names = tuple(names) or BASELINES
    unknown = [n for n in names if n not in BASELINES]
    if unknown:
        raise ValueError(f"unknown baseline {unknown[0]!r}; expected one of {', '.join(BASELINES)}")
    return names
