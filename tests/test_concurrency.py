"""Two runs of a stage on one output folder at once, each through the real CLI.

The first run is a subprocess, stopped (SIGSTOP) as soon as it holds its
stage lock; the second runs the same command in this process while the first
is frozen mid-run. The second must stop at once with a message naming the
first, write nothing, and the first, continued, must end with exactly the
shards of an uninterrupted run.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from faultkit import REPO, cli_command, lock_held_by, snapshot


@contextmanager
def frozen_run(args: list[str], out: Path, lock: str, timeout_s: float = 300):
    """Start ``ptinet-prep ARGS``, SIGSTOP it once it holds ``<out>/.ptinet/<lock>.lock``, yield it,
    then SIGCONT it and wait for it to finish."""
    proc = subprocess.Popen(cli_command("prep", *args), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        held, deadline = lock_held_by(out, lock, proc.pid), time.monotonic() + timeout_s
        while not held() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        os.kill(proc.pid, signal.SIGSTOP)
        assert proc.poll() is None and held(), "the first run ended before it could be stopped mid-run"
        yield proc
        os.kill(proc.pid, signal.SIGCONT)
        proc.wait(timeout_s)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.kill()
            proc.wait(30)
        proc.stdout.close()
        proc.stderr.close()


def state(out: Path) -> dict[str, int]:
    """Every file under ``out`` (the lock files excepted) -> its mtime in ns."""
    return {p.relative_to(out).as_posix(): p.stat().st_mtime_ns for p in Path(out).rglob("*")
            if p.is_file() and p.suffix != ".lock"}


def assert_refused(args: list[str], out: Path, holder: subprocess.Popen, stage: str) -> None:
    before = state(out)
    res = CliRunner().invoke(cli.prep, args)
    assert res.exit_code == 2, res.output
    assert f"another `{stage}` run (pid {holder.pid}) is working on {out}" in res.output
    assert "wait for it to finish" in res.output
    assert state(out) == before, "the refused run wrote something"


@pytest.mark.parametrize("scenario", ["extract_scn", "flow_scn"])
def test_second_run_of_a_stage_stops_with_a_message_and_the_first_finishes_intact(request, scenario):
    scn = request.getfixturevalue(scenario)
    out = scn.fresh()
    args = scn.args(out)
    with frozen_run(args, out, scn.name) as first:
        assert_refused(args, out, first, scn.name)
    assert first.returncode == 0, first.stderr.read()
    assert snapshot(out) == scn.reference


def test_two_parts_of_an_array_job_run_at_once_and_together_equal_a_full_run(extract_scn):
    out = extract_scn.fresh()
    with frozen_run(extract_scn.args(out) + ["--part", "1/2"], out, "extract.part1of2") as first:
        res = CliRunner().invoke(cli.prep, extract_scn.args(out) + ["--part", "2/2"])
        assert res.exit_code == 0, res.output
    assert first.returncode == 0, first.stderr.read()
    assert snapshot(out) == extract_scn.reference


@pytest.mark.parametrize("first, second", [("1/1", "1/2"), ("1/2", "1/1"), ("1/2", "1/3")])
def test_overlapping_parts_exclude_each_other(extract_scn, first, second):
    out = extract_scn.fresh()
    k, n = first.split("/")
    lock = "extract" if n == "1" else f"extract.part{k}of{n}"
    with frozen_run(extract_scn.args(out) + ["--part", first], out, lock) as holder:
        before = state(out)
        res = CliRunner().invoke(cli.prep, extract_scn.args(out) + ["--part", second])
        assert res.exit_code == 2 and f"another `{lock}` run (pid {holder.pid})" in res.output, res.output
        assert state(out) == before
    assert holder.returncode == 0


def test_extract_and_flow_on_one_folder_exclude_each_other(flow_scn):
    out = flow_scn.fresh()
    with frozen_run(flow_scn.args(out), out, "flow") as first:
        assert_refused(flow_scn.extract.args(out), out, first, "flow")
    assert first.returncode == 0, first.stderr.read()
    assert snapshot(out) == flow_scn.reference
    out = flow_scn.work / "extract_beside_flow"
    with frozen_run(flow_scn.extract.args(out), out, "extract") as first:
        assert_refused(flow_scn.args(out), out, first, "extract")
    assert first.returncode == 0, first.stderr.read()
    assert snapshot(out) == flow_scn.extract.reference
