"""Resume records: what each stage has done, keyed by the content hash of its inputs.

Each stage keeps one small JSON file per unit of work (one video) under
``<out>/.ptinet/<stage>/``. A unit is skipped on a rerun only when its record
says ``done``, the hash of its inputs is unchanged, and its outputs verify.
One file per unit means parallel workers and ``--part K/N`` array jobs never
write the same file, and their records combine by simply being in one folder.
"""
from __future__ import annotations

import fcntl
import glob
import hashlib
import json
import os
import time
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Callable, Iterable

from .atomic import write_json_atomic

STATE_DIR = ".ptinet"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def hash_inputs(files: Iterable[Path], params: dict) -> str:
    """SHA-256 of the files' names and bytes (a missing file hashes as missing) and the parameters."""
    h = hashlib.sha256()
    for p in files:
        p = Path(p)
        h.update(f"file:{p.name}|".encode())
        try:
            with open(p, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
        except FileNotFoundError:
            h.update(b"<missing>")
    h.update(json.dumps(params, sort_keys=True, default=str).encode())
    return h.hexdigest()


@dataclass
class UnitRecord:
    unit: str
    input_hash: str
    status: str  # "done", "failed", or "pending" (being redone; a killed run leaves it so)
    outputs: list[str] = field(default_factory=list)  # paths relative to the output folder
    error: str = ""
    info: dict = field(default_factory=dict)
    finished: float = 0.0


class ResumeLog:
    """The resume records of one stage in one output folder."""

    def __init__(self, out: Path, stage: str):
        self.out = Path(out)
        self.stage = stage
        self.dir = self.out / STATE_DIR / stage

    def _path(self, unit: str) -> Path:
        safe = unit.replace("/", "__")
        return self.dir / f"{safe}.json"

    def get(self, unit: str) -> UnitRecord | None:
        p = self._path(unit)
        try:
            return UnitRecord(**json.loads(p.read_text(encoding="utf-8")))
        except FileNotFoundError:
            return None
        except (ValueError, TypeError):
            return None  # an unreadable record is treated as no record: the unit is redone

    def records(self) -> list[UnitRecord]:
        out = []
        for p in sorted(self.dir.glob("*.json")):
            try:
                out.append(UnitRecord(**json.loads(p.read_text(encoding="utf-8"))))
            except (ValueError, TypeError):
                continue
        return out

    def is_done(self, unit: str, input_hash: str, verify: Callable[[Path], None] | None = None) -> bool:
        """True when ``unit`` finished with these inputs and every output still verifies."""
        rec = self.get(unit)
        if rec is None or rec.status != "done" or rec.input_hash != input_hash:
            return False
        for rel in rec.outputs:
            p = self.out / rel
            if not p.exists():
                return False
            if verify is not None:
                try:
                    verify(p)
                except ValueError:
                    return False
        return True

    def _write(self, rec: UnitRecord) -> None:
        """Write ``rec``, first removing the temporaries of this unit's record that a killed run left."""
        path = self._path(rec.unit)
        for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
            tmp.unlink(missing_ok=True)
        write_json_atomic(path, asdict(rec))

    def mark_done(self, unit: str, input_hash: str, outputs: list[str], info: dict | None = None) -> None:
        self._write(UnitRecord(unit, input_hash, "done", sorted(outputs), "", info or {}, time.time()))

    def mark_pending(self, unit: str, input_hash: str) -> None:
        self._write(UnitRecord(unit, input_hash, "pending", finished=time.time()))

    def mark_failed(self, unit: str, input_hash: str, error: str) -> None:
        self._write(UnitRecord(unit, input_hash, "failed", [], error, {}, time.time()))


def check_part(part: tuple[int, int]) -> tuple[int, int]:
    """``part`` (K, N) as a tuple, or a ValueError unless 1 <= K <= N: the share of a stage's units one
    run takes (``--part K/N``), the same rule for extract, flow and visual."""
    k, n = tuple(part)
    if not (n >= 1 and 1 <= k <= n):
        raise ValueError(f"part must be K/N with 1 <= K <= N, got {k}/{n}")
    return k, n


def part_of(units: list, part: tuple[int, int]) -> list:
    """Part K of N of ``units`` (sorted): every N-th unit from the K-th, so that parts balance."""
    k, n = part
    return [u for i, u in enumerate(units) if i % n == k - 1]


class StageBusy(RuntimeError):
    pass


def _flock(stack: ExitStack, path: Path, mode: int) -> IO | None:
    """Take ``flock(mode)`` on ``path`` without waiting, held until ``stack`` closes; None when it is held."""
    fh = stack.enter_context(open(path, "a+"))
    try:
        fcntl.flock(fh.fileno(), mode | fcntl.LOCK_NB)
    except BlockingIOError:
        return None
    return fh


def _held(paths: Iterable[Path]) -> list[Path]:
    """Those of ``paths`` that a live run holds (probed with a passing exclusive lock)."""
    found = []
    for path in sorted(paths):
        with ExitStack() as probe:
            if _flock(probe, path, fcntl.LOCK_EX) is None:
                found.append(path)
    return found


@contextmanager
def stage_lock(out: Path, stage: str, *, part: tuple[int, int] = (1, 1), excludes: tuple[str, ...] = ()):
    """Hold the lock of one run of ``stage`` on ``out`` (``part=(K, N)``: its K-th of N parts) while it runs.

    A run of the whole stage (N = 1) holds ``<out>/.ptinet/<stage>.lock``
    exclusively; part K of N holds it shared and ``<stage>.partKofN.lock``
    exclusively, and probes the part locks of every other N. So the N parts of
    one array job run at once (they touch disjoint units), and a run that
    could touch the same units as a running one (a second whole run, the same
    part, a whole run beside parts, parts of another N) stops at once with
    :class:`StageBusy` naming the holder, rather than interleaving writes.
    A run of any of the stages in ``excludes`` (whole or a part) on ``out``
    stops this one the same way: extract and flow rewrite the same shards.
    The kernel releases a lock when its holder dies.
    """
    k, n = part
    d = Path(out) / STATE_DIR
    d.mkdir(parents=True, exist_ok=True)
    whole = d / f"{stage}.lock"
    own = whole if n == 1 else d / f"{stage}.part{k}of{n}.lock"
    parts = list(d.glob(f"{stage}.part*of*.lock"))

    def busy(holders: list[Path]) -> StageBusy:
        who = " and ".join(f"another `{p.stem}` run ({p.read_text().strip() or 'another process'})" for p in holders)
        return StageBusy(f"{own}: {who} is working on {out}; wait for it to finish")

    with ExitStack() as stack:
        if n > 1 and _flock(stack, whole, fcntl.LOCK_SH) is None:
            raise busy([whole])  # a whole run
        fh = _flock(stack, own, fcntl.LOCK_EX)
        if fh is None:  # the same part; for a whole run, a whole run or some parts
            raise busy([own] if n > 1 else (_held(parts) or [whole]))
        running = _held(p for p in parts if not p.name.endswith(f"of{n}.lock")) if n > 1 else []
        if running:
            raise busy(running)  # parts of another N
        others = _held(p for other in excludes for p in (d / f"{other}.lock", *d.glob(f"{other}.part*of*.lock")))
        if others:
            raise busy(others)  # another stage that writes the same files
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}")
        fh.flush()
        yield
