"""What the retired experiments/jaad/run.sh ran, as data: each training's configuration and each evaluation's
arguments, for test_run_study.py to hold the study runner to.

    python experiments/tests/run_sh_record.py [RUN_SH]   # rewrites experiments/tests/data/run_sh.jsonl

RUN_SH defaults to run.sh as of RUN_SH_COMMIT (the last commit that had it). Its subcommands are sourced with
stubbed commands (record_run_sh.sh), nothing is trained; each training's ``ptinet train`` argv is parsed by the
product's own command line into a TrainConfig, kept as its fields that differ from TrainConfig's defaults, so that
the record stays comparable when the options that set those fields are renamed.
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RUN_SH_COMMIT = "f1f8edd69b3ce3836c8f7aa87762656201fca4cf"
FIXTURE = Path(__file__).resolve().parent / "data" / "run_sh.jsonl"
RECORDER = Path(__file__).resolve().parent / "record_run_sh.sh"


def run_sh_text(commit: str = RUN_SH_COMMIT) -> str:
    """run.sh as of ``commit`` (git history: absent from a shallow clone, where this raises CalledProcessError)."""
    return subprocess.run(["git", "show", f"{commit}:experiments/jaad/run.sh"], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout


def calls(text: str) -> list[dict]:
    """Every command run.sh ``text`` runs: {"sub", "kind", "argv"}, in order."""
    with tempfile.NamedTemporaryFile("w", suffix=".sh", delete=False) as f:
        f.write(text)
    try:
        out = subprocess.run(["bash", str(RECORDER), f.name], cwd=REPO, check=True, capture_output=True,
                             text=True).stdout
    finally:
        os.unlink(f.name)
    rows = []
    for line in out.splitlines():
        sub, kind, *argv = line.split("\t")
        rows.append({"sub": sub, "kind": kind, "argv": argv})
    return rows


def _differences(value: dict, default: dict) -> dict:
    out = {}
    for k, v in value.items():
        if isinstance(v, dict):
            d = _differences(v, default[k])
            if d:
                out[k] = d
        elif v != default[k]:
            out[k] = list(v) if isinstance(v, tuple) else v
    return out


def train_config(argv: list[str]) -> dict:
    """The TrainConfig fields that ``ptinet train ARGV`` sets away from the defaults (paths as given), parsed by
    cli.py in a scratch folder where the paths it checks exist."""
    sys.path.insert(0, str(REPO))
    import cli
    from model.network.config import TrainConfig, resolve

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)
        try:
            Path(argv[0]).mkdir(parents=True, exist_ok=True)
            for flag, value in zip(argv, argv[1:]):
                if flag == "--init-from":
                    Path(value).parent.mkdir(parents=True, exist_ok=True)
                    Path(value).touch()
            with cli.train_cmd.make_context("train", list(argv)) as ctx:
                config = cli.train_config(ctx)
        finally:
            os.chdir(here)
    default = dataclasses.asdict(resolve(TrainConfig(shards="", out="")))
    return _differences(dataclasses.asdict(config), default)


# The subcommands that train; the others score committed checkpoints again (run_study.py --score-only).
TRAINING = ("main", "seeds", "realtime", "benchmarks", "ablations", "tries", "tries_ptinet", "ptinet_joint", "ptinet_all",
            "ptinet_all70", "horizons", "cv", "pcpa_unweighted", "pcpa_sample")


def record(rows: list[dict]) -> list[dict]:
    """``rows`` (from :func:`calls`) of the training subcommands as the fixture keeps them, each command once (the
    first subcommand that runs it): trainings as their run folder and configuration, evaluations as their argv
    (checkpoint, scheme, protocol, split, report[, markdown])."""
    out, seen = [], set()
    for row in rows:
        key = (row["kind"], tuple(row["argv"]))
        if row["sub"] not in TRAINING or key in seen:
            continue
        seen.add(key)
        if row["kind"] == "train":
            out.append({"sub": row["sub"], "kind": "train", "out": row["argv"][2], "config": train_config(row["argv"])})
        elif row["kind"] == "evaluate":
            out.append({"sub": row["sub"], "kind": "evaluate", "argv": [a for a in row["argv"] if a]})
    return out


def main() -> None:
    text = Path(sys.argv[1]).read_text(encoding="utf-8") if len(sys.argv) > 1 else run_sh_text()
    rows = record(calls(text))
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    FIXTURE.write_text("".join(json.dumps(r, sort_keys=True, separators=(",", ":")) + "\n" for r in rows), encoding="utf-8")
    print(f"{FIXTURE}: {len(rows)} commands")


if __name__ == "__main__":
    main()
