"""Mutation fuzzing of the parsers, shared by ``tests/test_fuzz_parsers.py`` and ``bench/fuzz_campaign.py``.

A :class:`FuzzCase` is one parser's fixture clip in the real format (JAAD's
five XML kinds, PIE's spatial, attributes and OBD XML, TITAN's CSV and split
files) written once under a folder. Each example restores the pristine
bytes, mutates one to three of the clip's files (truncation, wrong-typed or
huge values, dropped attributes and elements, negative and inverted boxes,
duplicated lines (duplicate frames), deleted lines, stray quotes, dropped CSV
columns, non-UTF-8 bytes) and parses the clip. The parser must either return
sane segments or raise :class:`AnnotationError` naming one of the clip's
files; anything else is an :class:`Escape` (or the exception that escaped).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
from hypothesis import strategies as st

import data_manifest
from jaad_fixture import write_jaad_clip
from pipeline import jaad, pie, titan
from pipeline.record import AnnotationError, TrackSegment
from test_pie import write_pie_clip
from test_titan import write_titan_clip

VALUES = st.sampled_from(
    ["", "abc", "-1", "-50.5", "0", "1e308", "1e400", "1e39", "-1e39", "nan", "inf", "99999999999", "2147483648",
     "0x10", "1_000", "\u0661\u0662", "\u00e9t\u00e9", "None", "crossing", "walking", "__undefined__", "1.5"]
) | st.text(max_size=6)
ATTR = re.compile(rb'(\w+)="([^"]*)"')
TEXT = re.compile(rb">([^<]+)<")
ELEMENT = re.compile(rb"<attribute name=\"\w+\">[^<]*</attribute>")
OUTCOME_PARSED = "parsed"


class Outcome(NamedTuple):
    """How a parse ended: ``kind`` is ``'parsed'`` or the error's type name, ``reason`` the error's reason."""

    kind: str
    reason: str = ""


class Escape(AssertionError):
    """A parse that neither gave sane segments nor raised an AnnotationError naming one of the clip's files."""


def _pick(data, matches):
    return matches[data.draw(st.integers(0, len(matches) - 1))] if matches else None


def _invert_box(data, lines: list[bytes]) -> list[bytes] | None:
    """Swap one box's xtl and xbr (None when the file has no box)."""
    box = _pick(data, [i for i, line in enumerate(lines) if b'xtl="' in line])
    if box is None:
        return None
    xtl, xbr = (re.search(rb'%s="([^"]*)"' % k, lines[box]).group(1) for k in (b"xtl", b"xbr"))
    lines[box] = lines[box].replace(b'xtl="%s"' % xtl, b'xtl="T"').replace(b'xbr="%s"' % xbr, b'xbr="%s"' % xtl)
    lines[box] = lines[box].replace(b'xtl="T"', b'xtl="%s"' % xbr)
    return lines


def mutate_xml(data, raw: bytes) -> bytes:
    """``raw`` (an XML file) with one mutation drawn from ``data``."""
    kind = data.draw(st.sampled_from(
        ["truncate", "value", "text", "drop_attr", "drop_element", "dup_line", "del_line", "invert", "bytes"]))
    if kind == "truncate":
        return raw[: data.draw(st.integers(0, max(len(raw) - 1, 0)))]
    if kind == "bytes":
        at = data.draw(st.integers(0, len(raw)))
        return raw[:at] + data.draw(st.binary(min_size=1, max_size=4)) + raw[at:]
    lines = raw.split(b"\n")
    if kind in ("dup_line", "del_line"):
        i = data.draw(st.integers(0, len(lines) - 1))
        lines[i:i + 1] = [lines[i]] * 2 if kind == "dup_line" else []
        return b"\n".join(lines)
    if kind == "invert":
        inverted = _invert_box(data, lines)
        return raw if inverted is None else b"\n".join(inverted)
    pattern = {"value": ATTR, "drop_attr": ATTR, "text": TEXT, "drop_element": ELEMENT}[kind]
    m = _pick(data, list(pattern.finditer(raw)))
    if m is None:
        return raw
    if kind in ("drop_attr", "drop_element"):
        return raw[: m.start()] + raw[m.end():]
    value = data.draw(VALUES).encode("utf-8")
    a, b = m.span(2 if kind == "value" else 1)
    return raw[:a] + value.replace(b'"', b"&quot;").replace(b"<", b"&lt;") + raw[b:]


def mutate_csv(data, raw: bytes) -> bytes:
    """``raw`` (a CSV or split-list file) with one mutation drawn from ``data``."""
    kind = data.draw(st.sampled_from(["truncate", "field", "dup_line", "del_line", "quote", "bytes", "drop_column"]))
    if kind == "truncate":
        return raw[: data.draw(st.integers(0, max(len(raw) - 1, 0)))]
    if kind in ("bytes", "quote"):
        at = data.draw(st.integers(0, len(raw)))
        ins = b'"' if kind == "quote" else data.draw(st.binary(min_size=1, max_size=4))
        return raw[:at] + ins + raw[at:]
    lines = raw.split(b"\n")
    i = data.draw(st.integers(0, len(lines) - 1))
    if kind in ("dup_line", "del_line"):
        lines[i:i + 1] = [lines[i]] * 2 if kind == "dup_line" else []
    else:
        fields = lines[i].split(b",")
        j = data.draw(st.integers(0, len(fields) - 1))
        if kind == "drop_column":
            del fields[j]
        else:
            fields[j] = data.draw(VALUES).replace(",", ";").replace('"', "").encode("utf-8")
        lines[i] = b",".join(fields)
    return b"\n".join(lines)


def _check_segment(s) -> None:
    if not isinstance(s, TrackSegment):
        raise Escape(f"parse_clip returned a {type(s).__name__}, not a TrackSegment")
    b = s.boxes
    if not (np.isfinite(b).all() and (b[:, 2] > b[:, 0]).all() and (b[:, 3] > b[:, 1]).all()):
        raise Escape(f"{s.key}: a non-finite, empty or inverted box was parsed")
    if not set(np.unique(s.crossing)) <= {-1, 0, 1}:
        raise Escape(f"{s.key}: crossing values {sorted(set(np.unique(s.crossing)))} outside -1, 0, 1")
    for arr in (*s.groups.values(), s.attributes):
        if np.isinf(arr).any():
            raise Escape(f"{s.key}: an infinite value was parsed")


def check_outcome(parse: Callable[[], list], files: list[Path]) -> Outcome:
    """Run ``parse``: ``'parsed'`` when it gives sane segments, the error's type name and reason when it
    raises an AnnotationError naming one of ``files``; :class:`Escape` otherwise (other exceptions propagate)."""
    try:
        segments = parse()
    except AnnotationError as e:
        if e.path not in {str(p) for p in files}:
            raise Escape(f"error names {e.path}, not one of the clip's files: {e}") from e
        if not (str(e).startswith(e.path) and e.reason):
            raise Escape(f"error message does not start with its file and give a reason: {e}") from e
        return Outcome(type(e).__name__, e.reason)
    for s in segments:
        _check_segment(s)
    return Outcome(OUTCOME_PARSED)


@dataclass
class FuzzCase:
    """One parser's fixture clip under a folder, and how to parse it.

    ``originals`` maps each of the clip's files to its pristine bytes; ``parse``
    takes the example's ``data`` (to draw options such as TITAN's crossing rule).
    """

    name: str
    files: list[Path]
    originals: dict[Path, bytes]
    mutate: Callable[[object, bytes], bytes]
    parse: Callable[[object], list]

    def restore(self) -> None:
        """Write the pristine bytes back (the parsers read nothing else of the folder)."""
        for path, raw in self.originals.items():
            path.write_bytes(raw)

    def run(self, data) -> Outcome:
        """One example: restore the files, mutate one to three of them, parse; the outcome of
        :func:`check_outcome`."""
        self.restore()
        for _ in range(data.draw(st.integers(1, 3))):
            target = data.draw(st.sampled_from(self.files))
            target.write_bytes(self.mutate(data, target.read_bytes()))
        return check_outcome(lambda: self.parse(data), self.files)


def _case(name: str, files: list[Path], mutate, parse) -> FuzzCase:
    return FuzzCase(name, files, {p: p.read_bytes() for p in files}, mutate, parse)


def jaad_case(root: Path) -> FuzzCase:
    """JAAD's five XML files of one clip, parsed with the bystanders (every code path)."""
    m = data_manifest.load("jaad")
    files = list(write_jaad_clip(root, "video_0001").values())
    return _case("jaad", files, mutate_xml, lambda data: jaad.parse_clip(root, "video_0001", m, all_pedestrians=True))


def pie_case(root: Path) -> FuzzCase:
    """PIE's spatial, attributes and OBD XML of one clip."""
    m = data_manifest.load("pie")
    files = list(write_pie_clip(root).values())
    return _case("pie", files, mutate_xml, lambda data: pie.parse_clip(root, "set01/video_0001", m))


def titan_case(root: Path) -> FuzzCase:
    """TITAN's clip CSV and its three split files, parsed under a crossing rule drawn per example."""
    m = data_manifest.load("titan")
    write_titan_clip(root)
    rules = st.sampled_from(sorted(m.crossing["rules"]))
    return _case("titan", titan.annotation_files(root, "clip_1"), mutate_csv,
                 lambda data: titan.parse_clip(root, "clip_1", m, crossing_rule=data.draw(rules)))


CASES: dict[str, Callable[[Path], FuzzCase]] = {"jaad": jaad_case, "pie": pie_case, "titan": titan_case}
