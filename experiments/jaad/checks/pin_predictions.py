"""``python experiments/jaad/checks/pin_predictions.py MODEL SHARDS --every N --pins tests/data/zoo_predictions.jsonl``:
record every N-th row of ``ptinet predict MODEL SHARDS --split test --split-scheme default`` as MODEL's pinned rows.

The pins are what tests/test_zoo.py's slow pin test holds ``ptinet predict`` to; they change only when a zoo model's
file does. The other models' rows in the file are kept; ``--check`` writes nothing and exits 1 where the file's
rows of MODEL differ from today's output."""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from pipeline.atomic import write_text_atomic


def predictions(model: str, shards: str) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "pred.jsonl"
        subprocess.run(["ptinet", "predict", model, shards, "--split", "test", "--split-scheme", "default",
                        "--threads", "1", "--no-progress", "--out", str(out)], check=True)
        return [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model")
    ap.add_argument("shards")
    ap.add_argument("--every", type=int, required=True, help="pin rows 0, N, 2N, ...")
    ap.add_argument("--pins", type=Path, default=Path("tests/data/zoo_predictions.jsonl"))
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    rows = predictions(args.model, args.shards)
    mine = [{"model": args.model, "row": i, "of": len(rows), "prediction": rows[i]} for i in range(0, len(rows), args.every)]
    kept = [json.loads(line) for line in args.pins.read_text(encoding="utf-8").splitlines()] if args.pins.exists() else []
    if args.check:
        old = [p for p in kept if p["model"] == args.model]
        same = len(old) == len(mine) and all(a["row"] == b["row"] and a["of"] == b["of"] and a["prediction"] == b["prediction"]
                                             for a, b in zip(old, mine))
        print(f"{args.model}: {len(mine)} pinned rows of {len(rows)}: {'as recorded' if same else 'DIFFERENT'}")
        sys.exit(0 if same else 1)
    others = [p for p in kept if p["model"] != args.model]
    write_text_atomic(args.pins, "".join(json.dumps(p) + "\n" for p in others + mine))
    print(f"{args.model}: pinned {len(mine)} rows of {len(rows)} in {args.pins}")


if __name__ == "__main__":
    main()
