"""tries.md: what was tried on val for the benchmark goals that are not met (run.sh `tries`, issue 15).

    python results/jaad/tries.py WORK/tries --out results/jaad/tries.md

Each JSON is one `ptinet evaluate --split val` report of one try (its file name is the try's name in
run.sh's TRIES). pie tries give the pie protocol's MSE figures, pcpa tries the PCPA metrics of both
subsets, for the checkpoint's row. Rows go by name, so each benchmark row's own set-up comes first and
the tries whose names extend it follow.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

PIE = ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE")
PCPA = ("roc_auc", "f1", "precision", "recall")


def rows(folder: Path) -> tuple[list[str], list[str]]:
    pie, pcpa = [], []
    for path in sorted(folder.glob("*.json")):
        report = json.loads(path.read_text())
        index = {w["label"]: w["index_hash"]["val"] for w in report["window_sets"]}
        protocol = report["protocol"]["name"]
        for r in report["results"]:
            if r["source"] != "checkpoint":
                continue
            where = f"{r['n_windows']} | {index[r['window_set']]}"
            if protocol == "pie" and r["trajectory"]:
                pie.append(f"| {path.stem} | {r['inputs']} | {where} | "
                           + " | ".join(f"{r['trajectory'][k]:.0f}" for k in PIE) + " |")
            elif protocol == "pcpa" and r["intention"]:
                m = r["intention"]["per_window"]
                pcpa.append(f"| {path.stem} | {r['window_set']} | {r['inputs']} | {where} | "
                            + " | ".join(f"{m[k]:.3f}" for k in PCPA) + f" | {r['threshold']:.3f} |")
    return pie, pcpa


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", type=Path, help="the val reports (run.sh: WORK/tries)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    pie, pcpa = rows(args.folder)
    if not pie and not pcpa:
        raise SystemExit(f"{args.folder}: no val report of a checkpoint")
    text = ["# What was tried on val for the unmet benchmark goals", "",
            "`bash results/jaad/run.sh tries`: each try is one change from its benchmark row's set-up (the first "
            "row of its group), seed 0 (seed 1 where the name ends in `_seed1`), scored on the default split's "
            "**val** set, never on test.", ""]
    if pie:
        text += ["## pie protocol (goal on test: at or below SGNet-ED's 82/328/1049, 996, 4076)", "",
                 "| try | inputs | val windows | index hash | " + " | ".join(PIE) + " |",
                 "|---" * (4 + len(PIE)) + "|", *pie, ""]
    if pcpa:
        text += ["## PCPA (goal on test: JAAD_all AUC >= 0.86, F1 >= 0.68; JAAD_beh AUC >= 0.65, F1 >= 0.75)", "",
                 "| try | subset | inputs | val samples | index hash | AUC | F1 | precision | recall | threshold |",
                 "|---" * 10 + "|", *pcpa, ""]
    sys.path.insert(0, str(HERE.parents[1]))
    from pipeline.atomic import write_text_atomic

    write_text_atomic(args.out, "\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
