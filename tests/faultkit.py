"""Fault injection for the stages and the trainer, shared by the fault tests and ``bench/fault_report.py``.

Two ways to stop a real run (the ``ptinet-prep`` / ``ptinet`` CLI in a subprocess):

- :func:`sigkill_after`: SIGKILL after a delay drawn at random once the run
  has started working (it holds its stage lock, or wrote ``config.json``);
  nothing in the code under test knows about it.
- :func:`crash_at_commit`: the subprocess dies (``os._exit``) just before or
  just after its n-th ``os.replace``, the commit point of every atomic write
  in the project (shards, resume records, checkpoints, logs). Enumerating n
  visits every boundary between two durable states.

:func:`snapshot` describes an output folder (shard checksums, shards that fail
verification, temporary files), so a test can compare a rerun with an
uninterrupted run.
"""
from __future__ import annotations

import json
import os
import random
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import h5py
import torch
from click.testing import CliRunner

import cli
from model.network.checkpoint import CheckpointError, load_checkpoint
from model_shards import make_shards
from pipeline.extract import ExtractConfig, run_extract
from pipeline.flow import FlowConfig, run_flow
from pipeline.sample import SampleConfig, write_sample
from pipeline.schema import ShardError, list_shards, verify_shard

REPO = Path(__file__).resolve().parents[1]
GROUPS = {"prep": "cli.prep()", "main": "cli.main()"}
KILLED = 137  # the exit status a crash-at-commit subprocess dies with, as after SIGKILL
COUNT_TAG = "ptinet-commits"

# Runs the CLI with os.replace wrapped: dies just before (mode "before") or after ("after") commit N
# (counting only commits to files named ONLY when that is not empty); N = 0 never dies and prints
# how many commits the run made.
_CRASHING = """
import atexit, os, sys
mode, n, only = sys.argv.pop(1), int(sys.argv.pop(1)), sys.argv.pop(1)
real, count = os.replace, [0]
def replace(src, dst, **kw):
    if only and os.path.basename(dst) != only:
        return real(src, dst, **kw)
    count[0] += 1
    if count[0] == n and mode == "before":
        os._exit({killed})
    real(src, dst, **kw)
    if count[0] == n:
        os._exit({killed})
os.replace = replace
atexit.register(lambda: sys.stderr.write(f"{tag} {{count[0]}}\\n"))
import cli
{entry}
"""


def cli_command(group: str, *args: str) -> list[str]:
    """``python -c 'import cli; cli.prep()' ARGS`` (group ``prep``) or ``cli.main()`` (group ``main``)."""
    return [sys.executable, "-c", f"import cli; {GROUPS[group]}", *map(str, args)]


def lock_held_by(out: Path, stage: str, pid: int) -> Callable[[], bool]:
    """A predicate: the stage lock file of ``out`` names ``pid`` (the run is inside its stage)."""
    path = Path(out) / ".ptinet" / f"{stage}.lock"

    def held() -> bool:
        try:
            return path.read_text().strip() == f"pid {pid}"
        except OSError:
            return False
    return held


def sigkill_after(cmd: list[str], *, started: Callable[[int], Callable[[], bool]], delay_s: float,
                  timeout_s: float = 300) -> bool:
    """Start ``cmd``, wait until ``started(pid)()`` holds, sleep ``delay_s``, SIGKILL it.

    Returns True when the signal landed on a running process, False when the
    run had already ended (then it ran to completion and must have succeeded).
    """
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        ready = started(proc.pid)
        deadline = time.monotonic() + timeout_s
        while not ready() and proc.poll() is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{cmd[3:]} did not start working within {timeout_s} s")
            time.sleep(0.005)
        time.sleep(delay_s)
        if proc.poll() is not None:
            if proc.returncode != 0:
                tail = proc.stderr.read()[-2000:]
                raise AssertionError(f"{cmd[3:]} failed on its own (rc {proc.returncode}): {tail}")
            return False
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
        return True
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
        proc.stderr.close()


def sigkill_landing(cmd: list[str], *, started, delay_s: float, tries: int = 4,
                    timeout_s: float = 300) -> tuple[bool, float]:
    """:func:`sigkill_after`, halving the delay and rerunning (``cmd`` must be idempotent, as stages
    are) while the run ends before the signal; returns (landed, the delay that was used)."""
    for _ in range(tries):
        if sigkill_after(cmd, started=started, delay_s=delay_s, timeout_s=timeout_s):
            return True, delay_s
        delay_s /= 2
    return False, delay_s


def crash_at_commit(group: str, args: list[str], n: int, *, mode: str = "after", only: str = "",
                    timeout_s: float = 300) -> subprocess.CompletedProcess:
    """Run the CLI dying at commit ``n`` (see the module doc), counting only commits to files named
    ``only`` when given (e.g. ``last.pt``); ``n = 0`` runs to the end."""
    if mode not in ("before", "after"):
        raise ValueError(f"mode must be 'before' or 'after', got {mode!r}")
    code = _CRASHING.format(killed=KILLED, tag=COUNT_TAG, entry=GROUPS[group])
    return subprocess.run([sys.executable, "-c", code, mode, str(n), only, *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout_s)


def count_commits(group: str, args: list[str], *, only: str = "") -> int:
    """How many ``os.replace`` commits (to files named ``only``) an uninterrupted run of ``args`` makes (it runs it)."""
    res = crash_at_commit(group, args, 0, only=only)
    if res.returncode != 0:
        raise AssertionError(f"{args}: rc {res.returncode}: {res.stderr[-2000:]}")
    tags = [line for line in res.stderr.splitlines() if line.startswith(COUNT_TAG)]
    return int(tags[-1].split()[1])


@dataclass(frozen=True)
class Snapshot:
    """An output folder: ``checksums`` (shard path -> checksum attribute) of the shards that verify,
    ``bad`` (shard path -> reason) of those that do not, ``temporaries`` (paths of ``.*.tmp`` files)."""

    checksums: dict[str, str]
    bad: dict[str, str] = field(default_factory=dict)
    temporaries: tuple[str, ...] = ()


def snapshot(out: Path) -> Snapshot:
    out = Path(out)
    sums, bad = {}, {}
    for p in list_shards(out):
        rel = p.relative_to(out).as_posix()
        try:
            verify_shard(p)
            with h5py.File(p, "r") as f:
                sums[rel] = str(f.attrs["checksum"])
        except ShardError as e:
            bad[rel] = e.reason
    temps = tuple(sorted(p.relative_to(out).as_posix() for p in out.rglob(".*.tmp")))
    return Snapshot(checksums=sums, bad=bad, temporaries=temps)


def shard_temporaries(snap: Snapshot) -> list[str]:
    """The temporaries that are shard copies (``.<name>.h5.<random>.tmp``), not records or logs."""
    return [t for t in snap.temporaries if is_shard_temporary(t)]


def is_shard_temporary(path: str) -> bool:
    return ".h5." in Path(path).name


# --- scenarios: one stage (or the trainer) on a small input, its uninterrupted run, and a rerun ---------

_SHARED: dict = {}


def shared(cls, tmp_path_factory):
    """One ``cls`` scenario per test session (its folders under pytest's temporary root), so the
    test modules that use it pay for its uninterrupted run once."""
    if cls not in _SHARED:
        _SHARED[cls] = cls(tmp_path_factory.mktemp(cls.name))
    return _SHARED[cls]


@dataclass(frozen=True)
class Outcome:
    """What one injected fault did and whether the rerun recovered everything.

    ``landed``: the fault stopped a running process (False: the run had ended
    first). ``left_bad``: outputs under a final name that failed verification
    right after the fault; ``left_foreign``: outputs that were neither as
    before the run nor as an uninterrupted run leaves them. ``same``: after
    the rerun, exactly the outputs of an uninterrupted run (``detail`` says
    what differs). ``temporaries``: temporary files left after the rerun
    (relative paths).
    """

    stage: str
    fault: str
    landed: bool
    left_bad: int
    left_foreign: int
    rerun_ok: bool
    same: bool
    temporaries: tuple[str, ...]
    detail: str = ""

    @property
    def recovered(self) -> bool:
        return self.rerun_ok and self.same and not self.left_bad and not self.left_foreign


class _Scenario:
    name = ""
    group = "prep"
    duration_s = 0.0

    def __init__(self, work: Path):
        self.work = Path(work)
        self._n = 0

    def fresh(self) -> Path:
        """A new output folder in the state a faulted run starts from."""
        self._n += 1
        return self.work / f"run{self._n}"

    def left_state(self, out: Path) -> tuple[int, int]:
        snap, ref = snapshot(out), self.reference.checksums
        foreign = [k for k, v in snap.checksums.items() if v != ref.get(k) and v != self.before.get(k)]
        return len(snap.bad), len(foreign)

    def compare(self, out: Path) -> tuple[bool, str, tuple[str, ...]]:
        """(same outputs as the uninterrupted run, what differs, temporaries left)."""
        snap = snapshot(out)
        ref = self.reference.checksums
        diff = sorted(set(ref) ^ set(snap.checksums))
        diff += sorted(k for k in ref if snap.checksums.get(k, ref[k]) != ref[k])
        detail = "; ".join(f"{k}: {why}" for k, why in snap.bad.items())
        detail = detail or (f"shards differ: {diff[:3]}" if diff else "")
        return not diff and not snap.bad, detail, snap.temporaries


class ExtractScenario(_Scenario):
    """``ptinet-prep extract`` of the built-in sample (rendered MP4s: frames are stored)."""

    name = "extract"

    def __init__(self, work: Path, *, clips: int = 2, frames: int = 60, size: tuple[int, int] = (640, 360)):
        super().__init__(work)
        self.root = write_sample(SampleConfig(out=self.work / "JAAD", clips=clips, frames=frames, width=size[0],
                                              height=size[1]))
        t0 = time.perf_counter()
        assert self.rerun(self.work / "reference")
        self.duration_s = time.perf_counter() - t0
        self.reference, self.before = snapshot(self.work / "reference"), {}

    def args(self, out: Path) -> list[str]:
        return ["extract", "--dataset", "jaad", "--root", str(self.root), "--out", str(out), "--no-progress"]

    def started(self, out: Path):
        return lambda pid: lock_held_by(out, "extract", pid)

    def rerun(self, out: Path) -> bool:
        return self.rerun_result(out).ok

    def rerun_result(self, out: Path):
        """The stage run in this process on ``out``: its :class:`pipeline.extract.ExtractResult`."""
        return run_extract(ExtractConfig(dataset="jaad", root=self.root, out=out, verbose=False))


class FlowScenario(_Scenario):
    """``ptinet-prep flow --method dis`` on the extracted sample (one clip; 1 thread, so it is deterministic)."""

    name = "flow"

    def __init__(self, work: Path, *, clips: int = 1, frames: int = 48, size: tuple[int, int] = (320, 180)):
        super().__init__(work)
        self.extract = ExtractScenario(self.work / "extract", clips=clips, frames=frames, size=size)
        self.base = self.extract.work / "reference"
        self.before = self.extract.reference.checksums
        self.reference_out = self.fresh()
        t0 = time.perf_counter()
        assert self.rerun(self.reference_out)
        self.duration_s = time.perf_counter() - t0
        self.reference = snapshot(self.reference_out)

    def fresh(self, *, done: bool = False) -> Path:
        """A copy of the extracted shards, or with ``done`` of the uninterrupted flow run's folder."""
        out = super().fresh()
        shutil.copytree(self.reference_out if done else self.base, out)
        return out

    def args(self, out: Path) -> list[str]:
        return ["flow", str(out), "--method", "dis", "--threads", "1", "--no-progress"]

    def started(self, out: Path):
        return lambda pid: lock_held_by(out, "flow", pid)

    def rerun(self, out: Path) -> bool:
        return self.rerun_result(out).ok

    def rerun_result(self, out: Path):
        """The stage run in this process on ``out``: its :class:`pipeline.flow.FlowResult`."""
        return run_flow(FlowConfig(out=out, method="dis", threads=1, progress=False))


_TIMING = ("time_s", "samples_per_s")


class TrainScenario(_Scenario):
    """``ptinet train`` of a tiny model for a few epochs on tiny annotation-only shards (1 thread)."""

    name = "train"
    group = "main"

    def __init__(self, work: Path, *, epochs: int = 3, tracks: int = 5, length: int = 120):
        super().__init__(work)
        self.epochs = epochs
        self.shards = self.work / "shards"
        make_shards(self.shards, tracks=tracks, length=length, val=1)
        t0 = time.perf_counter()
        assert self.rerun(self.work / "reference")
        self.duration_s = time.perf_counter() - t0
        self.reference_run = self._state(self.work / "reference")

    def args(self, out: Path) -> list[str]:
        # --preset paper: best by val_loss, which this tiny run improves every epoch, so that each epoch
        # writes best.pt too (the kill points need it); the lean preset's val_ade need not improve.
        return ["train", str(self.shards), "--out", str(out), "--preset", "paper", "--epochs", str(self.epochs),
                "--batch-size", "2", "--hidden", "8", "--set", "latent=4", "--set", "decoder_hidden=8", "--threads", "1",
                "--no-progress"]

    def started(self, out: Path):
        return lambda pid: (lambda: (Path(out) / "config.json").exists())

    def rerun(self, out: Path) -> bool:
        resume = ["--resume"] if (Path(out) / "last.pt").exists() else []
        res = CliRunner().invoke(cli.main, self.args(out) + resume)
        return res.exit_code == 0

    @staticmethod
    def _state(out: Path) -> dict:
        state = {}
        for name in ("last.pt", "best.pt"):
            ckpt = load_checkpoint(Path(out) / name)
            state[name] = (ckpt["epoch"], ckpt["model"])
        rows = [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]
        state["metrics"] = [{k: v for k, v in r.items() if k not in _TIMING} for r in rows]
        return state

    def left_state(self, out: Path) -> tuple[int, int]:
        bad = 0
        for name in ("last.pt", "best.pt"):
            if (Path(out) / name).exists():
                try:
                    load_checkpoint(Path(out) / name)
                except CheckpointError:
                    bad += 1
        return bad, 0

    def compare(self, out: Path) -> tuple[bool, str, tuple[str, ...]]:
        temps = tuple(sorted(p.name for p in Path(out).glob(".*.tmp")))
        try:
            got = self._state(out)
        except (OSError, ValueError) as e:
            return False, str(e), temps
        ref, diffs = self.reference_run, []
        for name in ("last.pt", "best.pt"):
            (e1, m1), (e2, m2) = ref[name], got[name]
            if e1 != e2 or any(not torch.equal(m1[k], m2[k]) for k in m1):
                diffs.append(f"{name} differs (epoch {e2}, expected {e1})")
        if got["metrics"] != ref["metrics"]:
            diffs.append(f"metrics.jsonl epochs {[r['epoch'] for r in got['metrics']]}, expected "
                         f"{[r['epoch'] for r in ref['metrics']]}" + ("" if len(got["metrics"]) != len(ref["metrics"])
                                                                       else " (values differ)"))
        return not diffs, "; ".join(diffs), temps


def random_kill(scn: _Scenario, seed: int, moment: int = 0) -> Outcome:
    """SIGKILL a CLI run of ``scn`` at a random moment of its work, rerun it in-process, compare.

    The delay is uniform over the uninterrupted run's duration, drawn from
    ``random.Random(f"{seed}/{moment}")``: moments 0, 1, ... of one seed are
    independent draws, the same on every run."""
    out = scn.fresh()
    delay = random.Random(f"{seed}/{moment}").uniform(0, scn.duration_s)
    landed, used = sigkill_landing(cli_command(scn.group, *scn.args(out)), started=scn.started(out), delay_s=delay)
    return _finish(scn, out, f"SIGKILL {used:.2f} s into the work (seed {seed}, moment {moment})", landed)


def commit_crash(scn: _Scenario, n: int, *, mode: str, only: str = "", total: int | None = None) -> Outcome:
    """Crash a CLI run of ``scn`` just ``mode`` (before/after) its n-th commit, rerun it in-process, compare."""
    out = scn.fresh()
    res = crash_at_commit(scn.group, scn.args(out), n, mode=mode, only=only)
    landed = res.returncode == KILLED
    if not landed and res.returncode != 0:
        raise AssertionError(f"{scn.name}: rc {res.returncode}: {res.stderr[-2000:]}")
    what = f"{only or 'commit'} {n}" + (f"/{total}" if total else "")
    return _finish(scn, out, f"exit {mode} {what}", landed)


def _finish(scn: _Scenario, out: Path, fault: str, landed: bool) -> Outcome:
    bad, foreign = scn.left_state(out)
    ok = scn.rerun(out)
    same, detail, temps = scn.compare(out)
    return Outcome(stage=scn.name, fault=fault, landed=landed, left_bad=bad, left_foreign=foreign, rerun_ok=ok,
                   same=same, temporaries=temps, detail=detail)


# --- a real full disk: a small tmpfs in a private user and mount namespace ------------------------

def can_mount_tmpfs(where: Path) -> bool:
    """Whether ``unshare -U -m`` lets this user mount a tmpfs on ``where`` (an empty folder)."""
    if shutil.which("unshare") is None:
        return False
    try:
        res = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
                              f"mount -t tmpfs -o size=1m tmpfs {shlex.quote(str(where))}"],
                             capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return res.returncode == 0


@dataclass(frozen=True)
class FullDisk:
    """A stage run on a tmpfs of ``size_mb``, then rerun after the tmpfs grew: exit codes, output, and
    copies of the output folder after each run (``after_full``, ``after_rerun``)."""

    size_mb: int
    rc: int
    stdout: str
    stderr: str
    rerun_rc: int
    rerun_stderr: str
    after_full: Path
    after_rerun: Path


def run_on_full_disk(scn: _Scenario, work: Path, *, size_mb: int, grown_mb: int = 1000,
                     seed_from: Path | None = None) -> FullDisk:
    """Run ``scn``'s CLI with its output on a ``size_mb`` tmpfs (first a copy of ``seed_from`` when
    given), grow it to ``grown_mb`` (``mount -o remount``), run it again; the tmpfs lives in a
    namespace that ends with the call."""
    work = Path(work)
    mnt = work / "mnt"
    mnt.mkdir(parents=True)
    run = shlex.join(cli_command(scn.group, *scn.args(mnt / "out")))
    q = {k: shlex.quote(str(v)) for k, v in {"mnt": mnt, "w": work, "repo": REPO, "seed": seed_from}.items()}
    seed = f"cp -a {q['seed']} {q['mnt']}/out || exit 96" if seed_from is not None else ""
    script = f"""
        mount -t tmpfs -o size={int(size_mb)}m tmpfs {q['mnt']} && cd {q['repo']} || exit 99
        {seed}
        {run} > {q['w']}/full.out 2> {q['w']}/full.err; echo $? > {q['w']}/full.rc
        cp -a {q['mnt']}/out {q['w']}/after_full || exit 98
        mount -o remount,size={int(grown_mb)}m {q['mnt']} || exit 97
        {run} > {q['w']}/rerun.out 2> {q['w']}/rerun.err; echo $? > {q['w']}/rerun.rc
        cp -a {q['mnt']}/out {q['w']}/after_rerun
    """
    subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", script], check=True, timeout=600)
    text = {name: (work / name).read_text() for name in ("full.rc", "full.out", "full.err", "rerun.rc", "rerun.err")}
    return FullDisk(size_mb=size_mb, rc=int(text["full.rc"]), stdout=text["full.out"], stderr=text["full.err"],
                    rerun_rc=int(text["rerun.rc"]), rerun_stderr=text["rerun.err"], after_full=work / "after_full",
                    after_rerun=work / "after_rerun")
