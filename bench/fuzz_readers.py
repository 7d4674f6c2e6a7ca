"""Fuzz campaign for the readers of user input: N generated inputs per reader; nothing may escape but
the reader's documented error, and the stream keeps its rule after every bad line.

Readers (tests/inputkit.py generates their inputs; pipeline/userinput.py reads them):

* ``stream``: ``ptinet stream`` lines, answered in-process one at a time: valid frames (some with
  bad tracks of fresh ids, unknown fields and unread context groups beside the good tracks), lines
  that must be refused whole (invalid UTF-8, NUL, deep nesting, huge numbers, NaN or Infinity,
  duplicate keys, wrong types, stale frames, truncation, lines over ``--max-line-bytes``, frames
  over ``--max-tracks``, bad ego) and generic mutations; the table counts each kind. Each answer
  is checked against a shadow predictor fed only what was accepted (the rule: the good tracks of a
  line are answered, and every answer is the one it would be had the bad input never come). Then
  the whole feed runs through ``ptinet stream`` in a child process, with one ``--flood-mb`` line
  in the middle: exit status 1, no traceback, one answer per non-empty line, the same answers as
  in-process, and its peak RSS within 2x that of the child fed the valid lines alone.
* ``windows``, ``config_toml``, ``config_json``, ``card``: a ``--windows`` file, TOML and JSON run
  configs and a zoo card, mostly mutated (byte-level mutations, tokens such as NaN, 1e400 and NUL,
  deep nesting, duplicate keys, wrong types, padding; for TOML also dotted keys and doubled lines).

The stream runs a random 8-unit model of the observable checkpoint's inputs (tests/inputkit.py
``tiny_checkpoint``): the readers are what is fuzzed, and it answers a frame in milliseconds.
hypothesis runs with ``max_examples=N``, no deadline, no database and generation only. The exit
status is 1 when anything escaped or a check failed. One process (and one child), one thread.

Run: ``python bench/fuzz_readers.py [--examples 10000] [--readers stream,windows,...] [--seed 0] [--flood-mb 1024]``
"""
from __future__ import annotations

import argparse
import json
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
sys.path[:0] = [str(REPO), str(REPO / "tests")]  # inputkit lives beside the tests

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from inputkit import (FILE_READERS, LIMIT_BYTES, LIMIT_TRACKS, OBSERVABLE, FileCheck, StreamCheck,  # noqa: E402
                      run_stream_process, stream_example, tiny_checkpoint)

READERS = ("stream", *FILE_READERS)
SHOWN = 5  # escapes and broken checks shown per reader; the rest are counted


def _describe(e: BaseException) -> str:
    where = traceback.extract_tb(e.__traceback__)[-1]
    return f"{type(e).__name__}: {e} (at {Path(where.filename).name}:{where.lineno})"[:300]


def _reason_kind(reason: str) -> str:
    """A reason with its quoted values and numbers blanked, to group like ones."""
    reason = re.sub(r"'[^']*'|\"[^\"]*\"|\[[^\]]*\]", "...", reason)
    return re.sub(r"(?<![\w-])-?\d+(\.\d+)?(e[+-]?\d+)?", "N", reason)[:90]


@dataclass
class Tally:
    """What one reader's campaign saw: outcomes by kind, escapes (another exception) and broken
    checks (an AssertionError of the rule or of an error's form)."""

    reader: str
    examples: int = 0
    outcomes: Counter = field(default_factory=Counter)
    generated: Counter = field(default_factory=Counter)
    escapes: list[str] = field(default_factory=list)
    broken: list[str] = field(default_factory=list)
    seconds: float = 0.0
    process: dict = field(default_factory=dict)


def _campaign(tally: Tally, examples: int, seed_value: int, one) -> None:
    @seed(seed_value)
    @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def run(data):
        try:
            outcome = one(data)
        except AssertionError as e:
            tally.outcomes["broken"] += 1
            tally.broken.append(str(e)[:300])
        except Exception as e:  # an escape is recorded, not raised, so the campaign runs all N examples
            tally.outcomes["escape"] += 1
            tally.escapes.append(_describe(e))
        else:
            tally.outcomes[outcome] += 1
        tally.examples += 1

    start = time.perf_counter()
    run()
    tally.seconds = time.perf_counter() - start


def stream_campaign(examples: int, seed_value: int, flood_mb: int, folder: Path) -> Tally:
    import torch

    from model.serving.online import Predictor

    torch.set_num_threads(1)
    tally = Tally("stream")
    ckpt = tiny_checkpoint(folder / "tiny.pt")
    check = StreamCheck(Predictor.from_checkpoint(ckpt, device="cpu"), Predictor.from_checkpoint(ckpt, device="cpu"))

    def one(data):
        made, kind = stream_example(data, check)
        tally.generated[made.split(":")[0]] += 1
        return kind

    _campaign(tally, examples, seed_value, one)
    start = time.perf_counter()
    rc, out, err, rss = run_stream_process(ckpt, check.lines, flood_bytes=flood_mb << 20, max_line_bytes=LIMIT_BYTES,
                                           max_tracks=LIMIT_TRACKS)
    lines = [x for raw in check.lines for x in raw.split(b"\n")]
    nonblank = sum(1 for x in lines if x.strip()) + (flood_mb > 0)
    half = len(check.lines) // 2
    flood_at = sum(1 for raw in check.lines[:half] for x in raw.split(b"\n") if x.strip())  # answers before it
    answers = [json.loads(x) for x in out]
    if flood_mb and len(answers) == nonblank:
        flood = answers.pop(flood_at)
        if "over the limit" not in flood.get("error", ""):
            tally.broken.append(f"the {flood_mb} MB line was answered {json.dumps(flood)[:200]}")
    inproc = [json.loads(x) for x in check.answers]
    same = len(answers) == len(inproc) and all(
        ("error" in a) == ("error" in b) and a.get("predictions") == b.get("predictions") for a, b in zip(answers, inproc))
    rc_valid, out_valid, err_valid, rss_valid = run_stream_process(
        ckpt, check.shadow_lines, max_line_bytes=LIMIT_BYTES, max_tracks=LIMIT_TRACKS)
    tally.process = {"exit": rc, "traceback": "Traceback" in err or "Traceback" in err_valid, "answers": len(out),
                     "nonblank": nonblank, "same": same, "rss_mb": rss / 1024, "rss_valid_mb": rss_valid / 1024,
                     "valid_exit": rc_valid, "valid_answers": len(out_valid), "valid_lines": len(check.shadow_lines),
                     "seconds": time.perf_counter() - start}
    p = tally.process
    problems = [what for what, bad in [
        (f"exit status {rc}, expected 1", rc != 1), ("a traceback on stderr", p["traceback"]),
        (f"{len(out)} answers to {nonblank} non-empty lines", len(out) != nonblank),
        ("answers differ from the in-process ones", not same),
        (f"peak RSS {p['rss_mb']:.0f} MB over 2x the valid feed's {p['rss_valid_mb']:.0f} MB", rss > 2 * rss_valid),
        (f"the valid feed exited {rc_valid} with {len(out_valid)} answers to {len(check.shadow_lines)} lines",
         rc_valid != 0 or len(out_valid) != len(check.shadow_lines))] if bad]
    tally.broken += [f"ptinet stream: {x}" for x in problems]
    if problems:
        tally.outcomes["broken"] += len(problems)
    return tally


def file_campaign(name: str, examples: int, seed_value: int, folder: Path) -> Tally:
    tally = Tally(name)
    check = FileCheck(name, folder)
    _campaign(tally, examples, seed_value, check.run)
    return tally


def table(tallies: list[Tally]) -> list[str]:
    lines = ["| reader | inputs run | answered / read | errors (documented) | escapes | broken checks | seconds |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for t in tallies:
        ok = t.outcomes["ok"] + t.outcomes["rejected"] + t.outcomes["value"]
        errors = t.outcomes["failed"] + t.outcomes["InputError"]
        lines.append(f"| {t.reader} | {t.examples} | {ok} | {errors} | {t.outcomes['escape']} | "
                     f"{t.outcomes['broken']} | {t.seconds:.0f} |")
    return lines


def stream_table(t: Tally) -> list[str]:
    o, p = t.outcomes, t.process
    gen = ", ".join(f"{k} {v}" for k, v in sorted(t.generated.items()))
    lines = [f"stream lines generated: {gen}; answered: ok {o['ok']}, with rejected tracks {o['rejected']}, "
             f"refused whole {o['failed']}, blank {o['blank']}, split by a mutation {o['split']}"]
    if p:
        lines += ["", "| ptinet stream child | exit | traceback | answers / non-empty lines | same as in-process | "
                      "peak RSS MB | seconds |", "|---|---:|---|---:|---|---:|---:|",
                  f"| mixed feed + flood line | {p['exit']} | {'yes' if p['traceback'] else 'no'} | "
                  f"{p['answers']} / {p['nonblank']} | {'yes' if p['same'] else 'no'} | {p['rss_mb']:.0f} | "
                  f"{p['seconds']:.0f} |",
                  f"| valid lines alone | {p['valid_exit']} | - | {p['valid_answers']} / {p['valid_lines']} | - | "
                  f"{p['rss_valid_mb']:.0f} | - |"]
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=10000, help="generated inputs per reader")
    ap.add_argument("--readers", default=",".join(READERS), help=f"comma-separated, of {', '.join(READERS)}")
    ap.add_argument("--seed", type=int, default=0, help="hypothesis seed (the same seed gives the same inputs)")
    ap.add_argument("--flood-mb", type=int, default=1024,
                    help="the one over-long stream line fed to the child, in MiB (0: none)")
    args = ap.parse_args()
    names = [r for r in args.readers.split(",") if r]
    unknown = sorted(set(names) - set(READERS))
    if unknown or not names:
        ap.error(f"--readers: expected some of {', '.join(READERS)}, got {args.readers!r}")
    if args.examples < 1 or args.flood_mb < 0:
        ap.error("--examples must be positive and --flood-mb >= 0")
    tallies = []
    with tempfile.TemporaryDirectory(prefix="fuzz_readers_") as d:
        for name in names:
            folder = Path(d) / name
            folder.mkdir()
            tallies.append(stream_campaign(args.examples, args.seed, args.flood_mb, folder) if name == "stream"
                           else file_campaign(name, args.examples, args.seed, folder))
            print(f"{name}: {tallies[-1].examples} inputs in {tallies[-1].seconds:.0f} s", file=sys.stderr, flush=True)
    load = os.getloadavg()
    print(f"Readers' fuzz campaign: {args.examples} inputs requested per reader, seed {args.seed}, "
          f"load average {load[0]:.2f} on {os.cpu_count()} CPUs\n")
    print("\n".join(table(tallies)))
    for t in tallies:
        if t.reader == "stream":
            print()
            print("\n".join(stream_table(t)))
    for t in tallies:
        reasons = Counter(_reason_kind(x) for x in t.broken)
        for line in t.escapes[:SHOWN]:
            print(f"\nescape ({t.reader}): {line}")
        for line in t.broken[:SHOWN]:
            print(f"\nbroken check ({t.reader}): {line}")
        if len(t.escapes) + len(t.broken) > 2 * SHOWN:
            print(f"... {len(t.escapes)} escapes and {len(t.broken)} broken checks in all for {t.reader}; "
                  f"most common: {reasons.most_common(3)}")
    short = [t.reader for t in tallies if t.examples < args.examples]
    if short:
        print(f"\nfewer than {args.examples} inputs ran for {', '.join(short)} (hypothesis stopped early)")
    return 1 if short or any(t.escapes or t.broken for t in tallies) else 0


if __name__ == "__main__":
    sys.exit(main())
