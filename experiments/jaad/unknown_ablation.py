"""An input ablation at test time: a checkpoint's evaluation beside the same one with columns set to unknown.

    python experiments/jaad/unknown_ablation.py FULL.json BLANKED.json [--out experiments/jaad/ablation_unknown.md]

Both reports come from ``ptinet evaluate`` on the same split and windows, the
second with ``--unknown GROUP.COLUMN`` (run_study.py's ``unknown`` table). Prints a
Markdown table per window set of ADE/FDE (px) and the crossing metrics, and
the change.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _rows(report: dict) -> dict[str, dict]:
    return {r["window_set"]: r for r in report["results"] if r["source"] == "checkpoint"}


def _figures(row: dict) -> dict[str, float]:
    out = {}
    if row["trajectory"]:
        out.update({"ADE px": row["trajectory"]["ADE"], "FDE px": row["trajectory"]["FDE"]})
    if row["intention"]:
        step, window = row["intention"]["per_step"], row["intention"]["per_window"]
        out.update({"AUC (step)": step["roc_auc"], "F1 (step)": step["f1"], "AUC (window)": window["roc_auc"],
                    "F1 (window)": window["f1"]})
    return out


def markdown(full: dict, blanked: dict) -> str:
    unknown = [n for n in blanked["notes"] if n.startswith("ablation:")]
    if full["data"]["split"] != blanked["data"]["split"]:
        raise ValueError("the two reports score different splits")
    a, b = _rows(full), _rows(blanked)
    ckpt = Path(full["checkpoint"]["path"]).name
    lines = [f"# Input ablation: {ckpt}, {unknown[0].removeprefix('ablation: ') if unknown else 'nothing blanked'}", "",
             f"`{full['protocol']['name']}` protocol, {full['data']['split']} split of "
             f"`{full['data']['split_scheme']}`, deterministic; F1 at each run's own threshold (run_study.py: "
             "`--threshold val`, chosen on this same split, so optimistic alike for both). "
             "The same trained model scores the same windows twice: as it is, and with the named input "
             "set to unknown in every window (`ptinet evaluate --unknown`). Made by "
             "`python experiments/run_study.py --tables unknown`.", ""]
    for ws in a:
        fa, fb = _figures(a[ws]), _figures(b[ws])
        lines += [f"## {ws} ({a[ws]['n_windows']} windows)", "", "| inputs | " + " | ".join(fa) + " |",
                  "|---|" + "---:|" * len(fa),
                  f"| {a[ws]['inputs']}, as trained | " + " | ".join(f"{v:.3f}" for v in fa.values()) + " |",
                  "| the same, blanked | " + " | ".join(f"{fb[k]:.3f}" for k in fa) + " |",
                  "| change | " + " | ".join(f"{fb[k] - fa[k]:+.3f}" for k in fa) + " |", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("full", type=Path)
    ap.add_argument("blanked", type=Path)
    ap.add_argument("--out", type=Path, default=HERE / "ablation_unknown.md")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE.parents[1]))
    from pipeline.atomic import write_text_atomic

    text = markdown(json.loads(args.full.read_text()), json.loads(args.blanked.read_text()))
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
