"""Calibrated crossing probabilities: Platt scaling of the crossing logit, fitted on val after training.

A network trained with a weighted BCE (the pcpa protocol weighs crossing by
negatives / positives, about 5 on JAAD_all; the lean ptinet run by 4) ranks
windows well, but its probabilities are shifted: 0.5 does not mean even odds,
and F1 at p > 0.5 falls far below F1 at a threshold chosen on val.
Platt scaling (Platt, 1999) maps each step's logit ``l`` to ``a * l + b``
with ``a > 0``, fitted by maximum likelihood (on Platt's smoothed targets) on the val split after training
and stored in the checkpoint (key ``calibration``, :func:`as_record`); every
path that builds the network from a checkpoint applies it
(:func:`model.network.checkpoint.model_from_checkpoint`). It is monotone, so AUC and
every ranking metric are unchanged. With ``b = 0`` it is one temperature
``1 / a``.

It is fitted on what the protocols score: a window's score is its highest step
logit (:func:`model.evaluation.metrics.window_scores`, which its caller takes) against
"crossing anywhere in the horizon" (:func:`model.evaluation.metrics.window_targets`); PCPA's samples carry one
label at every step, so there a window is a sample. As ``a * l + b`` is
increasing in ``l``, the window score of the calibrated steps is the calibrated
window score. Per-step probabilities are then calibrated for the window
question, not for each step's own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_PER_CLASS = 5  # fewer val windows of a class than this: nothing to fit a likelihood on


@dataclass(frozen=True)
class Calibration:
    """``p = sigmoid(scale * logit + shift)``; the identity is ``scale=1, shift=0``. ``fitted_on``: the
    windows it was fitted on (split, count, positives, index hash) and the val NLL before and after."""

    scale: float = 1.0
    shift: float = 0.0
    fitted_on: dict | None = None

    def __post_init__(self):
        if not (np.isfinite(self.scale) and self.scale > 0 and np.isfinite(self.shift)):
            raise ValueError(f"Calibration: scale must be finite and > 0 and shift finite, got {self.scale}, {self.shift}")


IDENTITY = Calibration()


def as_record(c: Calibration) -> dict:
    """The checkpoint's ``calibration`` value: plain floats, ints and strings."""
    return {"method": "platt", "scale": float(c.scale), "shift": float(c.shift), **(c.fitted_on or {})}


def from_record(record: dict | None, *, path=None) -> Calibration:
    """The :class:`Calibration` a checkpoint records (none recorded: the identity)."""
    if record is None:
        return IDENTITY
    try:
        return Calibration(scale=float(record["scale"]), shift=float(record["shift"]),
                           fitted_on={k: v for k, v in record.items() if k not in ("method", "scale", "shift")})
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path or 'checkpoint'}: unreadable calibration record {record!r} ({e})") from None


def _nll(logit: np.ndarray, y: np.ndarray, a: float, b: float) -> float:
    z = a * logit + b
    return float(np.mean(np.logaddexp(0.0, z) - y * z))  # -log sigmoid(z) for y=1, -log(1-sigmoid(z)) for y=0


def fit_platt(logit: np.ndarray, target: np.ndarray, *, iterations: int = 100) -> tuple[float, float]:
    """``(scale, shift)`` maximising the likelihood of ``target`` (1/0; -1 left out), as Platt (1999) smooths
    it, under ``sigmoid(scale * logit + shift)``: Newton's method on the convex two-parameter logistic loss.
    A ValueError when a class has fewer than :data:`MIN_PER_CLASS` windows, or when the fitted scale
    is not positive (the logits rank crossings below non-crossings: no monotone calibration helps)."""
    logit, target = np.asarray(logit, np.float64).reshape(-1), np.asarray(target).reshape(-1)
    if logit.shape != target.shape:
        raise ValueError(f"fit_platt: {logit.size} logits for {target.size} targets")
    known = target != -1
    x, y = logit[known], (target[known] == 1).astype(np.float64)
    if not np.isfinite(x).all():
        raise ValueError("fit_platt: the logits are not all finite")
    positives, negatives = int(y.sum()), int(len(y) - y.sum())
    if min(positives, negatives) < MIN_PER_CLASS:
        raise ValueError(f"fit_platt: {positives} crossing and {negatives} not-crossing windows; "
                         f"at least {MIN_PER_CLASS} of each are needed")
    # Platt's targets, (N+ + 1) / (N+ + 2) and 1 / (N- + 2) in place of 1 and 0: a finite fit where the val
    # windows separate, which plain maximum likelihood would drive to an infinite scale.
    y = np.where(y == 1, (positives + 1) / (positives + 2), 1 / (negatives + 2))
    w = np.array([1.0, 0.0])
    design = np.stack([x, np.ones_like(x)], axis=1)
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(design @ w)))
        grad = design.T @ (p - y) / len(y)
        hess = (design * (p * (1 - p))[:, None]).T @ design / len(y) + 1e-9 * np.eye(2)
        step = np.linalg.solve(hess, grad)
        t, before = 1.0, _nll(x, y, *w)
        while _nll(x, y, *(w - t * step)) > before and t > 1e-6:  # backtracking: Newton can overshoot
            t /= 2
        w = w - t * step
        if np.abs(t * step).max() < 1e-10:
            break
    if not w[0] > 0:
        raise ValueError(f"fit_platt: the fitted scale is {w[0]:.3g}: the val logits rank crossings below "
                         "non-crossings, and no monotone calibration can help")
    return float(w[0]), float(w[1])


def fit(scores: np.ndarray, targets: np.ndarray, *, split: str, index_hash: str) -> Calibration:
    """The calibration of window scores: each window's highest step logit (N,) and its target (N,: 1, 0
    or -1 unknown) of the ``split`` windows (index hash ``index_hash``) the model was not trained on."""
    scores, targets = np.asarray(scores, np.float64), np.asarray(targets)
    scale, shift = fit_platt(scores, targets)
    known = targets != -1
    x, y = scores[known], (targets[known] == 1).astype(np.float64)
    return Calibration(scale=scale, shift=shift, fitted_on={
        "split": split, "windows": int(known.sum()), "positives": int(y.sum()), "index_hash": index_hash,
        "nll_before": _nll(x, y, 1.0, 0.0), "nll_after": _nll(x, y, scale, shift)})


def describe(c: Calibration) -> str:
    """One line for people: ``crossing calibrated on 220 val windows: logit x 0.713 -1.295 (NLL 0.55 -> 0.38)``."""
    f = c.fitted_on or {}
    return (f"crossing calibrated on {f.get('windows', '?')} {f.get('split', '?')} windows: logit x {c.scale:.3f} "
            f"{c.shift:+.3f} (NLL {f.get('nll_before', float('nan')):.4f} -> {f.get('nll_after', float('nan')):.4f})")

