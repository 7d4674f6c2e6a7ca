"""Fault report: faults injected into extract, flow and the trainer, corrupt shards, fuzzed parser inputs.

For each stage (``tests/faultkit.py`` scenarios: the built-in sample through
``ptinet-prep extract`` and ``ptinet-prep flow --method dis``, a tiny model
through ``ptinet train``) it

- SIGKILLs a CLI run at ``--moments`` random moments of its work for each of
  ``--seeds`` seeds (each a delay drawn uniformly over the uninterrupted run's
  duration, ``random.Random(f"{seed}/{moment}")``);
- makes a CLI run exit just before, and just after, each of its commits (every
  ``os.replace``: shards, resume records, checkpoints, logs), all of them;

then reruns the stage and compares with an uninterrupted run (same shard set
and content checksums; for the trainer the same parameters in last.pt and
best.pt and the same metrics.jsonl). It then flips one byte in each extracted
shard (is it named by ``verify``, and replaced by a rerun?) and runs the parser
fuzzing campaign of ``tests/test_fuzz_parsers.py`` and ``tests/test_xmlio.py``.
Prints Markdown tables; asserts nothing.

Run: ``python bench/fault_report.py [--seeds 3] [--moments 20] [--stages extract,flow,train] [--fuzz-examples 200]``
(about 40 minutes on a busy 2-core CPU with the defaults); one line per fault goes to stderr.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

import h5py  # noqa: E402
import torch  # noqa: E402

from faultkit import (ExtractScenario, FlowScenario, TrainScenario, can_mount_tmpfs, commit_crash,  # noqa: E402
                      count_commits, is_shard_temporary, random_kill, run_on_full_disk, shard_temporaries, snapshot)
from pipeline.schema import list_shards  # noqa: E402
from pipeline.status import verify_shards  # noqa: E402

SCENARIOS = {"extract": ExtractScenario, "flow": FlowScenario, "train": TrainScenario}


def _kind(fault: str) -> str:
    if fault.startswith("SIGKILL"):
        return "SIGKILL at a random moment"
    return re.sub(r" \d+(/\d+)?$", "", fault.replace("commit", "each commit"))


def _logged(outcome):
    """``outcome``, after a progress line on stderr."""
    print(f"{outcome.stage}: {outcome.fault}: {'recovered' if outcome.recovered else 'NOT RECOVERED'}",
          file=sys.stderr, flush=True)
    return outcome


def inject(stage: str, work: Path, seeds: int, moments: int) -> tuple[list, float]:
    scn = SCENARIOS[stage](work)
    outcomes = [_logged(random_kill(scn, seed, moment)) for seed in range(seeds) for moment in range(moments)]
    total = count_commits(scn.group, scn.args(scn.fresh()))
    outcomes += [_logged(commit_crash(scn, n, mode=mode, total=total))
                 for n in range(1, total + 1) for mode in ("before", "after")]
    return outcomes, scn.duration_s


def fault_table(outcomes: list) -> list[str]:
    rows = defaultdict(list)
    for o in outcomes:
        rows[(o.stage, _kind(o.fault))].append(o)
    lines = ["| stage | fault | injected | landed mid-run | half-written outputs left | outputs neither old nor "
             "final | rerun equals an uninterrupted run | temporaries left after the rerun: shards, records/logs |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for (stage, kind), group in rows.items():
        temps = [t for o in group for t in o.temporaries]
        shards = sum(map(is_shard_temporary, temps))
        lines.append(f"| {stage} | {kind} | {len(group)} | {sum(o.landed for o in group)} | "
                     f"{sum(o.left_bad for o in group)} | {sum(o.left_foreign for o in group)} | "
                     f"{sum(o.rerun_ok and o.same for o in group)}/{len(group)} | {shards}, {len(temps) - shards} |")
    return lines


def corrupt_shards(work: Path) -> list[str]:
    """Flip one byte inside a data chunk of each extracted shard; does verify name it, does a rerun fix it?"""
    scn = ExtractScenario(work)
    out = scn.fresh()
    shutil.copytree(scn.work / "reference", out)
    shards = list_shards(out)
    for i, p in enumerate(shards):
        with h5py.File(p, "r") as f:
            ds = f["frames"] if "frames" in f else f["boxes"]
            info = ds.id.get_chunk_info(i % ds.id.get_num_chunks()) if ds.chunks else None
            offset = info.byte_offset + info.size // 2 if info else ds.id.get_offset() + ds.id.get_storage_size() // 2
        data = bytearray(p.read_bytes())
        data[offset] ^= 0xFF
        p.write_bytes(bytes(data))
    named = {rel for rel, _ in verify_shards(out, progress=False).bad}
    scn.rerun(out)
    after = snapshot(out)
    restored = sum(after.checksums.get(k) == v for k, v in scn.reference.checksums.items())
    return ["| corrupt shards (one byte flipped in a data chunk) | injected | named by `ptinet-prep verify` | "
            "replaced by an extract rerun |", "|---|---:|---:|---:|",
            f"| extract output of the sample | {len(shards)} | {len(named)} | {restored} |"]


def full_disk(work: Path) -> list[str]:
    """extract and flow through the CLI on a tmpfs too small for their output, then rerun once it grew."""
    work.mkdir(parents=True)
    if not can_mount_tmpfs(work):
        return ["(no full-disk runs: this kernel does not let a user namespace mount a tmpfs)"]
    lines = ["| stage on a full tmpfs | tmpfs | exit status | the run | half-written shards or shard temporaries "
             "left | rerun after it grew equals an uninterrupted run |",
             "|---|---:|---:|---|---:|---|"]
    extract, flow = ExtractScenario(work / "extract"), FlowScenario(work / "flow")
    runs = [("extract", extract, size, None) for size in (10, 25, 40, 60, 90)]
    runs += [("flow", flow, size, flow.base) for size in (60, 80, 95)]
    for i, (name, scn, size, seed) in enumerate(runs):
        run = run_on_full_disk(scn, work / f"run{i}", size_mb=size, seed_from=seed)
        left = snapshot(run.after_full)
        if "Traceback" in run.stderr or run.rc not in (0, 1):
            said = "crashed"
        elif run.rc == 1 and "No space left on device" in run.stdout:
            said = "clips failed: No space left on device for <shard> ..."
        else:
            said = "fitted: done" if run.rc == 0 else "failed otherwise"
        same = run.rerun_rc == 0 and snapshot(run.after_rerun) == scn.reference
        lines.append(f"| {name} | {size} MB | {run.rc} | {said} | "
                     f"{len(left.bad) + len(shard_temporaries(left))} | {'yes' if same else 'no'} |")
    lines.append(f"\n(the uninterrupted extract writes {_mb(extract.work / 'reference'):.0f} MB of shards; flow "
                 f"turns its clip's {_mb(flow.base):.0f} MB into {_mb(flow.reference_out):.0f} MB and needs room for "
                 "a shard and its flow uncompressed while it rebuilds it)")
    return lines


def _mb(out: Path) -> float:
    return sum(p.stat().st_size for p in list_shards(out)) / 1e6


def fuzz(examples: int) -> list[str]:
    env = {**os.environ, "PTINET_FUZZ_EXAMPLES": str(examples)}
    lines = ["| input campaign | tests | examples generated | outcome |", "|---|---:|---:|---|"]
    for name, path in (("mutated JAAD/PIE/TITAN files, every parser (hypothesis)", "tests/test_fuzz_parsers.py"),
                       ("XML bombs, XXE, external DTDs, oversize, bad encodings", "tests/test_xmlio.py")):
        res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", path,
                              "--hypothesis-show-statistics"], cwd=REPO, env=env, capture_output=True, text=True)
        passed = re.search(r"(\d+) passed", res.stdout)
        failed = re.search(r"(\d+) failed", res.stdout)
        generated = sum(int(n) for n in re.findall(r"(\d+) passing examples", res.stdout))
        outcome = "all passed" if res.returncode == 0 else f"{failed.group(1) if failed else '?'} failed"
        tests = int(passed.group(1) if passed else 0) + int(failed.group(1) if failed else 0)
        lines.append(f"| {name} | {tests} | {generated or '-'} | {outcome} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the random SIGKILLs")
    ap.add_argument("--moments", type=int, default=20, help="random SIGKILLs per seed and stage")
    ap.add_argument("--stages", default="extract,flow,train", help="comma-separated, of extract, flow, train")
    ap.add_argument("--fuzz-examples", type=int, default=200, help="hypothesis examples per fuzz test (0: skip)")
    args = ap.parse_args()
    stages = [s for s in args.stages.split(",") if s]
    unknown = sorted(set(stages) - set(SCENARIOS))
    if unknown:
        ap.error(f"--stages: unknown {unknown}, expected some of {sorted(SCENARIOS)}")
    torch.set_num_threads(1)
    t0 = time.time()
    head = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO, capture_output=True, text=True)
    print(f"# Fault report ({os.cpu_count()}-core CPU, torch {torch.__version__}, commit "
          f"{head.stdout.strip() or 'unknown'}, load average {os.getloadavg()[0]:.1f} at start)\n")
    print(f"SIGKILL at a random moment: {args.moments} moments x {args.seeds} seeds = "
          f"{args.moments * args.seeds} per stage (`--seeds {args.seeds} --moments {args.moments}`); "
          f"exit before/after each commit: every commit of the stage.\n")
    outcomes, durations = [], {}
    with tempfile.TemporaryDirectory(prefix="ptinet_faults_") as tmp:
        for stage in stages:
            got, durations[stage] = inject(stage, Path(tmp) / stage, args.seeds, args.moments)
            outcomes += got
        print("\n".join(fault_table(outcomes)))
        print("\nUninterrupted run (in process): " + ", ".join(f"{s} {d:.1f} s" for s, d in durations.items()))
        failures = [o for o in outcomes if not o.recovered]
        print(f"\n{len(outcomes)} faults injected, {len(outcomes) - len(failures)} recovered exactly.")
        for o in failures:
            print(f"- not recovered: {o.stage}, {o.fault}: {o.detail or 'outputs left half-written or foreign'}")
        print()
        print("\n".join(corrupt_shards(Path(tmp) / "corrupt")))
        print()
        print("\n".join(full_disk(Path(tmp) / "full")))
    if args.fuzz_examples:
        print()
        print("\n".join(fuzz(args.fuzz_examples)))
    print(f"\n(total {time.time() - t0:.0f} s, load average {os.getloadavg()[0]:.1f} at the end)")


if __name__ == "__main__":
    main()
