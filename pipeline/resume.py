"""Resume records: what each stage has done, keyed by the content hash of its inputs.

Each stage keeps one small JSON file per unit of work (one video) under
``<out>/.ptinet/<stage>/``. A unit is skipped on a rerun only when its record
says ``done``, the hash of its inputs is unchanged, and its outputs verify.
One file per unit means parallel workers and ``--part K/N`` array jobs never
write the same file, and their records combine by simply being in one folder.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

STATE_DIR = ".ptinet"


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


def published_mode() -> int:
    """File mode for a finished output: what a plain open() would give under the umask.

    mkstemp creates temporaries as 0600; outputs renamed into place get this instead.
    """
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_json_atomic(path: Path, obj) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=1, sort_keys=True)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, published_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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

    def mark_done(self, unit: str, input_hash: str, outputs: list[str], info: dict | None = None) -> None:
        write_json_atomic(self._path(unit), asdict(UnitRecord(unit, input_hash, "done", sorted(outputs), "", info or {}, time.time())))

    def mark_pending(self, unit: str, input_hash: str) -> None:
        write_json_atomic(self._path(unit), asdict(UnitRecord(unit, input_hash, "pending", finished=time.time())))

    def mark_failed(self, unit: str, input_hash: str, error: str) -> None:
        write_json_atomic(self._path(unit), asdict(UnitRecord(unit, input_hash, "failed", [], error, {}, time.time())))


class StageBusy(RuntimeError):
    pass


@contextmanager
def stage_lock(out: Path, stage: str):
    """Hold an exclusive lock on ``<out>/.ptinet/<stage>.lock`` for the duration of a run.

    A second run of the same stage on the same folder stops at once with a
    message naming the holder, rather than interleaving writes.
    """
    d = Path(out) / STATE_DIR
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{stage}.lock"
    fh = open(path, "a+")
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            raise StageBusy(f"{path}: another `{stage}` run ({holder}) is working on {out}; wait for it to finish") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}")
        fh.flush()
        yield
    finally:
        fh.close()
