"""Every time a chosen configuration was scored on a test split, so a reader can count the looks.

Two sources, both listed:

* the git history: each commit that added or changed an evaluation report of
  a test split under experiments/jaad/, or results/jaad/ before the lab moved (``eval_*.json``,
  ``benchmarks/eval_*.json``);
* ``test_log.jsonl``: one line per test evaluation that ``run_study.py`` (before
  it, ``run.sh``) ran, whether or not the report was then committed, or
  that a person ran and logged with its own ``source``.

    python experiments/jaad/test_evaluations.py [--out experiments/jaad/test_evaluations.md]

Looks that left no trace in either (a test score computed by hand and thrown
away) cannot be counted; the project's rule is that none are made.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
PATTERNS = tuple(f"{folder}/{name}" for folder in ("results/jaad", "experiments/jaad")  # the lab before and after its move
                 for name in ("eval_*.json", "benchmarks/eval_*.json"))


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=HERE.parents[1], check=True, capture_output=True, text=True).stdout


def committed() -> list[dict]:
    """One row per (commit, test report) in the history, oldest first."""
    rows, looks = [], set()
    log = _git("log", "--reverse", "--format=@%h %ad", "--date=short", "--name-only", "--diff-filter=AM", "--", *PATTERNS)
    commit = date = None
    for line in log.splitlines():
        if line.startswith("@"):
            commit, date = line[1:].split()
        elif line.strip():
            report = json.loads(_git("show", f"{commit}:{line.strip()}"))
            if report["data"]["split"] != "test":
                continue
            ckpt = report.get("checkpoint") or {}
            look = (report.get("created"), ckpt.get("sha256"))
            if look in looks:  # the same evaluation committed again, or copied under another name
                continue
            looks.add(look)
            rows.append({"when": date, "source": f"commit {commit}", "report": line.strip(),
                         "protocol": report["protocol"]["name"], "scheme": report["data"]["split_scheme"],
                         "checkpoint": Path(ckpt.get("path", "-")).name, "sha256": ckpt.get("sha256", "")[:12]})
    return rows


def logged(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [{"source": "run.sh", **json.loads(line)} for line in path.read_text(encoding="utf-8").splitlines() if line]


def markdown(rows: list[dict]) -> str:
    looks = Counter(r["sha256"] or r["checkpoint"] for r in rows)
    names = {r["sha256"] or r["checkpoint"]: r["checkpoint"] for r in rows}
    out = ["# Test evaluations", "",
           "Every scoring of a test split under experiments/jaad/ that left a trace: commits that added or changed a "
           "test report, and the lines `run_study.py` (before it, `run.sh`) appends to `test_log.jsonl` (made by "
           "`python experiments/jaad/test_evaluations.py`).", "",
           "## Looks per checkpoint", "", "| checkpoint | sha256 | test looks |", "|---|---|---:|"]
    out += [f"| {names[k]} | {k if k != names[k] else '-'} | {n} |" for k, n in looks.most_common()]
    out += ["", f"{len(rows)} looks in all.", "", "## Each look", "",
            "| when | source | report | protocol | scheme | checkpoint | sha256 |", "|---|---|---|---|---|---|---|"]
    out += [f"| {r['when']} | {r['source']} | {r['report']} | {r['protocol']} | {r['scheme']} | {r['checkpoint']} | "
            f"{r['sha256']} |" for r in rows]
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=HERE / "test_evaluations.md")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE.parents[1]))
    from pipeline.atomic import write_text_atomic

    log = logged(HERE / "test_log.jsonl")
    seen = {(r["report"], r["sha256"]) for r in log}  # a logged look whose report was then committed counts once
    text = markdown([r for r in committed() if (r["report"], r["sha256"]) not in seen] + log)
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
