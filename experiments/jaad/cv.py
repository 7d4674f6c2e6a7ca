"""cv.md: set-ups compared across the default split's cross-validation folds (run_study.py `--group cv`, issue 27)

    python experiments/jaad/cv.py experiments/jaad/cv --out experiments/jaad/cv.md

The default split's val set holds 29 clips (220 windows at 1.5 s): tries that differ by 0.03 in crossing AUC
on it do not keep their order on test. The manifest's `default_cv0` .. `default_cv3` schemes deal the default
split's train and val clips into 4 folds (test stays test and is never read here). Each set-up is trained once
a fold, on the other three, and scored on that fold (`ptinet evaluate --split val --split-scheme default_cvK`),
so every train and val clip of the default split is scored once, by a model that did not see it.

Each JSON is one such report, named `<set-up>_f<K>.json`. Per set-up the table gives the mean over folds
[min, max] of ADE at 1.0 and 1.5 s as a multiple of constant velocity's on the same windows, of the
per-window crossing AUC at 1.5 s, and of that AUC minus the logistic regression's on the same input set and
windows (issue 27's goal: at least 0.03). The folds' models differ in their training clips, so the spread
is what a choice of clips moves, not seed noise alone.
"""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from pipeline.atomic import write_text_atomic

REGRESSION = {"annotated": "logistic_regression", "observable": "logistic_regression_observable"}
NAME = re.compile(r"^(?P<setup>.+)_f(?P<fold>\d+)$")


def fold_figures(report: dict) -> dict[str, float]:
    """One fold's figures from its report: ``ade_1.0s`` and ``ade_1.5s`` (x constant velocity), ``auc``,
    ``auc_regression`` (the regression of the checkpoint's input set) and ``windows`` at 1.5 s."""
    by = {(r["method"], r["window_set"]): r for r in report["results"]}
    ours = {r["window_set"]: r for r in report["results"] if r["source"] == "checkpoint"}
    out = {}
    for ws in ("1.0s", "1.5s"):
        out[f"ade_{ws}"] = ours[ws]["trajectory"]["ADE"] / by[("constant_velocity", ws)]["trajectory"]["ADE"]
    inputs = ours["1.5s"]["inputs"]
    out["auc"] = ours["1.5s"]["intention"]["per_window"]["roc_auc"]
    out["auc_regression"] = by[(REGRESSION[inputs], "1.5s")]["intention"]["per_window"]["roc_auc"]
    out["windows"] = ours["1.5s"]["n_windows"]
    out["inputs"] = inputs
    return out


def _cell(values: list[float]) -> str:
    v = np.asarray(values, dtype=np.float64)
    return f"{v.mean():.3f} [{v.min():.3f}, {v.max():.3f}]"


def table(folder: Path) -> list[str]:
    """The table's rows, one a set-up, from the reports in ``folder``."""
    setups: dict[str, dict[int, dict]] = {}
    for path in sorted(folder.glob("*.json")):
        m = NAME.match(path.stem)
        if m is None:
            raise SystemExit(f"{path}: expected a name <set-up>_f<fold>.json")
        setups.setdefault(m["setup"], {})[int(m["fold"])] = fold_figures(json.loads(path.read_text()))
    header = ["set-up", "inputs", "folds", "windows 1.5s", "ADE 1.0s (x CV)", "ADE 1.5s (x CV)", "AUC 1.5s",
              "AUC of the regression", "AUC - regression"]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---|" * (len(header) - 1)]
    for setup, folds in setups.items():
        f = [folds[k] for k in sorted(folds)]
        lines.append(f"| {setup} | {f[0]['inputs']} | {','.join(map(str, sorted(folds)))} | "
                     f"{sum(x['windows'] for x in f)} | " + " | ".join(_cell([x[k] for x in f]) for k in (
                         "ade_1.0s", "ade_1.5s", "auc", "auc_regression"))
                     + f" | {_cell([x['auc'] - x['auc_regression'] for x in f])} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    text = ("# Set-ups across the default split's cross-validation folds (ptinet protocol, JAAD, never test)\n\n"
            + "\n\n".join(p.strip().replace("\n", " ") for p in __doc__.split("\n\n")[2:4])
            + " (`python experiments/run_study.py --group cv`)\n\n"
            + "\n".join(table(args.folder)) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
