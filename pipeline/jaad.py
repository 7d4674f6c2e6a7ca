"""JAAD parser: the five annotation kinds and the split lists -> TrackSegment.

Layout and formats: ``docs/DATASETS.md`` (JAAD). Pure functions of files;
vocabularies and column order come from ``data_manifest/jaad.json``.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from data_manifest import UNKNOWN_CODE, Manifest, UnknownLabel, load

from .record import AnnotationError, TrackRows, TrackSegment, cut_segments
from .xmlio import attr_int, cvat_boxes, read_xml

NAME = "jaad"
DEFAULT_ROOT = "data/JAAD"
HOW_TO_GET = (
    "JAAD annotations: https://github.com/ykotseruba/JAAD (unpack so that DIR/annotations/video_0001.xml exists); "
    "videos: the JAAD_clips archive from the same page, unpacked into DIR/JAAD_clips/."
)
ANNOTATION_DIRS = {
    "annotations": "{clip}.xml",
    "annotations_attributes": "{clip}_attributes.xml",
    "annotations_traffic": "{clip}_traffic.xml",
    "annotations_vehicle": "{clip}_vehicle.xml",
    "annotations_appearance": "{clip}_appearance.xml",
}
BEHAVIOURAL_LABEL = "pedestrian"
BYSTANDER_LABEL = "ped"
FLOAT32_MAX = float(np.finfo(np.float32).max)
image_file = None  # JAAD ships videos, not image folders (see pipeline.datasets.DatasetParser)


def list_clips(root: Path) -> list[str]:
    """Clip names that have a main annotation file, sorted."""
    return sorted(p.stem for p in (Path(root) / "annotations").glob("video_*.xml"))


def annotation_files(root: Path, clip: str) -> list[Path]:
    """Every annotation file that ``parse_clip`` reads for ``clip`` (the unit's inputs)."""
    return [Path(root) / d / pat.format(clip=clip) for d, pat in ANNOTATION_DIRS.items()]


def video_path(root: Path, clip: str) -> Path:
    return Path(root) / "JAAD_clips" / f"{clip}.mp4"


def _read_split_files(root: Path) -> dict[str, dict[str, str]]:
    """``split_ids/<scheme>/<split>.txt`` as scheme -> clip -> split, unchecked."""
    out: dict[str, dict[str, str]] = {}
    base = Path(root) / "split_ids"
    for scheme_dir in sorted(p for p in base.glob("*") if p.is_dir()):
        clips: dict[str, str] = {}
        for split in ("train", "val", "test"):
            f = scheme_dir / f"{split}.txt"
            if not f.exists():
                continue
            for line in f.read_text(encoding="utf-8", errors="strict").split():
                if line in clips:
                    raise AnnotationError(f, f"clip {line!r} is listed in both {clips[line]} and {split}")
                clips[line] = split
        out[scheme_dir.name] = clips
    return out


def _check_against_manifest(root: Path, lists: dict[str, dict[str, str]], manifest: Manifest) -> None:
    """Every clip in a split file of a ``lists`` scheme is in the same split in the manifest.

    The segments' splits come from the manifest's copy of the lists while the
    resume hash covers the files, so a disagreement would go unnoticed.
    """
    for scheme, clips in lists.items():
        s = manifest.split_schemes.get(scheme)
        if s is None or s.kind != "lists":
            continue
        for clip, split in clips.items():
            expected = manifest.split_of(clip, scheme)
            if expected != split:
                f = Path(root) / "split_ids" / scheme / f"{split}.txt"
                raise AnnotationError(
                    f, f"clip {clip!r} is in {split!r} here but in {expected!r} in data_manifest/jaad.json"
                )


def read_split_lists(root: Path) -> dict[str, dict[str, str]]:
    """``split_ids/<scheme>/<split>.txt`` as scheme -> clip -> split, checked against
    ``data_manifest/jaad.json`` (:func:`check_split_lists`): a clip listed in another
    split than the manifest's is an :class:`AnnotationError` naming the split file."""
    lists = _read_split_files(root)
    _check_against_manifest(root, lists, load(NAME))
    return lists


def check_split_lists(root: Path, manifest: Manifest) -> None:
    """The dataset's own split files must agree with ``manifest``'s copy (one source of truth)."""
    _check_against_manifest(root, _read_split_files(root), manifest)


def _encode(path, col, value, where):
    try:
        return col.encode(value)
    except UnknownLabel as e:
        raise AnnotationError(path, f"{where}: {e}") from None


def _frame_table(path: Path, root_elem, columns, manifest_cols, where_kind: str) -> dict[int, list[float]]:
    """Per-frame ``<frame id=... col=...>`` rows as frame -> codes (traffic, vehicle files)."""
    table: dict[int, list[float]] = {}
    for fr in root_elem.iter("frame"):
        f = attr_int(path, fr, "id", f"{where_kind} frame")
        table[f] = [_encode(path, c, fr.get(a), f"frame {f}") for a, c in zip(columns, manifest_cols)]
    return table


def _parse_scene(root: Path, clip: str, manifest: Manifest):
    path = Path(root) / "annotations_traffic" / f"{clip}_traffic.xml"
    el = read_xml(path)
    cols = manifest.group("scene")
    per_frame = [c for c in cols if c.name != "road_type"]
    table = _frame_table(path, el, [c.name for c in per_frame], per_frame, "traffic")
    rt = el.find("road_type")
    road = _encode(path, manifest.column("scene", "road_type"), None if rt is None else (rt.text or "").strip(), "road_type")
    return {f: v + [road] for f, v in table.items()}, len(cols)


def _parse_ego(root: Path, clip: str, manifest: Manifest):
    path = Path(root) / "annotations_vehicle" / f"{clip}_vehicle.xml"
    el = read_xml(path)
    col = manifest.column("ego", "vehicle_action")
    return _frame_table(path, el, ["action"], [col], "vehicle"), 1


def _parse_attributes(root: Path, clip: str, manifest: Manifest, video_attrs: dict[str, str]):
    path = Path(root) / "annotations_attributes" / f"{clip}_attributes.xml"
    el = read_xml(path)
    cols = manifest.group("attributes")
    intention_values = manifest.crossing["intention_values"]
    out: dict[str, tuple[np.ndarray, float]] = {}
    for ped in el.iter("pedestrian"):
        pid = ped.get("id")
        if not pid:
            raise AnnotationError(path, "a <pedestrian> has no id")
        raw = {**video_attrs, **ped.attrib}
        vec = []
        for c in cols:
            value = raw.get(c.name)
            if value is None:
                raise AnnotationError(path, f"pedestrian {pid!r}: missing attribute {c.name!r}")
            try:
                code = c.encode(value)
            except (UnknownLabel, ValueError) as e:
                raise AnnotationError(path, f"pedestrian {pid!r}: {e}") from None
            if abs(code) > FLOAT32_MAX:  # inf, or a number the float32 shard would turn into inf
                raise AnnotationError(path, f"pedestrian {pid!r}: {c.name}={value!r} is too large")
            vec.append(code)
        label = ped.get(manifest.crossing["intention_attribute"])
        if label not in intention_values:
            raise AnnotationError(path, f"pedestrian {pid!r}: crossing={label!r}, expected one of {list(intention_values)}")
        intention = intention_values[label]
        point = attr_int(path, ped, "crossing_point", f"pedestrian {pid!r}") if ped.get("crossing_point") else -1
        out[pid] = (np.asarray(vec, np.float32), math.nan if intention is None else float(intention), point)
    return out


def _parse_appearance(root: Path, clip: str, manifest: Manifest) -> dict[str, dict[int, list[float]]]:
    path = Path(root) / "annotations_appearance" / f"{clip}_appearance.xml"
    el = read_xml(path)
    cols = manifest.group("appearance")
    out: dict[str, dict[int, list[float]]] = {}
    for tr in el.iter("track"):
        pid = tr.get("id")
        rows = out.setdefault(pid, {})
        for box in tr.iter("box"):
            f = attr_int(path, box, "frame", f"track {pid!r} appearance box")
            rows[f] = [_encode(path, c, box.get(c.name), f"track {pid!r} frame {f}") for c in cols]
    return out


class _ClipMeta(NamedTuple):
    """The main file's ``meta/task``: ``n_frames``, ``size`` (width, height) and the video attributes."""

    n_frames: int
    size: tuple[int, int]
    video_attrs: dict[str, str]


def _clip_meta(path: Path, el) -> _ClipMeta:
    task = el.find("meta/task")
    if task is None:
        raise AnnotationError(path, "no meta/task element (not a CVAT dump?)")
    try:
        n_frames = int(task.findtext("size"))
        size = (int(task.findtext("original_size/width")), int(task.findtext("original_size/height")))
    except (TypeError, ValueError):
        raise AnnotationError(path, "meta/task/size or original_size is missing or not an integer") from None
    video_attrs = {k: (task.findtext(f"video_attributes/{k}") or "").strip() for k in ("time_of_day", "weather", "location")}
    return _ClipMeta(n_frames, size, video_attrs)


def _behaviour_row(path: Path, attrs: dict[str, str], where: str, manifest: Manifest) -> tuple[list[float], int]:
    """A behavioural pedestrian box's behaviour codes and crossing state (1 crossing, 0 not)."""
    behaviour_cols = manifest.group("behaviour")
    lacking = [c.name for c in behaviour_cols if c.name not in attrs]
    if lacking:  # only bystanders have unknown behaviour; every real pedestrian box has all five
        raise AnnotationError(path, f"{where}: missing attribute(s) {lacking}")
    codes = [_encode(path, c, attrs[c.name], where) for c in behaviour_cols]
    cross_col, cross_vocab = manifest.crossing["column"], manifest.crossing["vocab"]
    cross = attrs.get(cross_col)
    if cross not in cross_vocab:
        raise AnnotationError(path, f"{where}: unknown value {cross!r} for {cross_col!r} (allowed: {', '.join(cross_vocab)})")
    return codes, 1 if cross == manifest.crossing["positive"] else 0


def _track_rows(path: Path, track, label: str, n_frames: int, manifest: Manifest) -> TrackRows | None:
    """One pedestrian ``<track>``'s rows; bystanders get unknown behaviour codes and crossing -1.
    None when the track has no box inside the clip."""
    n_behaviour = len(manifest.group("behaviour"))
    rows = None
    for pid, f, attrs, xyxy, where, _ in cvat_boxes(path, track, n_frames):
        if rows is None:
            rows = TrackRows(ped_id=pid, label=label)
        rows.frames.append(f)
        rows.boxes.append(xyxy)
        rows.occlusion.append(_encode(path, manifest.occlusion, attrs.get("occlusion", "none"), where))
        if label == BEHAVIOURAL_LABEL:
            codes, crossing = _behaviour_row(path, attrs, where, manifest)
        else:
            codes, crossing = [UNKNOWN_CODE] * n_behaviour, -1
        rows.behaviour.append(codes)
        rows.crossing.append(crossing)
    return rows


def _pedestrian_tracks(path: Path, el, n_frames: int, manifest: Manifest, all_pedestrians: bool) -> list[TrackRows]:
    """The rows of every pedestrian track of the main file that has a box, in file order."""
    labels = {BEHAVIOURAL_LABEL, BYSTANDER_LABEL} if all_pedestrians else {BEHAVIOURAL_LABEL}
    tracks: list[TrackRows] = []
    for tr in el.iter("track"):
        label = tr.get("label")
        if label not in labels:
            continue
        rows = _track_rows(path, tr, label, n_frames, manifest)
        if rows is not None and rows.frames:
            tracks.append(rows)
    return tracks


class _SideTables(NamedTuple):
    """The side files of a clip: per-frame ``scene`` and ``ego`` codes (with their widths),
    per-pedestrian ``attributes`` (codes, intention) and per-pedestrian per-frame ``appearance``."""

    scene: dict[int, list[float]]
    n_scene: int
    ego: dict[int, list[float]]
    n_ego: int
    attributes: dict[str, tuple[np.ndarray, float]]
    appearance: dict[str, dict[int, list[float]]]


def _side_tables(root: Path, clip: str, manifest: Manifest, video_attrs: dict[str, str]) -> _SideTables:
    scene, n_scene = _parse_scene(root, clip, manifest)
    ego, n_ego = _parse_ego(root, clip, manifest)
    attributes = _parse_attributes(root, clip, manifest, video_attrs)
    appearance = _parse_appearance(root, clip, manifest)
    return _SideTables(scene, n_scene, ego, n_ego, attributes, appearance)


def _per_frame_groups(rows: TrackRows, side: _SideTables, manifest: Manifest) -> dict[str, np.ndarray]:
    """The track's per-frame groups, (T, C) each, unknown codes where a side file lacks its frame."""
    n_beh, n_app = len(manifest.group("behaviour")), len(manifest.group("appearance"))
    app = side.appearance.get(rows.ped_id, {})
    unknown_scene, unknown_ego, unknown_app = ([UNKNOWN_CODE] * n for n in (side.n_scene, side.n_ego, n_app))
    return {
        "behaviour": np.asarray(rows.behaviour, np.float32).reshape(-1, n_beh),
        "scene": np.asarray([side.scene.get(f, unknown_scene) for f in rows.frames], np.float32).reshape(-1, side.n_scene),
        "ego": np.asarray([side.ego.get(f, unknown_ego) for f in rows.frames], np.float32).reshape(-1, side.n_ego),
        "appearance": np.asarray([app.get(f, unknown_app) for f in rows.frames], np.float32).reshape(-1, n_app),
    }


def _static_attributes(attr_path: Path, rows: TrackRows, side: _SideTables, manifest: Manifest) -> tuple[np.ndarray, float]:
    """A track's attribute codes (C_a,), intention and crossing point; a behavioural pedestrian must
    have them, a bystander gets unknown codes, NaN and -1."""
    if rows.label == BEHAVIOURAL_LABEL and rows.ped_id not in side.attributes:
        raise AnnotationError(attr_path, f"no attributes for behavioural pedestrian {rows.ped_id!r}")
    unknown = np.array([c.encode(None) for c in manifest.group("attributes")], np.float32)
    return side.attributes.get(rows.ped_id, (unknown, math.nan, -1))


def parse_clip(root: Path, clip: str, manifest: Manifest, *, all_pedestrians: bool = False) -> list[TrackSegment]:
    """All track segments of one clip.

    Behavioural pedestrians (label ``pedestrian``) by default; with
    ``all_pedestrians`` the bystanders (``ped``) too, with unknown codes for the
    behaviour, attributes and crossing labels they lack. Groups (``people``)
    are never pedestrians. The main file is checked before the side files are read.
    """
    root = Path(root)
    path = root / "annotations" / f"{clip}.xml"
    el = read_xml(path)
    meta = _clip_meta(path, el)
    tracks = _pedestrian_tracks(path, el, meta.n_frames, manifest, all_pedestrians)
    side = _side_tables(root, clip, manifest, meta.video_attrs)
    attr_path = root / "annotations_attributes" / f"{clip}_attributes.xml"
    splits = {s: manifest.split_of(clip, s) for s in manifest.split_schemes}
    segments: list[TrackSegment] = []
    for rows in tracks:
        vec, intention, crossing_point = _static_attributes(attr_path, rows, side, manifest)
        per_frame = _per_frame_groups(rows, side, manifest)
        try:
            segments += cut_segments(
                dataset=NAME, clip=clip, rows=rows, behavioural=rows.label == BEHAVIOURAL_LABEL,
                fps=manifest.fps, image_size=meta.size, per_frame=per_frame, attributes=vec,
                intention=intention, splits=splits, crossing_point=crossing_point,
            )
        except ValueError as e:
            raise AnnotationError(path, str(e)) from None
    return segments
