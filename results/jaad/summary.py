"""``python results/jaad/summary.py RESULTS_DIR``: results/jaad/summary.md from the ``ptinet evaluate``
JSON files (``eval_<split>_ptinet.json``, ``eval_<split>_pie.json``): the model beside constant velocity
(same windows, same run) and the paper's figures, and the intention metrics beside the baselines."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from model.report import write_text_atomic

SPLITS = ("default", "ptinet70")
SETS = ("0.5s", "1.0s", "1.5s")
PAPER = {"ADE": (11.25, 22.26, 42.05), "FDE": (20.60, 46.30, 98.23)}  # PTINet, JAAD, full model
INTENTION = ("majority_class", "logistic_regression", "model")
SHORT_RUN = "h05"  # eval_<split>_h05_ptinet.json: the model trained for 0.5 s (`ptinet train --horizon 0.5`)


def rows(path: Path) -> dict:
    out = {}
    for r in json.loads(path.read_text(encoding="utf-8"))["results"]:
        if r["decoding"] == "deterministic":
            out[("model" if r["source"] == "checkpoint" else r["method"], r["window_set"])] = r
    return out


def evaluations(res: Path, protocol: str):
    """(split, rows) of each split's ``eval_<split>_<protocol>.json`` that exists."""
    for split in SPLITS:
        p = res / f"eval_{split}_{protocol}.json"
        if p.exists():
            yield split, rows(p)


def table_row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def table_head(head: list[str]) -> list[str]:
    return [table_row(head), "|" + "|".join("---" for _ in head) + "|"]


def f(v, digits=2) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def with_change(v: float, ref: float) -> str:
    """``v`` and its change against ``ref`` in per cent."""
    return f"{f(v)} ({100 * (v - ref) / ref:+.1f} %)"


def against_cv(r: dict, metric: str, s: str) -> str:
    """The model's ``metric`` at window set ``s`` and its change against constant velocity in the same file."""
    return with_change(r[("model", s)]["trajectory"][metric], r[("constant_velocity", s)]["trajectory"][metric])


def trajectory(res: Path) -> list[str]:
    head = ["split", "method", *(f"ADE {s}" for s in SETS), *(f"FDE {s}" for s in SETS)]
    out = table_head(head)
    for split, r in evaluations(res, "ptinet"):
        out.append(table_row([split, "constant_velocity", *(f(r[("constant_velocity", s)]["trajectory"][m])
                                                            for m in ("ADE", "FDE") for s in SETS)]))
        out.append(table_row([split, "model", *(against_cv(r, m, s) for m in ("ADE", "FDE") for s in SETS)]))
        short = res / f"eval_{split}_{SHORT_RUN}_ptinet.json"
        if short.exists():  # scored only where it was trained: past 0.5 s its decoder runs beyond its training
            r_short = rows(short)
            out.append(table_row([split, "model trained for 0.5 s", *(
                against_cv(r_short, m, s) if s == "0.5s" else "-" for m in ("ADE", "FDE") for s in SETS)]))
        n = ", ".join(f"{s}: {r[('model', s)]['n_windows']}" for s in SETS)
        out.append(f"| {split} | windows | {n} |" + " |" * 5)
    out.append("| ptinet70 (paper) | PTINet full model | " + " | ".join(f(v) for m in ("ADE", "FDE") for v in PAPER[m]) + " |")
    return out


def validation(res: Path) -> list[str]:
    """What chose the 0.5 s model: ``val_<run>_ptinet.json`` of the 1.5 s and the 0.5 s model, at 0.5 s."""
    out = table_head(["split", "model", "val ADE 0.5s (vs the 1.5 s model)", "val FDE 0.5s (vs the 1.5 s model)"])
    for split in SPLITS:
        paths = {"trained for 1.5 s": res / f"val_{split}_ptinet.json",
                 "trained for 0.5 s": res / f"val_{split}_{SHORT_RUN}_ptinet.json"}
        if not all(p.exists() for p in paths.values()):
            continue
        at_05 = {name: rows(path)[("model", "0.5s")]["trajectory"] for name, path in paths.items()}
        for name, t in at_05.items():
            out.append(table_row([split, name, *(with_change(t[m], at_05["trained for 1.5 s"][m])
                                                 for m in ("ADE", "FDE"))]))
    return out


def intention(res: Path) -> list[str]:
    head = ["split", "horizon", "method", "threshold", "F1 step", "F1 window", "bal. acc. step", "ROC-AUC step", "AP step",
            "positive rate step", "positive rate window"]
    out = table_head(head)
    for split, r in evaluations(res, "ptinet"):
        for s in SETS:
            for name in INTENTION:
                i = r[(name, s)]["intention"]
                st, w = i["per_step"], i["per_window"]
                threshold = r[(name, s)].get("threshold")
                out.append(table_row([split, s, name, f(threshold, 3), f(st["f1"], 3), f(w["f1"], 3),
                                      f(st["balanced_accuracy"], 3), f(st["roc_auc"], 3), f(st["average_precision"], 3),
                                      f(st["positive_rate"], 3), f(w["positive_rate"], 3)]))
    return out


def pie(res: Path) -> list[str]:
    head = ["split", "method", "N", "MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"]
    out = table_head(head)
    for split, by_method in evaluations(res, "pie"):
        for (name, s), r in by_method.items():
            t = r.get("trajectory")
            if t:
                out.append(table_row([split, name, str(r["n_windows"]),
                                      *(f(t[k], 0) for k in ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"))]))
    return out


def main() -> None:
    res = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/jaad")
    text = "\n".join([
        "# JAAD, annotations only (trajectory + context, no frames or flow)", "",
        "Test sets, deterministic decoding; constant velocity on the same windows in the same run "
        "(percentages: the model against it). Paper figures: PTINet full model (frames + flow), ptinet70 split.", "",
        "## Trajectory (ptinet protocol, pixels)", "", *trajectory(res), "",
        "The 0.5 s model was chosen for the 0.5 s figures on the val split (ptinet protocol):", "",
        *validation(res), "",
        "## Intention (ptinet protocol, pooled over the whole test set)", "",
        "Each method's crossing threshold is the one of best per-step F1 on the val split "
        "(`ptinet evaluate --threshold val`), then applied to test unchanged.", "", *intention(res), "",
        "## pie protocol (obs 15, 45 frames, all pedestrians)", "", *pie(res), ""])
    out = res / "summary.md"
    write_text_atomic(out, text)
    print(text)


if __name__ == "__main__":
    main()
