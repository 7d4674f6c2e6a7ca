"""threshold_val.md: where a calibrated crossing model puts its threshold of best F1 (issue 28, goal 3)

    python experiments/jaad/threshold_val.py SHARDS CHECKPOINT... --out experiments/jaad/threshold_val.md

Issue 28 asks, on the ptinet test set, for ECE <= 0.05 and for F1 at p >= 0.5 within 0.02 of F1 at the val
threshold. For probabilities that are calibrated, the threshold of best F1 is half that best F1 (Lipton,
Elkan and Naryanaswamy, "Optimal thresholding of classifiers to maximize F1 measure", ECML PKDD 2014): a
window scored p adds p expected true positives, and it raises F1 = 2 TP / (predicted + positives) exactly
when p > F1 / 2. So a calibrated model whose best F1 is about 0.55 has its best threshold near 0.28, and
F1 at 0.5 stays within 0.02 of the best only if few windows score between the two. This table measures
that on the val split's ptinet-protocol windows at 1.5 s, for the committed checkpoints (scored with the
calibration each records, as `ptinet evaluate` scores them) and for the two logistic regressions (fitted on
the train split's protocol windows, as `ptinet evaluate` fits them; maximum likelihood, so calibrated on
train). Never touches test.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from model.evaluation import baselines, metrics
from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.windows.protocols import PTINET, window_sets
from model.network.infer import predict_windows
from model.windows.cut import cut_windows
from pipeline.atomic import write_text_atomic
from pipeline.shard_index import index_shards, read_tracks

REGRESSIONS = ("logistic_regression", "logistic_regression_observable")


def row(name: str, calibrated: str, future_crossing: np.ndarray, prob: np.ndarray) -> str:
    """One table row from val per-step targets (N, n) and probabilities (N, n) of windows with a known target."""
    target, score = metrics.window_targets(future_crossing), metrics.window_scores(prob)
    best = metrics.f1_threshold(target, score)
    per_step = metrics.f1_threshold(future_crossing, prob)  # the threshold `ptinet evaluate` applies (threshold_on)
    m = {t: metrics.binary_metrics(target, score, threshold=t) for t in (best, 0.5, per_step)}
    between = (score >= best) & (score < 0.5)
    return (f"| {name} | {calibrated} | {m[0.5]['ece']:.3f} | {m[best]['f1']:.3f} | {best:.3f} | {m[best]['f1'] / 2:.3f} "
            f"| {m[0.5]['f1']:.3f} | {m[best]['f1'] - m[0.5]['f1']:+.3f} | {between.mean():.3f} | "
            + (f"{target[between].mean():.2f}" if between.any() else "-")
            + f" | {per_step:.3f} | {m[per_step]['f1']:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path)
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    index = index_shards(args.shards)
    tracks = read_tracks(index)
    spec = next(ws.spec for ws in window_sets(PTINET, index.fps()) if ws.label == "1.5s")
    split = {s: cut_windows(tracks, spec, scheme="default", split=s) for s in ("train", "val")}
    val = split["val"]
    target = metrics.window_targets(val.future_crossing)
    known = target != -1
    header = ["model", "calibrated", "ECE", "best F1", "its threshold t", "best F1 / 2", "F1 at 0.5",
              "best - at 0.5", "share with t <= p < 0.5", "crossing among them", "per-step threshold", "F1 at it"]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---|" * (len(header) - 1)]
    for name in REGRESSIONS:
        prob = baselines.INTENTION[name]().fit(split["train"]).predict(val)
        lines.append(row(name, "maximum likelihood on train", val.future_crossing[known], prob[known]))
    for path in args.checkpoints:
        ckpt = load_checkpoint(path)
        model, config = model_from_checkpoint(ckpt)
        prob = predict_windows(model, config, val, horizon=spec.horizon).crossing_prob
        record = ckpt.get("calibration")
        calibrated = f"{record['method']} on val" if record else "no (raw)"
        lines.append(row(path.name, calibrated, val.future_crossing[known], prob[known]))
    text = ("# Where a calibrated crossing model puts its threshold of best F1 (ptinet protocol, JAAD default "
            "split, val, 1.5 s windows)\n\n" + __doc__.split("\n\n")[2].strip().replace("\n", " ") + "\n\n"
            + f"Val: {int(known.sum())} windows, positive rate {float(target[known].mean()):.3f}. "
            "The last two columns: the threshold `ptinet evaluate` applies to ptinet-protocol windows, chosen on "
            "val's per-step F1 (the report's `threshold_on`), and the per-window F1 there "
            "(`python experiments/jaad/threshold_val.py`).\n\n" + "\n".join(lines) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
