"""TITAN parser: one CSV per clip and the split files -> TrackSegment.

Layout and formats: ``docs/DATASETS.md`` (TITAN). Persons only (label
``person``). Image files are numbered in steps of ``facts.frame_step`` (6) at
10 Hz; they become consecutive frame indices (number / step), so segments are
contiguous in 10 Hz frames. Behaviour columns, the Age attribute and the two
crossing rules (``simple_context``, the default, and ``ptinet``) come from
``data_manifest/titan.json``. TITAN has no scene, ego or appearance
annotations (zero columns), no occlusion (-1) and no track intention (NaN).
"""
from __future__ import annotations

import csv
import io
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data_manifest import Manifest, UnknownLabel, load

from .record import AnnotationError, TrackRows, TrackSegment, cut_segments
from .xmlio import check_box, finite_float

NAME = "titan"
DEFAULT_ROOT = "data/TITAN"
HOW_TO_GET = (
    "TITAN is available on request from its publisher (https://usa.honda-ri.com/titan); unpack so that "
    "DIR/dataset/titan_0_4/clip_1.csv and DIR/dataset/images_anonymized/clip_1/images/ exist."
)
MAX_CSV_BYTES = 64 * 1024 * 1024  # a real clip's CSV is well under 1 MB
CLIP_RE = re.compile(r"clip_(\d+)")
FRAME_RE = re.compile(r"(\d+)\.(?:png|jpg)")


def _clip_number(clip: str) -> int:
    m = CLIP_RE.fullmatch(clip)
    if m is None:
        raise ValueError(f"TITAN clip names look like 'clip_12', got {clip!r}")
    return int(m.group(1))


def list_clips(root: Path) -> list[str]:
    """Clip names (``clip_N``) that have a CSV, sorted by N."""
    names = [p.stem for p in (Path(root) / "dataset" / "titan_0_4").glob("clip_*.csv") if CLIP_RE.fullmatch(p.stem)]
    return sorted(names, key=_clip_number)


def _split_files(root: Path, manifest: Manifest) -> dict[str, dict[str, Path]]:
    return {
        name: {split: Path(root) / rel for split, rel in s.files.items()}
        for name, s in manifest.split_schemes.items()
        if s.kind == "files"
    }


def annotation_files(root: Path, clip: str) -> list[Path]:
    """The clip's CSV and the split files (they decide ``TrackSegment.splits``)."""
    splits = [p for files in _split_files(root, load(NAME)).values() for p in files.values()]
    return [Path(root) / "dataset" / "titan_0_4" / f"{clip}.csv", *splits]


def video_path(root: Path, clip: str) -> Path:
    """The clip's image folder (TITAN ships frames, not videos)."""
    return Path(root) / "dataset" / "images_anonymized" / clip / "images"


def image_file(root: Path, clip: str, frame: int, manifest: Manifest) -> Path:
    """The image of 10 Hz frame index ``frame`` (the inverse of the parser's number / step)."""
    return video_path(root, clip) / f"{frame * int(manifest.facts['frame_step']):06d}.png"


def read_split_lists(root: Path) -> dict[str, dict[str, str]]:
    """The split files of each ``files`` scheme as scheme -> clip -> split (missing files list nothing)."""
    out: dict[str, dict[str, str]] = {}
    for scheme, files in _split_files(root, load(NAME)).items():
        clips: dict[str, str] = {}
        for split, f in files.items():
            if not f.exists():
                continue
            try:
                text = f.read_text(encoding="utf-8")
            except UnicodeDecodeError as e:
                raise AnnotationError(f, f"not UTF-8 text: {e.reason} at byte {e.start}") from None
            for n, line in enumerate(text.splitlines(), 1):
                name = line.strip()
                if not name:
                    continue
                if not CLIP_RE.fullmatch(name):
                    raise AnnotationError(f, f"line {n}: {name!r} is not a clip name like 'clip_12'")
                if name in clips:
                    raise AnnotationError(f, f"clip {name!r} is listed in both {clips[name]} and {split}")
                clips[name] = split
        out[scheme] = clips
    return out


def read_csv(path: Path, *, max_bytes: int = MAX_CSV_BYTES) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one clip CSV, or an :class:`AnnotationError`."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise AnnotationError(path, f"file is {size} bytes, above the {max_bytes}-byte limit for annotation CSV")
        data = path.read_bytes()
    except FileNotFoundError:
        raise AnnotationError(path, "missing annotation file") from None
    except OSError as e:
        raise AnnotationError(path, f"cannot read: {e.strerror}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise AnnotationError(path, f"not UTF-8 text: {e.reason} at byte {e.start}") from None
    try:
        table = list(csv.reader(io.StringIO(text, newline=""), strict=True))
    except csv.Error as e:
        raise AnnotationError(path, f"malformed CSV: {e}") from None
    if not table:
        raise AnnotationError(path, "empty file (no header)")
    return [h.strip() for h in table[0]], table[1:]


def _column_index(path: Path, header: list[str], manifest: Manifest) -> dict[str, int]:
    aliases = manifest.facts.get("header_aliases", {})
    names = [aliases.get(h, h) for h in header]
    dup = [h for h, k in Counter(names).items() if k > 1]
    if dup:
        raise AnnotationError(path, f"header has column {dup[0]!r} more than once")
    wanted = dict(manifest.facts["csv_columns"])
    for rule in manifest.crossing["rules"].values():
        wanted[rule["column"]] = rule["column"]
    for column in manifest.crossing.get("vocab", {}):
        wanted[column] = column
    missing = [c for c in wanted.values() if c not in names]
    if missing:
        raise AnnotationError(path, f"header lacks column(s) {missing}; got {header}")
    return {key: names.index(c) for key, c in wanted.items()}


def _frame_index(path: Path, raw: str, step: int, where: str) -> int:
    m = FRAME_RE.fullmatch(raw.strip())
    if m is None:
        raise AnnotationError(path, f"{where}: frame name {raw!r} is not like '000006.png'")
    number = int(m.group(1))
    if number % step:
        raise AnnotationError(path, f"{where}: frame number {number} is not a multiple of the frame step {step}")
    if number // step >= 2**31:
        raise AnnotationError(path, f"{where}: frame number {number} is out of range")
    return number // step


def _vocab_checker(manifest: Manifest):
    """column name in the CSV -> (vocabulary, aliases) for every column a crossing rule reads."""
    by_csv = {manifest.facts["csv_columns"][c.name]: c for c in manifest.group("behaviour")}
    out = {}
    for column in {r["column"] for r in manifest.crossing["rules"].values()} | set(manifest.crossing.get("vocab", {})):
        if column in manifest.crossing.get("vocab", {}):
            out[column] = (tuple(manifest.crossing["vocab"][column]), {})
        elif column in by_csv:
            out[column] = (by_csv[column].vocab, by_csv[column].aliases)
        else:
            raise ValueError(f"titan.json: crossing column {column!r} has no vocabulary")
    return out


@dataclass(frozen=True)
class _Layout:
    """Where each needed value sits in a clip CSV's rows, and how it is checked."""

    index: dict[str, int]
    checks: dict[str, tuple[tuple[str, ...], dict[str, str]]]
    behaviour: tuple
    age: object
    step: int
    rule: dict


def _person(path: Path, row: list[str], lay: _Layout, where: str):
    """One person row -> (box, behaviour codes, age, crossing 0/1), or an AnnotationError naming ``where``."""
    idx = lay.index
    top, left, h, w = (finite_float(path, row[idx[k]], k, where) for k in ("top", "left", "height", "width"))
    box = [left, top, left + w, top + h]
    check_box(path, box, where)
    age = row[idx["age"]].strip()
    try:
        codes = [c.encode(row[idx[c.name]].strip()) for c in lay.behaviour]
        lay.age.encode(age)
    except UnknownLabel as e:
        raise AnnotationError(path, f"{where}: {e}") from None
    values = {}
    for column, (vocab, aliases) in lay.checks.items():
        raw = row[idx[column]].strip()
        values[column] = aliases.get(raw, raw)
        if values[column] not in vocab:
            raise AnnotationError(path, f"{where}: unknown value {values[column]!r} for {column!r} (allowed: {', '.join(vocab)})")
    crossing = 1 if values[lay.rule["column"]] in lay.rule["positive"] else 0
    return box, codes, age, crossing


def _rule(manifest: Manifest, crossing_rule: str | None) -> dict:
    """The crossing rule named ``crossing_rule`` (None: the manifest's default), or a ValueError."""
    rules = manifest.crossing["rules"]
    crossing_rule = crossing_rule or manifest.crossing["default_rule"]
    if crossing_rule not in rules:
        raise ValueError(f"unknown TITAN crossing_rule {crossing_rule!r}; expected one of {sorted(rules)}")
    return rules[crossing_rule]


def _layout(path: Path, header: list[str], manifest: Manifest, rule: dict) -> _Layout:
    return _Layout(
        index=_column_index(path, header, manifest), checks=_vocab_checker(manifest),
        behaviour=manifest.group("behaviour"), age=manifest.column("attributes", "age"),
        step=int(manifest.facts["frame_step"]), rule=rule,
    )


def _person_tracks(path: Path, header: list[str], table: list[list[str]], lay: _Layout,
                   person: str) -> tuple[dict[str, TrackRows], dict[str, Counter]]:
    """The person rows of a clip CSV as track id -> rows (in first-seen order) and track id -> Age counts.

    Row numbers in errors count the header as row 1. Blank lines are skipped,
    rows of other labels are not checked beyond their field count.
    """
    tracks: dict[str, TrackRows] = {}
    ages: dict[str, Counter] = {}
    seen: dict[tuple[str, int], int] = {}
    for n, row in enumerate(table, 2):
        if not row:
            continue
        if len(row) != len(header):
            raise AnnotationError(path, f"row {n} has {len(row)} fields, expected {len(header)}")
        if row[lay.index["label"]].strip() != person:
            continue
        tid, fname = row[lay.index["track"]].strip(), row[lay.index["frame"]].strip()
        where = f"row {n} track {tid!r} frame {fname!r}"
        if not tid:
            raise AnnotationError(path, f"row {n}: empty obj_track_id")
        f = _frame_index(path, fname, lay.step, where)
        if (tid, f) in seen:
            raise AnnotationError(path, f"{where}: track {tid!r} has this frame already in row {seen[tid, f]}")
        seen[tid, f] = n
        box, codes, age, crossing = _person(path, row, lay, where)
        rows = tracks.setdefault(tid, TrackRows(ped_id=tid, label=person))
        ages.setdefault(tid, Counter())[age] += 1
        rows.frames.append(f)
        rows.boxes.append(box)
        rows.occlusion.append(-1)
        rows.crossing.append(crossing)
        rows.behaviour.append(codes)
    return tracks, ages


def _per_frame_groups(rows: TrackRows, lay: _Layout) -> dict[str, np.ndarray]:
    """``behaviour`` (T, 4) codes; TITAN has no scene, ego or appearance annotations, so (T, 0)."""
    t = len(rows.frames)
    return {
        "behaviour": np.asarray(rows.behaviour, np.float32).reshape(t, len(lay.behaviour)),
        **{g: np.zeros((t, 0), np.float32) for g in ("scene", "ego", "appearance")},
    }


def parse_clip(
    root: Path, clip: str, manifest: Manifest, *, all_pedestrians: bool = False, crossing_rule: str | None = None
) -> list[TrackSegment]:
    """All person track segments of one clip.

    Every TITAN person has the same labels, so ``all_pedestrians`` changes
    nothing. ``crossing_rule`` picks the per-frame crossing state
    (``manifest.crossing['rules']``; default ``simple_context``). Per-frame
    groups: ``behaviour`` (T, 4); ``scene``, ``ego``, ``appearance`` (T, 0).
    ``attributes`` is (1,): the track's Age, its most frequent value over the rows.
    """
    rule = _rule(manifest, crossing_rule)
    root = Path(root)
    path = annotation_files(root, clip)[0]
    header, table = read_csv(path)
    lay = _layout(path, header, manifest, rule)
    tracks, ages = _person_tracks(path, header, table, lay, manifest.facts["person_label"])
    listed = read_split_lists(root)
    splits = {s: manifest.split_of(clip, s, listed.get(s)) for s in manifest.split_schemes}
    segments: list[TrackSegment] = []
    for tid, rows in tracks.items():
        age = ages[tid].most_common(1)[0][0]
        per_frame = _per_frame_groups(rows, lay)
        try:
            segments += cut_segments(
                dataset=NAME, clip=clip, rows=rows, behavioural=True, fps=manifest.fps,
                image_size=tuple(manifest.image_size), per_frame=per_frame,
                attributes=np.array([lay.age.encode(age)], np.float32), intention=math.nan, splits=splits,
            )
        except ValueError as e:
            raise AnnotationError(path, str(e)) from None
    return segments
