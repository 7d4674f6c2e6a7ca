"""cv_blend.md: could a linear crossing logit add to the network's? (issue 27; val folds only, never test)

    python experiments/jaad/cv_blend.py SHARDS --checkpoint 'runs/cv_<set-up>_f{fold}/best.pt' --out experiments/jaad/cv_blend.md

On each of the default split's CV folds (cv.py says how they are dealt) this fits the annotated logistic
regression (`model.evaluation.baselines.LogisticIntention`, the evaluator's baseline at C=1 and the same at each
``--c``) on the fold's train windows, predicts the fold's val windows at 1.5 s with it and with the fold's
checkpoint, and scores per-window ROC-AUC for each and for a weighted average of the network's window logit
(the highest step's, as `model.evaluation.metrics.window_scores`) and the regression's, each divided by its standard
deviation over the fold's windows. The weights are fixed beforehand, not fitted, so no fold's labels choose
them. AUC is a ranking metric: a weighted average of logits scores what a model with both terms could rank.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from model.evaluation import baselines as B
from model.evaluation import metrics as M
from model.evaluation.evaluate import EvaluateConfig, Method, MethodOutput, checkpoint_method, run_evaluate
from pipeline.atomic import write_text_atomic

WINDOW_SET = "1.5s"


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p / (1 - p))


def blend(network: np.ndarray, regression: np.ndarray, weight: float) -> np.ndarray:
    """``weight`` x the network's logits + (1 - ``weight``) x the regression's, each over its standard deviation."""
    return weight * network / network.std() + (1 - weight) * regression / regression.std()


def fold_aucs(shards: Path, fold: int, checkpoint: Path, cs: list[float], weights: list[float]) -> dict[str, float]:
    """Per-window AUC at 1.5 s on fold ``fold``'s val windows: ``network``, ``regression C=<c>`` and
    ``<w> network + <1 - w> regression C=<c>``."""
    net = checkpoint_method(checkpoint, samples=0, batch_size=256, seed=0, device="cpu")
    regressions = {c: B.LogisticIntention(inputs="annotated", c=c) for c in cs}

    def scored(name, score_fn):  # a method whose crossing probability is one score a window, at every step
        def predict(w):
            z = score_fn(w)
            return MethodOutput(crossing_prob=np.repeat((1 / (1 + np.exp(-z)))[:, None], w.future_crossing.shape[1], 1))
        return Method(name, "baseline", predict, fit=lambda train: None, needs_train=True, inputs="annotated")

    # the network's window logits of each Windows object, predicted once for all the rows that read them (the
    # object is kept beside them so that its id is not reused)
    logits: dict[int, tuple] = {}

    def network(w):
        if id(w) not in logits:
            logits[id(w)] = (w, _logit(M.window_scores(net.predict(w, samples=0).crossing_prob)))
        return logits[id(w)][1]

    methods = [Method(f"regression C={c}", "baseline", lambda w, c=c: MethodOutput(crossing_prob=regressions[c].predict(w)),
                      fit=lambda train, c=c: regressions[c].fit(train), needs_train=True, inputs="annotated") for c in cs]
    methods.append(scored("network", network))
    methods += [scored(f"{wt} network + {1 - wt} regression C={c}",
                       lambda w, wt=wt, c=c: blend(network(w), _logit(regressions[c].predict(w)[:, 0]), wt))
                for c in cs for wt in weights]
    config = EvaluateConfig(shards=shards, protocol="ptinet", split="val", split_scheme=f"default_cv{fold}",
                            baselines=("logistic_regression",), samples=0, threshold=None, progress=False, threads=1)
    result = run_evaluate(config, extra_methods=methods)
    return {r["method"]: r["intention"]["per_window"]["roc_auc"] for r in result.results
            if r["window_set"] == WINDOW_SET and r["intention"] is not None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shards", type=Path)
    ap.add_argument("--checkpoint", required=True, help="the fold's checkpoint, with {fold} for its number")
    ap.add_argument("--folds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--c", type=float, nargs="+", default=[1.0, 0.1], help="the regressions' C (the first: the evaluator's)")
    ap.add_argument("--weights", type=float, nargs="+", default=[0.25, 0.5], help="the network's weight in each average")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    per_fold = {}
    for fold in args.folds:
        per_fold[fold] = fold_aucs(args.shards, fold, Path(args.checkpoint.format(fold=fold)), args.c, args.weights)
        print(f"fold {fold}: " + ", ".join(f"{k} {v:.3f}" for k, v in per_fold[fold].items()), flush=True)
    names = list(per_fold[args.folds[0]])
    lines = ["# A linear crossing logit beside the network's, across the default split's CV folds (never test)", "",
             f"`python experiments/run_study.py --tables cv_blend`: the fold models `{Path(args.checkpoint).parent.name}` (cv.md), "
             "and the rows as experiments/jaad/cv_blend.py's docstring says. Per-window ROC-AUC at 1.5 s on each fold's "
             "val windows, annotated inputs.", "",
             "| method | " + " | ".join(f"fold {f}" for f in args.folds) + " | mean |",
             "|---|" + "---|" * (len(args.folds) + 1)]
    for name in names:
        values = [per_fold[f][name] for f in args.folds]
        lines.append(f"| {name} | " + " | ".join(f"{v:.3f}" for v in values) + f" | {np.mean(values):.3f} |")
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
