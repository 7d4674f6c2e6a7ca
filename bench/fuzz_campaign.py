"""Fuzz campaign: N mutated clips per parser; nothing may escape but an AnnotationError naming the clip's file.

Runs the cases of ``tests/fuzzkit.py`` (JAAD's five XML files, PIE's spatial,
attributes and OBD XML, TITAN's CSV and split files) through hypothesis with
``max_examples=N``, no deadline, no example database and generation only (no
shrinking), so every parser sees at least N fresh inputs; "examples run" counts the
parses that finished (hypothesis also starts a few draws it abandons). An
escape (another exception, an error naming another file, an insane segment)
is recorded and the campaign goes on; the exit status is 1 when any escaped.
One process, one thread.

Run: ``python bench/fuzz_campaign.py [--examples 10000] [--parsers jaad,pie,titan] [--seed 0]``
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]  # fuzzkit and the fixture writers live beside the tests

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fuzzkit import CASES, OUTCOME_PARSED  # noqa: E402

SHOWN_ESCAPES = 5  # per parser; the rest are counted
TOP_REASONS = 6


@dataclass
class Tally:
    """What one parser's campaign saw: outcomes by kind, AnnotationError reasons, escapes."""

    parser: str
    examples: int = 0
    outcomes: Counter = field(default_factory=Counter)
    reasons: Counter = field(default_factory=Counter)
    escapes: list[str] = field(default_factory=list)
    seconds: float = 0.0


def _reason_kind(reason: str) -> str:
    """An error's reason with its quoted values and numbers blanked, to group like errors."""
    reason = re.sub(r"'[^']*'|\"[^\"]*\"|\[[^\]]*\]", "...", reason)
    return re.sub(r"(?<![\w-])-?\d+(\.\d+)?(e[+-]?\d+)?", "N", reason)[:90]


def _describe(e: BaseException) -> str:
    where = traceback.extract_tb(e.__traceback__)[-1]
    return f"{type(e).__name__}: {e} (at {Path(where.filename).name}:{where.lineno})"


def campaign(name: str, examples: int, seed_value: int) -> Tally:
    """Run ``examples`` hypothesis examples of parser ``name``'s fuzz case in a fresh folder."""
    tally = Tally(name)
    with tempfile.TemporaryDirectory(prefix=f"fuzz_{name}_") as d:
        case = CASES[name](Path(d))

        @seed(seed_value)
        @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(st.data())
        def one(data):
            try:
                outcome = case.run(data)
            except Exception as e:  # an escape is recorded, not raised, so the campaign runs all N examples
                tally.examples += 1
                tally.outcomes["escape"] += 1
                tally.escapes.append(_describe(e))
                return
            tally.examples += 1
            tally.outcomes[outcome.kind] += 1
            if outcome.kind != OUTCOME_PARSED:
                tally.reasons[_reason_kind(outcome.reason)] += 1

        start = time.perf_counter()
        one()
        tally.seconds = time.perf_counter() - start
    return tally


def table(tallies: list[Tally]) -> list[str]:
    lines = ["| parser | examples run | parsed | errors by type | escapes | seconds |",
             "|---|---:|---:|---|---:|---:|"]
    for t in tallies:
        errors = ", ".join(f"{k} {v}" for k, v in sorted(t.outcomes.items()) if k not in (OUTCOME_PARSED, "escape"))
        lines.append(f"| {t.parser} | {t.examples} | {t.outcomes[OUTCOME_PARSED]} | {errors or '-'} | "
                     f"{t.outcomes['escape']} | {t.seconds:.0f} |")
    return lines


def reasons_table(tallies: list[Tally]) -> list[str]:
    lines = ["| parser | most common AnnotationError reasons (values blanked) | count |", "|---|---|---:|"]
    for t in tallies:
        lines += [f"| {t.parser} | {r} | {n} |" for r, n in t.reasons.most_common(TOP_REASONS)]
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=10000, help="mutated inputs per parser")
    ap.add_argument("--parsers", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--seed", type=int, default=0, help="hypothesis seed (the same seed gives the same inputs)")
    args = ap.parse_args()
    names = [p for p in args.parsers.split(",") if p]
    unknown = sorted(set(names) - set(CASES))
    if unknown or not names:
        ap.error(f"--parsers: expected some of {', '.join(CASES)}, got {args.parsers!r}")
    if args.examples < 1:
        ap.error(f"--examples: expected a positive number, got {args.examples}")
    tallies = []
    for name in names:
        tallies.append(campaign(name, args.examples, args.seed))
        print(f"{name}: {tallies[-1].examples} examples in {tallies[-1].seconds:.0f} s", file=sys.stderr, flush=True)
    short = [t.parser for t in tallies if t.examples < args.examples]
    load = os.getloadavg()
    print(f"Fuzz campaign: {args.examples} examples requested per parser, seed {args.seed}, "
          f"load average {load[0]:.2f} on {os.cpu_count()} CPUs\n")
    print("\n".join(table(tallies)))
    print()
    print("\n".join(reasons_table(tallies)))
    for t in tallies:
        for line in t.escapes[:SHOWN_ESCAPES]:
            print(f"\nescape ({t.parser}): {line}")
        if len(t.escapes) > SHOWN_ESCAPES:
            print(f"... and {len(t.escapes) - SHOWN_ESCAPES} more {t.parser} escapes")
    if short:
        print(f"\nfewer than {args.examples} examples ran for {', '.join(short)} (hypothesis stopped early)")
    return 1 if short or any(t.escapes for t in tallies) else 0


if __name__ == "__main__":
    sys.exit(main())
