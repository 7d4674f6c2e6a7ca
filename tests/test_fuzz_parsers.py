"""Mutated real-format input: every parser either parses it or raises AnnotationError naming the file.

Mutations of the fixture clips (JAAD's five XML kinds, PIE's three, TITAN's CSV):
truncation, wrong-typed or huge values, dropped attributes and elements,
negative and inverted boxes, duplicated lines (duplicate frames), deleted
lines and non-UTF-8 bytes. A parse that succeeds must give sane segments.
"""
import os
import re
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import data_manifest
from jaad_fixture import write_jaad_clip
from pipeline import jaad, pie, titan
from pipeline.record import AnnotationError, TrackSegment
from test_pie import write_pie_clip
from test_titan import write_titan_clip

# PTINET_FUZZ_EXAMPLES=5000 for a longer campaign; the default keeps the file under ~10 s.
FUZZ = settings(max_examples=int(os.environ.get("PTINET_FUZZ_EXAMPLES", "60")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow])
VALUES = st.sampled_from(
    ["", "abc", "-1", "-50.5", "0", "1e308", "1e400", "1e39", "-1e39", "nan", "inf", "99999999999", "2147483648",
     "0x10", "1_000", "\u0661\u0662", "\u00e9t\u00e9", "None", "crossing", "walking", "__undefined__", "1.5"]
) | st.text(max_size=6)
ATTR = re.compile(rb'(\w+)="([^"]*)"')
TEXT = re.compile(rb">([^<]+)<")
ELEMENT = re.compile(rb"<attribute name=\"\w+\">[^<]*</attribute>")


def _pick(data, matches):
    return matches[data.draw(st.integers(0, len(matches) - 1))] if matches else None


def mutate_xml(data, raw: bytes) -> bytes:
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
        box = _pick(data, [i for i, line in enumerate(lines) if b'xtl="' in line])
        if box is None:
            return raw
        xtl, xbr = (re.search(rb'%s="([^"]*)"' % k, lines[box]).group(1) for k in (b"xtl", b"xbr"))
        lines[box] = lines[box].replace(b'xtl="%s"' % xtl, b'xtl="T"').replace(b'xbr="%s"' % xbr, b'xbr="%s"' % xtl)
        lines[box] = lines[box].replace(b'xtl="T"', b'xtl="%s"' % xbr)
        return b"\n".join(lines)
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


def check_outcome(parse, files: list[Path]) -> None:
    try:
        segments = parse()
    except AnnotationError as e:
        assert e.path in {str(p) for p in files}, f"error names {e.path}, not one of the clip's files"
        assert str(e).startswith(e.path) and e.reason
        return
    for s in segments:
        assert isinstance(s, TrackSegment)
        assert np.isfinite(s.boxes).all() and (s.boxes[:, 2] > s.boxes[:, 0]).all() and (s.boxes[:, 3] > s.boxes[:, 1]).all()
        assert set(np.unique(s.crossing)) <= {-1, 0, 1}
        for arr in (*s.groups.values(), s.attributes):
            assert not np.isinf(arr).any(), f"{s.key}: an infinite value was parsed"


def _mutate_one(data, files: list[Path], mutate) -> None:
    for _ in range(data.draw(st.integers(1, 3))):
        target = data.draw(st.sampled_from(files))
        target.write_bytes(mutate(data, target.read_bytes()))


@FUZZ
@given(st.data())
def test_fuzz_jaad(data):
    m = data_manifest.load("jaad")
    with tempfile.TemporaryDirectory() as d:
        files = list(write_jaad_clip(Path(d), "video_0001").values())
        _mutate_one(data, files, mutate_xml)
        check_outcome(lambda: jaad.parse_clip(Path(d), "video_0001", m, all_pedestrians=True), files)


@FUZZ
@given(st.data())
def test_fuzz_pie(data):
    m = data_manifest.load("pie")
    with tempfile.TemporaryDirectory() as d:
        files = list(write_pie_clip(Path(d)).values())
        _mutate_one(data, files, mutate_xml)
        check_outcome(lambda: pie.parse_clip(Path(d), "set01/video_0001", m), files)


@FUZZ
@given(st.data(), st.sampled_from(["simple_context", "ptinet"]))
def test_fuzz_titan(data, rule):
    m = data_manifest.load("titan")
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        write_titan_clip(root)
        files = titan.annotation_files(root, "clip_1")
        _mutate_one(data, files, mutate_csv)
        check_outcome(lambda: titan.parse_clip(root, "clip_1", m, crossing_rule=rule), files)
