"""Readers of user input: every input gives a value or an :class:`InputError`, whatever its bytes.

One reader for each kind of input a user hands ptinet:

* :func:`read_lines`: a binary stream (``ptinet stream``'s stdin) line by line. A line longer than
  ``max_line_bytes`` (default :data:`MAX_LINE_BYTES`, 1 MiB) is not read whole: the reader keeps
  the first ``max_line_bytes + 1`` bytes, skips to the next newline in chunks and yields the line
  with ``data=None`` and its length, so a 10 GB line costs 1 MiB of memory.
* :func:`parse_json`: one JSON text (a stream line, a ``--windows`` row, a card, a .json config).
  orjson checks it first (strict UTF-8, no NaN or Infinity literals, no number beyond float64,
  nesting bounded), then a second pass refuses duplicate keys and keeps integers exact. Containers
  nested deeper than ``max_depth`` (default :data:`MAX_DEPTH`) are refused.
* :func:`read_json_lines`: a JSON-lines file (``ptinet predict --windows FILE``): ``(line, value)``
  per non-blank line, ``value`` being the :class:`InputError` of a bad line, so a caller can skip it.
* :func:`read_config_file`: a run or study config, ``.toml`` (tomllib) or ``.json``, as a dict.
* :func:`read_card`: a JSON card (a zoo entry) as a dict whose required keys have the right types.

Every error is an :class:`InputError` (a ``ValueError``) whose message starts with the file (or
``input`` for stdin) and the line where there is one, then the reason; the reasons are listed in
docs/input.md. No other exception gets out of these readers for any bytes.
"""
from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, before it joined the standard library
    import tomli as tomllib

import orjson

MAX_LINE_BYTES = 1 << 20  # a stream line or --windows row: 100 tracks' boxes and context take about 20 KB
MAX_DEPTH = 64  # a stream line nests 4 deep and a config a few; deeper is not ptinet's input
MAX_FILE_BYTES = 16 << 20  # a config or card file; a bigger one is not a config
SKIP_CHUNK = 1 << 16  # how much of an over-long line is read at a time while skipping it
NON_JSON_NUMBERS = ("NaN", "-NaN", "Infinity", "-Infinity")


class InputError(ValueError):
    """Bad user input: ``source`` (a file, or ``input`` for stdin), ``line`` (1-based, or None for a
    whole file) and ``reason``; the message is ``"<source> line <line>: <reason>"``."""

    def __init__(self, source: str, reason: str, *, line: int | None = None):
        self.source, self.reason, self.line = str(source), reason, line
        where = self.source if line is None else f"{self.source} line {line}"
        super().__init__(f"{where}: {reason}")


@dataclass(frozen=True)
class Line:
    """One line of a stream: ``number`` (1-based), ``data`` (its bytes without the newline, or None
    when it is longer than the limit) and ``size`` (its length in bytes without the newline)."""

    number: int
    data: bytes | None
    size: int

    @property
    def blank(self) -> bool:
        return self.data is not None and not self.data.strip()

    def too_long(self, max_line_bytes: int) -> str:
        """The reason an over-long line is refused."""
        return (f"line of {self.size} bytes, over the limit of {max_line_bytes} bytes "
                "(ptinet stream --max-line-bytes); not read")


def _stream_lines(stream: BinaryIO, max_line_bytes: int) -> Iterator[tuple[bytes | None, int]]:
    while True:
        head = stream.readline(max_line_bytes + 1)
        if not head:
            return
        if head.endswith(b"\n"):
            yield head[:-1], len(head) - 1
            continue
        if len(head) <= max_line_bytes:  # the last line, without a newline
            yield head, len(head)
            continue
        size = len(head)
        while True:  # skip the rest of the line a chunk at a time, counting it
            part = stream.readline(SKIP_CHUNK)
            if not part:
                break
            if part.endswith(b"\n"):
                size += len(part) - 1
                break
            size += len(part)
        yield None, size


def read_lines(source: BinaryIO | Iterable[str | bytes], *, max_line_bytes: int = MAX_LINE_BYTES) -> Iterator[Line]:
    """The lines of ``source``: a binary stream (read with bounded ``readline``) or, for callers
    holding lines already, an iterable of str or bytes lines (a trailing newline is dropped)."""
    if max_line_bytes < 1:
        raise ValueError(f"max_line_bytes must be >= 1, got {max_line_bytes}")
    if hasattr(source, "readline") and not hasattr(source, "encoding"):
        items: Iterable = _stream_lines(source, max_line_bytes)
    else:
        items = ((b, len(b)) for b in ((x.encode("utf-8", "surrogateescape") if isinstance(x, str) else x)
                                      .removesuffix(b"\n") for x in source))
    for number, (data, size) in enumerate(items, start=1):
        yield Line(number, data if data is not None and size <= max_line_bytes else None, size)


class _Duplicate(Exception):
    def __init__(self, key: str):
        self.key = key


def _no_duplicates(pairs: list[tuple[str, object]]) -> dict:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        for k, _ in pairs:
            if k in seen:
                raise _Duplicate(k)
            seen.add(k)
    return out


def _too_deep(value, max_depth: int) -> bool:
    """Whether ``value`` nests containers more than ``max_depth`` deep (iteratively: no recursion)."""
    return _shape(value, max_depth)[0]


def _shape(value, max_depth: int) -> tuple[bool, int]:
    """(whether ``value`` nests containers more than ``max_depth`` deep, how many keys its objects hold)."""
    level, depth, keys = [value], 1, 0
    while level:  # one nesting level at a time (orjson gives plain dicts and lists)
        if depth > max_depth:
            return True, keys
        below = []
        for v in level:
            if type(v) is dict:
                keys += len(v)
                v = v.values()
            below += [x for x in v if type(x) is list or type(x) is dict]
        level, depth = below, depth + 1
    return False, keys


_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_LONG_DIGITS = re.compile(rb"\d{19}")  # an integer of 19 digits or more may not fit 64 bits


def _short(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


def json_reason(data: bytes | str, *, max_depth: int = MAX_DEPTH) -> tuple[object, str | None]:
    """``(value, None)`` for a good JSON text, ``(None, reason)`` for a bad one (see :func:`parse_json`)."""
    try:
        value = orjson.loads(data)
    except orjson.JSONDecodeError as e:
        if isinstance(data, (bytes, bytearray)):
            try:
                bytes(data).decode("utf-8")
            except UnicodeDecodeError as u:
                return None, f"not UTF-8 text ({u.reason} at byte {u.start + 1})"
        if "depth limit" in e.msg or "recursion" in e.msg:
            return None, f"nested deeper than {max_depth} levels"
        if "infinity when parsed" in e.msg:
            return None, f"a number beyond float64's range (about 1.8e308) at character {e.pos + 1}"
        text = data[e.pos:e.pos + 9]
        text = text.decode("utf-8", "replace") if isinstance(text, (bytes, bytearray)) else text
        literal = next((w for w in NON_JSON_NUMBERS if text.startswith(w)), None)
        if literal:
            return None, f"{literal} is not a JSON number at character {e.pos + 1} (write null for an unknown value)"
        return None, f"not valid JSON: {e.msg} at character {e.pos + 1}"
    keys = 0
    if isinstance(value, (dict, list)):
        deep, keys = _shape(value, max_depth)
        if deep:
            return None, f"nested deeper than {max_depth} levels"
    # orjson keeps the last of duplicate keys and reads integers beyond 64 bits as floats. Outside its
    # strings, valid JSON has one colon per key: fewer keys than colons means a duplicate.
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    rest = _STRING.sub(b"", raw)
    if rest.count(b":") == keys and not _LONG_DIGITS.search(rest):
        return value, None
    try:
        value = json.loads(raw.decode("utf-8"), object_pairs_hook=_no_duplicates)
    except _Duplicate as d:
        return None, f"duplicate key {_short(d.key)!r}"
    except (ValueError, RecursionError) as e:
        return None, f"not valid JSON: {_short(str(e), 200)}"
    return value, None


def parse_json(data: bytes | str, *, source: str = "input", line: int | None = None,
               max_depth: int = MAX_DEPTH) -> object:
    """One JSON text's value, or :class:`InputError` naming ``source`` and ``line`` with the reason:
    not UTF-8, not valid JSON (NUL and control bytes included), NaN or Infinity, a number beyond
    float64, nesting deeper than ``max_depth``, a duplicate key."""
    value, reason = json_reason(data, max_depth=max_depth)
    if reason is not None:
        raise InputError(source, reason, line=line)
    return value


def read_json_lines(path: Path, *, max_line_bytes: int = MAX_LINE_BYTES,
                    max_depth: int = MAX_DEPTH) -> Iterator[tuple[int, object]]:
    """``(line, value)`` for every non-blank line of the JSON-lines file ``path``, ``value`` being the
    line's :class:`InputError` when it is bad (over ``max_line_bytes``, or see :func:`parse_json`);
    an unreadable file is an :class:`InputError` raised."""
    try:
        fh = open(path, "rb")
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the path
        raise InputError(str(path), f"cannot read the file ({getattr(e, 'strerror', None) or e})") from None
    with fh:
        try:
            for ln in read_lines(fh, max_line_bytes=max_line_bytes):
                if ln.data is None:
                    yield ln.number, InputError(str(path), f"line of {ln.size} bytes, over the limit of "
                                                           f"{max_line_bytes} bytes; not read", line=ln.number)
                elif not ln.blank:
                    value, reason = json_reason(ln.data, max_depth=max_depth)
                    yield ln.number, value if reason is None else InputError(str(path), reason, line=ln.number)
        except OSError as e:
            raise InputError(str(path), f"cannot read the file ({e.strerror or e})") from None


def _read_bytes(path: Path, max_bytes: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the path
        raise InputError(str(path), f"cannot read the file ({getattr(e, 'strerror', None) or e})") from None
    if len(data) > max_bytes:
        raise InputError(str(path), f"over {max_bytes} bytes; not a config or card file")
    return data


def _toml_too_deep(text: str, max_depth: int) -> bool:
    """Whether a line's key or table header (what comes before its first ``=``) has more than
    ``max_depth`` dotted parts: tomllib's memory grows with the square of a key's parts."""
    return any(line.split("=", 1)[0].count(".") >= max_depth for line in text.splitlines())


def _non_finite(value, path: str = "") -> str | None:
    """The key path of the first NaN or infinite float in ``value`` (iteratively), or None."""
    stack = [(value, path)]
    while stack:
        v, p = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            return p or "(top)"
        if isinstance(v, dict):
            stack.extend((x, f"{p}.{k}" if p else str(k)) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, f"{p}[{i}]") for i, x in enumerate(v))
    return None


def read_config_file(path: Path, *, max_bytes: int = MAX_FILE_BYTES, max_depth: int = MAX_DEPTH) -> dict:
    """A run or study config file as a dict: ``.toml`` (TOML 1.0, tomllib) or ``.json`` (one object).
    :class:`InputError` naming the file for another suffix, an unreadable or over-``max_bytes`` file,
    bytes that are not UTF-8, a syntax error, a duplicate key, nesting deeper than ``max_depth``, a
    NaN or infinite number (TOML's ``nan`` and ``inf`` included), or a top level that is no table."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise InputError(str(path), f"expected a .toml or .json config file, got {suffix or 'no suffix'!r}")
    data = _read_bytes(path, max_bytes)
    if suffix == ".json":
        value = parse_json(data, source=str(path), max_depth=max_depth)
        if not isinstance(value, dict):
            raise InputError(str(path), f"expected a JSON object at the top, got {type(value).__name__}")
    else:
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as u:
            raise InputError(str(path), f"not UTF-8 text ({u.reason} at byte {u.start + 1})") from None
        if _toml_too_deep(text, max_depth):
            raise InputError(str(path), f"a key nested deeper than {max_depth} levels")
        try:
            value = tomllib.loads(text)
        except RecursionError:
            raise InputError(str(path), f"nested deeper than {max_depth} levels") from None
        except ValueError as e:  # TOMLDecodeError, and an integer of more digits than Python converts
            raise InputError(str(path), f"not valid TOML: {_short(str(e), 200)}") from None
        if _too_deep(value, max_depth + 1):  # the top table is one level TOML does not write
            raise InputError(str(path), f"nested deeper than {max_depth} levels")
    where = _non_finite(value)
    if where is not None:
        raise InputError(str(path), f"{where}: expected a finite number, got NaN or infinity")
    return value


TYPE_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list",
              dict: "an object"}


def _is(value, kind: type) -> bool:
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, kind)


def check_fields(obj: Mapping, required: Mapping[str, type], *, source: str,
                 optional: Mapping[str, type] | None = None) -> None:
    """:class:`InputError` naming ``source`` when a key of ``required`` is missing, or a key of
    ``required`` or ``optional`` has another type (``float`` accepts integers; ``bool`` is never an
    integer; ``str`` must be non-empty)."""
    for key, kind in {**required, **(optional or {})}.items():
        if key not in obj:
            if key in required:
                raise InputError(source, f"missing key {key!r} ({TYPE_NAMES.get(kind, kind.__name__)})")
            continue
        v = obj[key]
        if not _is(v, kind) or (kind is str and not v):
            got = repr(v) if isinstance(v, (int, float, bool, type(None))) else type(v).__name__
            if isinstance(v, str):
                got = repr(_short(v))
            wanted = "a non-empty string" if kind is str else TYPE_NAMES.get(kind, kind.__name__)
            raise InputError(source, f"key {key!r}: expected {wanted}, got {got}")


def read_card(path: Path, *, required: Mapping[str, type] | None = None, optional: Mapping[str, type] | None = None,
              max_bytes: int = MAX_FILE_BYTES, max_depth: int = MAX_DEPTH) -> dict:
    """A JSON card file (one object, such as a zoo entry) as a dict, its ``required`` keys present
    and of their types (:func:`check_fields`); :class:`InputError` naming the file otherwise."""
    path = Path(path)
    value = parse_json(_read_bytes(path, max_bytes), source=str(path), max_depth=max_depth)
    if not isinstance(value, dict):
        raise InputError(str(path), f"expected a JSON object at the top, got {type(value).__name__}")
    check_fields(value, required or {}, optional=optional, source=str(path))
    return value
