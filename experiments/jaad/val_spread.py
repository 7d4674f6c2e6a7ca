"""``python experiments/jaad/val_spread.py REPORT... --out val_spread.md``: one set-up's spread over seeds on val.

Each REPORT is a ``ptinet evaluate`` val report of the same set-up at one seed; the table gives every trajectory
metric of its model row per seed and as mean [min, max], the yardstick a try's difference is read against."""
import argparse
import json
import re
from pathlib import Path

from pipeline.atomic import write_text_atomic


def model_row(report: dict) -> dict:
    rows = [r for r in report["results"] if r["source"] == "checkpoint" and r.get("decoding", "deterministic")
            == "deterministic"]
    if len(rows) != 1:
        raise ValueError(f"expected one deterministic model row, got {len(rows)}")
    return rows[0]


def table(paths: list[Path]) -> str:
    reports = [(p, json.loads(p.read_text(encoding="utf-8"))) for p in sorted(paths)]
    splits = {r["data"]["split"] for _, r in reports}
    if splits != {"val"}:
        raise SystemExit(f"val_spread: every report must be of the val split, got {sorted(splits)}")
    metrics = reports[0][1]["protocol"]["trajectory_metrics"]
    rows = {re.search(r"-s(\d+)\.json$", p.name).group(1): model_row(r) for p, r in reports}
    n = {row["n_windows"] for row in rows.values()}
    lines = [f"# Seed spread on val: {reports[0][0].name.rsplit('-s', 1)[0]}", "",
             f"`{reports[0][1]['protocol']['name']}` protocol, split scheme `{reports[0][1]['data']['split_scheme']}`, "
             f"val windows: {', '.join(map(str, sorted(n)))}. Made by `experiments/jaad/val_spread.py`.", "",
             "| seed | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 1) + "|"]
    for seed, row in sorted(rows.items(), key=lambda kv: int(kv[0])):
        lines.append(f"| {seed} | " + " | ".join(f"{row['trajectory'][m]:.1f}" for m in metrics) + " |")
    spread = []
    for m in metrics:
        v = [row["trajectory"][m] for row in rows.values()]
        spread.append(f"{sum(v) / len(v):.1f} [{min(v):.1f}, {max(v):.1f}]")
    lines.append(f"| mean [min, max] | " + " | ".join(spread) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("reports", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    write_text_atomic(args.out, table(args.reports))


if __name__ == "__main__":
    main()
