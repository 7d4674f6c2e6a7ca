"""ece_floor.md: how much of a test ECE is the test set's size, how much the map fitted on val? (issue 28, goal 3)

    python experiments/jaad/ece_floor.py REPORT.json... --out experiments/jaad/ece_floor.md

Issue 28 asks for a crossing ECE (15 equal-width bins) of at most 0.05 on the ptinet protocol's test
windows at 1.5 s. Even probabilities that are exactly right show some ECE on a finite set: a bin of n
windows whose probability is p holds a binomial count of crossings, not n * p. For each model row of the
committed evaluate reports this draws, 2,000 times, each bin's crossings from Binomial(n_b, p_b), with the
report's own bin counts n_b and mean predicted probabilities p_b (its `reliability` record), and gives the
mean and 95th percentile of the ECE that results: the floor a calibrated model would show on these windows.
It reads no shards and scores nothing anew: no look at test beyond the reports' own. Two approximations,
both stated: every window of a bin is taken at the bin's mean probability (which, for a calibrated model,
slightly overstates the binomial spread), and the windows are taken as independent (overlapping windows
of one track share their future, so the real floor is higher; calibration_val.md measures that on val).

"Platt on test" is the ECE after the Platt map (`model.network.calibration.fit_platt`, what `ptinet calibrate`
fits on val) fitted by maximum likelihood to these test windows themselves, from the same bins: about the
best a map of that family could do for these scores here. Where it is within the goal and the report's
ECE is not, the scores' ranking would allow the goal, and what misses is the map val chose; where it is
above the goal too, no map of that family would meet it. A diagnostic only: it chooses nothing.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from model.network import calibration
from model.evaluation import metrics
from pipeline.atomic import write_text_atomic

ROUNDS = 2000
WINDOW_SET = "1.5s"


def sampling_floor(count: np.ndarray, predicted: np.ndarray, *, rounds: int = ROUNDS, seed: int = 0) -> np.ndarray:
    """ECEs of ``rounds`` draws of calibrated labels into bins of ``count`` windows at ``predicted`` (nan: empty)."""
    n = np.asarray(count, np.int64)
    p = np.nan_to_num(np.asarray(predicted, np.float64))
    if len(n) != len(p):
        raise ValueError(f"expected one predicted probability per bin ({len(n)}), got {len(p)}")
    crossings = np.random.default_rng(seed).binomial(n, p, size=(rounds, len(n)))
    return np.abs(crossings - n * p).sum(axis=1) / n.sum()


def platt_on_bins(count: np.ndarray, predicted: np.ndarray, observed: np.ndarray) -> float:
    """ECE after a Platt map fitted to the binned windows themselves (each at its bin's mean probability);
    nan where no map can be fitted (too few of a class, or scores that rank crossings lower)."""
    n = np.asarray(count, np.int64)
    full = n > 0
    p = np.clip(np.asarray(predicted, np.float64)[full], 1e-6, 1 - 1e-6)
    crossings = np.rint(np.asarray(observed, np.float64)[full] * n[full]).astype(np.int64)
    logit = np.repeat(np.log(p / (1 - p)), n[full])
    target = np.concatenate([np.r_[np.ones(k), np.zeros(m - k)] for k, m in zip(crossings, n[full])])
    try:
        scale, shift = calibration.fit_platt(logit, target)
    except ValueError:
        return float("nan")
    return metrics.expected_calibration_error(target, 1 / (1 + np.exp(-(scale * logit + shift))))


def report_rows(path: Path) -> list[tuple[str, int, float, np.ndarray, float]]:
    """(method, windows, ECE, floor draws, ECE after Platt on these windows) of each row of ``path`` with a
    per-window reliability at 1.5 s."""
    rows = []
    try:  # a file that is not a report, or a row without the fields read here, is named with its file
        for r in json.loads(path.read_text())["results"]:
            per_window = (r.get("intention") or {}).get("per_window") or {}
            if r["window_set"] != WINDOW_SET or "reliability" not in per_window or r["method"] == "majority_class":
                continue
            rel = per_window["reliability"]
            rows.append((r["method"], per_window["n"], per_window["ece"],
                         sampling_floor(rel["count"], rel["predicted"]),
                         platt_on_bins(rel["count"], rel["predicted"], rel["observed"])))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(f"{path}: not an evaluate report ({err!r})") from err
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reports", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    lines = ["| report | method | windows | ECE | floor: mean | floor: 95th percentile | ECE - mean floor "
             "| Platt on test |", "|---|---|---|---|---|---|---|---|"]
    seen = set()  # the regressions are in every report of a protocol: one row each
    for path in args.reports:
        for method, n, ece, floor, oracle in report_rows(path):
            if method.startswith("ptinet[") or method not in seen:
                seen.add(method)
                platt = "-" if np.isnan(oracle) else f"{oracle:.3f}"
                lines.append(f"| {path.name} | {method} | {n} | {ece:.3f} | {floor.mean():.3f} | "
                             f"{np.quantile(floor, 0.95):.3f} | {ece - floor.mean():+.3f} | {platt} |")
    head = "\n\n".join(part.strip().replace("\n", " ") for part in __doc__.split("\n\n")[2:4])
    title = f"# The test ECE beside its sampling floor and a Platt map fitted on test (per window, {WINDOW_SET})"
    text = (f"{title}\n\n{head}\n\n"
            f"`python experiments/run_study.py --tables ece_floor`.\n\n" + "\n".join(lines) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
