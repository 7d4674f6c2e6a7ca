"""``python results/jaad/summary.py RESULTS_DIR``: results/jaad/summary.md from the ``ptinet evaluate``
JSON files (``eval_<split>_ptinet.json``, ``eval_<split>_pie.json``): the model beside constant velocity
(same windows, same run) and the paper's figures, and the intention metrics beside the baselines.

The model is the one trained for 1.5 s; an alternative trained for one horizon (ALTERNATIVES:
``eval_<split>_<run>_ptinet.json`` on test, ``val_<split>_<run>_ptinet.json`` on val) gives that
horizon's figures of a split where its val ADE there is lower than the 1.5 s model's
(``val_<split>_ptinet.json``): validation chooses, by this rule, and the table of val figures says how."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from pipeline.atomic import write_text_atomic

SPLITS = ("default", "ptinet70")
SETS = ("0.5s", "1.0s", "1.5s")
PAPER = {"ADE": (11.25, 22.26, 42.05), "FDE": (20.60, 46.30, 98.23)}  # PTINet, JAAD, full model
INTENTION = ("majority_class", "logistic_regression", "model")
ALTERNATIVES = (  # run suffix, what it is, the window set it is for
    ("h05", "trained for 0.5 s", "0.5s"),  # `ptinet train --horizon 0.5`
    ("lh", "trained on the loss over 0.5, 1.0 and 1.5 s", "1.0s"),  # `--loss-horizon 0.5 --loss-horizon 1.0`
)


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


def inputs(r: dict, name: str) -> str:
    """The input set a method's rows name (``model.config.INPUT_SETS``)."""
    return next((row.get("inputs", "n/a") for (n, _), row in r.items() if n == name), "n/a")


def trajectory(res: Path) -> list[str]:
    head = ["split", "method", "inputs", *(f"ADE {s}" for s in SETS), *(f"FDE {s}" for s in SETS)]
    out = table_head(head)
    for split, r in evaluations(res, "ptinet"):
        out.append(table_row([split, "constant_velocity", inputs(r, "constant_velocity"),
                              *(f(r[("constant_velocity", s)]["trajectory"][m]) for m in ("ADE", "FDE") for s in SETS)]))
        out.append(table_row([split, "model", inputs(r, "model"),
                              *(against_cv(r, m, s) for m in ("ADE", "FDE") for s in SETS)]))
        for run, what, chosen_at in chosen(res, split):  # only where validation chose it
            r_alt = rows(res / f"eval_{split}_{run}_ptinet.json")
            out.append(table_row([split, f"model {what}", inputs(r_alt, "model"), *(
                against_cv(r_alt, m, s) if s == chosen_at else "-" for m in ("ADE", "FDE") for s in SETS)]))
        n = ", ".join(f"{s}: {r[('model', s)]['n_windows']}" for s in SETS)
        out.append(f"| {split} | windows | | {n} |" + " |" * 5)
    out.append("| ptinet70 (paper) | PTINet full model | annotated + frames + flow | "
               + " | ".join(f(v) for m in ("ADE", "FDE") for v in PAPER[m]) + " |")
    return out


def val_at(path: Path, s: str) -> dict | None:
    """The model's val trajectory figures at window set ``s`` in ``path``, or None when it is absent."""
    return rows(path)[("model", s)]["trajectory"] if path.exists() else None


def compared(res: Path, split: str):
    """(run, what, window set, its val figures there, the 1.5 s model's, whether validation chose it: lower val ADE)
    for each alternative with both val files and a test file."""
    for run, what, s in ALTERNATIVES:
        alt, base = val_at(res / f"val_{split}_{run}_ptinet.json", s), val_at(res / f"val_{split}_ptinet.json", s)
        if alt is not None and base is not None and (res / f"eval_{split}_{run}_ptinet.json").exists():
            yield run, what, s, alt, base, alt["ADE"] < base["ADE"]


def chosen(res: Path, split: str):
    """(run, what, window set) of the alternatives validation chose."""
    return [(run, what, s) for run, what, s, _, _, is_chosen in compared(res, split) if is_chosen]


def validation(res: Path) -> list[str]:
    """What chose each alternative, or not: its val figures and the 1.5 s model's at its window set."""
    out = table_head(["split", "horizon", "model", "val ADE (vs the 1.5 s model)", "val FDE (vs the 1.5 s model)",
                      "chosen"])
    for split in SPLITS:
        for run, what, s, alt, base, alt_chosen in compared(res, split):
            for name, t, is_chosen in (("trained for 1.5 s", base, not alt_chosen), (what, alt, alt_chosen)):
                out.append(table_row([split, s, name, *(with_change(t[m], base[m]) for m in ("ADE", "FDE")),
                                      "yes" if is_chosen else "no"]))
    return out


def intention(res: Path) -> list[str]:
    head = ["split", "horizon", "method", "inputs", "threshold", "F1 step", "F1 window", "bal. acc. step", "ROC-AUC step", "AP step",
            "positive rate step", "positive rate window"]
    out = table_head(head)
    for split, r in evaluations(res, "ptinet"):
        for s in SETS:
            for name in INTENTION:
                i = r[(name, s)]["intention"]
                st, w = i["per_step"], i["per_window"]
                threshold = r[(name, s)].get("threshold")
                out.append(table_row([split, s, name, inputs(r, name), f(threshold, 3), f(st["f1"], 3), f(w["f1"], 3),
                                      f(st["balanced_accuracy"], 3), f(st["roc_auc"], 3), f(st["average_precision"], 3),
                                      f(st["positive_rate"], 3), f(w["positive_rate"], 3)]))
    return out


def pie(res: Path) -> list[str]:
    head = ["split", "method", "inputs", "N", "MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"]
    out = table_head(head)
    for split, by_method in evaluations(res, "pie"):
        for (name, s), r in by_method.items():
            t = r.get("trajectory")
            if t:
                out.append(table_row([split, name, r.get("inputs", "n/a"), str(r["n_windows"]),
                                      *(f(t[k], 0) for k in ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"))]))
    return out


def main() -> None:
    res = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/jaad")
    text = "\n".join([
        "# JAAD, annotations only (trajectory + context, no frames or flow)", "",
        "Test sets, deterministic decoding; constant velocity on the same windows in the same run "
        "(percentages: the model against it). Paper figures: PTINet full model (frames + flow), ptinet70 split.", "",
        "## Trajectory (ptinet protocol, pixels)", "", *trajectory(res), "",
        "Each horizon's model is the one of lower ADE there on the val split (ptinet protocol):", "",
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
