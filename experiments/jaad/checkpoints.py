"""``python experiments/jaad/checkpoints.py [--held-at COMMIT] CKPT...``: the record of the lab's checkpoints.

Each checkpoint that leaves the tree keeps one row in ``checkpoints.tsv`` beside this script: its path, size,
sha256, the code commit that trained it, whether it carries a crossing calibration (the checkpoint's own ``code`` record), the last commit of this
repository that holds the file (``git show COMMIT:PATH`` brings it back) and the run that trains it (the run
folder named in its config, which is the study row's name), so every report that names it can be remade.
Rows already in the file are kept; a checkpoint listed again replaces its row.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import io
import os
import subprocess
from pathlib import Path

import torch

RECORD = Path(__file__).with_name("checkpoints.tsv")
COLUMNS = ("path", "bytes", "sha256", "trained_at", "held_at", "run", "scheme", "protocol", "inputs", "seed",
           "calibrated")


def describe(path: Path, held_at: str) -> dict:
    """One row of the record for the checkpoint at ``path`` (relative to the repository root), read from the
    checkout or, where it has left the tree, from commit ``held_at``."""
    data = path.read_bytes() if path.is_file() else subprocess.run(
        ["git", "show", f"{held_at}:{path.as_posix()}"], capture_output=True, check=True).stdout
    ckpt = torch.load(io.BytesIO(data), weights_only=True, map_location="cpu")
    config = ckpt.get("config", {})
    return {"path": path.as_posix(), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(),
            "trained_at": (ckpt.get("code") or {}).get("commit") or "unrecorded", "held_at": held_at,
            "run": Path(config.get("out", "")).name or "unrecorded", "scheme": config.get("scheme", ""),
            "protocol": config.get("protocol", ""), "inputs": config.get("inputs", ""),
            "seed": config.get("seed", ""), "calibrated": ckpt.get("calibration") is not None}


def read_record() -> dict[str, dict]:
    if not RECORD.exists():
        return {}
    with open(RECORD, newline="") as fh:
        return {row["path"]: row for row in csv.DictReader(fh, delimiter="\t")}


def write_record(rows: dict[str, dict]) -> None:
    tmp = RECORD.with_suffix(".tsv.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS, delimiter="\t", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows[k] for k in sorted(rows))
    os.replace(tmp, RECORD)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--held-at", help="the commit that still holds the files (default: HEAD)")
    args = parser.parse_args()
    held_at = args.held_at or subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                             check=True).stdout.strip()
    rows = read_record()
    for path in args.checkpoints:
        rows[path.as_posix()] = describe(path, held_at)
    write_record(rows)
    print(f"{RECORD}: {len(rows)} checkpoints")


if __name__ == "__main__":
    main()
