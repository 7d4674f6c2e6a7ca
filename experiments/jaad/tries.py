"""tries.md: what was tried on val for the benchmark goals that are not met (run_study.py `--group tries`, issue 15;
`tries_ptinet`, issue 27).

    python experiments/jaad/tries.py experiments/jaad/tries --out experiments/jaad/tries.md --keep-earlier
    python experiments/jaad/tries.py experiments/jaad/tries_ptinet --out experiments/jaad/tries_ptinet.md --keep-earlier

Each JSON is one `ptinet evaluate --split val` report of one try (its file name is the try's name in
the studies experiments/studies/try_*.toml). pie tries give the pie protocol's MSE figures, pcpa tries the PCPA
metrics of both subsets, ptinet tries ADE against constant velocity and crossing against the regressions,
for the checkpoint's row. Rows go by name, so each benchmark row's own set-up comes first and
the tries whose names extend it follow.

With ``--keep-earlier``, the rows of the ``--out`` file already there whose try has no report in the
folder are kept as they were (the reports of earlier sessions lived in a work folder that is gone;
run_study.py now writes them beside this script, experiments/jaad/tries*/, so that they stay).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

PIE = ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE")
PCPA = ("roc_auc", "f1", "precision", "recall")
# when pcpa's val threshold became the one of best per-sample F1 (commit 6be68d0, issue 28); reports written
# before were scored at the threshold of best per-step F1. Reports record their rule since (threshold_on).
PER_SAMPLE_SINCE = "2026-12-20T12:25:29"


def threshold_on(report: dict, window_set: str) -> str | None:
    """The level whose val F1 chose a pcpa report's thresholds for ``window_set`` (None: a fixed one): its
    record, else its date."""
    summary = next(w for w in report["window_sets"] if w["label"] == window_set)
    if "threshold_on" in summary:
        return summary["threshold_on"]
    return "per_step" if report["created"][:19] < PER_SAMPLE_SINCE else "per_window"


def ptinet_row(name: str, report: dict) -> str | None:
    """A ptinet-protocol try: ADE at 1.0 and 1.5 s as a multiple of constant velocity's on the same windows,
    and the per-window crossing AUC and F1 at 1.5 s beside the observable and annotated regressions' AUC."""
    by = {(r["method"], r["window_set"]): r for r in report["results"]}
    ours = next((r for r in report["results"] if r["source"] == "checkpoint" and r["window_set"] == "1.5s"), None)
    if ours is None:
        return None
    cells = []
    for ws in ("1.0s", "1.5s"):
        model = next(r for r in report["results"] if r["source"] == "checkpoint" and r["window_set"] == ws)
        cv = by[("constant_velocity", ws)]["trajectory"]["ADE"]
        cells.append(f"{model['trajectory']['ADE']:.2f} ({model['trajectory']['ADE'] / cv:.3f})")
    w = ours["intention"]["per_window"]
    lr = [by.get((m, "1.5s")) for m in ("logistic_regression_observable", "logistic_regression")]
    cells += [f"{w['roc_auc']:.3f}", f"{w['f1']:.3f}", f"{w['positive_rate']:.3f}",
              *(f"{r['intention']['per_window']['roc_auc']:.3f}" if r and r["intention"] else "-" for r in lr)]
    return f"| {name} | {ours['inputs']} | {ours['n_windows']} | " + " | ".join(cells) + " |"


def rows(folder: Path) -> tuple[list[str], list[str], list[str]]:
    pie, pcpa, ptinet = [], [], []
    for path in sorted(folder.glob("*.json")):
        report = json.loads(path.read_text())
        index = {w["label"]: w["index_hash"]["val"] for w in report["window_sets"]}
        protocol = report["protocol"]["name"]
        if protocol == "ptinet":
            row = ptinet_row(path.stem, report)
            if row:
                ptinet.append(row)
            continue
        for r in report["results"]:
            if r["source"] != "checkpoint":
                continue
            where = f"{r['n_windows']} | {index[r['window_set']]}"
            if protocol == "pie" and r["trajectory"]:
                pie.append(f"| {path.stem} | {r['inputs']} | {where} | "
                           + " | ".join(f"{r['trajectory'][k]:.0f}" for k in PIE) + " |")
            elif protocol == "pcpa" and r["intention"]:
                m = r["intention"]["per_window"]
                rule = " (per step)" if threshold_on(report, r["window_set"]) == "per_step" else ""
                pcpa.append(f"| {path.stem} | {r['window_set']} | {r['inputs']} | {where} | "
                            + " | ".join(f"{m[k]:.3f}" for k in PCPA) + f" | {r['threshold']:.3f}{rule} |")
    return pie, pcpa, ptinet


SECTIONS = ("## pie", "## PCPA", "## ptinet")


def earlier_rows(md: Path) -> tuple[list[str], list[str], list[str]]:
    """The table rows of an earlier tries.md, per section (pie, pcpa, ptinet)."""
    found, section = ([], [], []), None
    for line in md.read_text().splitlines():
        if line.startswith("## "):
            section = next((i for i, s in enumerate(SECTIONS) if line.startswith(s)), None)
        elif section is not None and line.startswith("| ") and not line.startswith("| try |"):
            found[section].append(line)
    return found


def _name(row: str) -> str:
    return row.split("|")[1].strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", type=Path, help="the val reports (experiments/jaad/tries or tries_ptinet)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--keep-earlier", action="store_true",
                    help="keep the rows of --out's tries that have no report in FOLDER")
    args = ap.parse_args()
    pie, pcpa, ptinet = rows(args.folder)
    kept = 0
    if args.keep_earlier and args.out.exists():
        have = {p.stem for p in args.folder.glob("*.json")}
        for new, old in zip((pie, pcpa, ptinet), earlier_rows(args.out)):
            carried = [r for r in old if _name(r) not in have]
            kept += len({_name(r) for r in carried})
            new += carried
            new.sort(key=_name)  # stable: a pcpa try's two subsets stay in their order
    if not pie and not pcpa and not ptinet:
        raise SystemExit(f"{args.folder}: no val report of a checkpoint")
    command = "tries_ptinet" if ptinet and not pie and not pcpa else "tries"
    text = ["# What was tried on val for the unmet benchmark goals", "",
            f"`python experiments/run_study.py --group {command}`: each try is one change from its benchmark row's set-up (the "
            "first row of its group), seed 0 (seed k where the name ends in `_seedk`), scored on the default "
            "split's **val** set, never on test."
            + (f" Tries kept from an earlier run of this command: {kept} (their reports were in a work folder "
               "that is gone); the others' reports are in `experiments/jaad/" + args.folder.name + "/`."
               if kept else ""), ""]
    if pie:
        text += ["## pie protocol (goal on test: at or below SGNet-ED's 82/328/1049, 996, 4076)", "",
                 "| try | inputs | val windows | index hash | " + " | ".join(PIE) + " |",
                 "|---" * (4 + len(PIE)) + "|", *pie, ""]
    if pcpa:
        text += ["## PCPA (goal on test: JAAD_all AUC >= 0.86, F1 >= 0.68; JAAD_beh AUC >= 0.65, F1 >= 0.75)", "",
                 "F1, precision and recall at the val threshold of best per-sample F1; rows marked (per step), and "
                 "rows kept from an earlier run, at the one of best per-step F1, as they were scored before issue 28 "
                 "changed the rule (their runs are gone).", "",
                 "| try | subset | inputs | val samples | index hash | AUC | F1 | precision | recall | threshold |",
                 "|---" * 10 + "|", *pcpa, ""]
    if ptinet:
        text += ["## ptinet protocol (issue 27's goals on test: ADE at 1.0 and 1.5 s <= 0.85 x constant velocity; "
                 "crossing AUC at 1.5 s >= 0.70 observable, >= 0.85 annotated, and 0.03 above the regression)", "",
                 "| try | inputs | val windows 1.5s | ADE 1.0s (x CV) | ADE 1.5s (x CV) | AUC 1.5s | F1 1.5s | "
                 "positive rate | AUC logistic_regression_observable | AUC logistic_regression |",
                 "|---" * 10 + "|", *ptinet, ""]
    sys.path.insert(0, str(HERE.parents[1]))
    from pipeline.atomic import write_text_atomic

    write_text_atomic(args.out, "\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
