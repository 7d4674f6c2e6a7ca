"""Atomic writes: every file ptinet writes lands whole, or not at all.

:func:`atomic_path` is the one way outputs are written. The writer (h5py,
torch.save, OpenCV, matplotlib or a plain ``open``) writes a unique temporary
``.<name>.<random>.tmp`` in the target's folder; only when it finished without
an exception is that file flushed to disk (fsync), given the mode a plain
``open()`` would have given it, and renamed over the target, which a reader
therefore sees either as it was or as it is now. A killed process leaves at
most a ``.*.tmp`` file, which the stages delete on their next run.
"""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def published_mode() -> int:
    """The mode of a finished output: what a plain ``open()`` gives under the umask (0644 under 022).

    mkstemp creates temporaries as 0600, which would leave e.g. ``best.pt`` unreadable to a colleague.
    """
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: Path, *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a new empty temporary file beside ``path``; on a normal exit, publish it as ``path``.

    ``suffix`` ends the temporary's name: writers that pick the format by the
    file name (OpenCV, matplotlib) need e.g. ``".tmp.png"``. On any exception
    (KeyboardInterrupt included) the temporary is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        _fsync(tmp)
        os.chmod(tmp, published_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(path: Path, obj) -> None:
    """``obj`` as indented JSON with sorted keys (stable bytes for the same content)."""
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=True))
