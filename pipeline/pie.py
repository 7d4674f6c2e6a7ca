"""PIE parser: spatial (``_annt.xml``), attributes and OBD files -> TrackSegment.

Layout and formats: ``docs/DATASETS.md`` (PIE). Clips are named
``set01/video_0001``. Vocabularies, column order and the rules that turn the
scene objects (traffic lights, signs, crosswalks, transit stations, vehicles)
into per-frame scene columns come from ``data_manifest/pie.json``
(``facts.scene_rules``). PIE has no appearance annotations, so that group has
zero columns. Pure functions of files.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from data_manifest import Manifest, UnknownLabel

from .record import AnnotationError, TrackRows, TrackSegment, cut_segments
from .xmlio import attr_float, attr_int, box_attributes, cvat_boxes, read_xml

NAME = "pie"
DEFAULT_ROOT = "data/PIE"
HOW_TO_GET = (
    "PIE annotations: https://github.com/aras62/PIE (unzip annotations.zip, annotations_attributes.zip and "
    "annotations_vehicle.zip so that DIR/annotations/set01/video_0001_annt.xml exists); videos: PIE_clips/set01/..."
)
ANNOTATION_DIRS = {
    "annotations": "{clip}_annt.xml",
    "annotations_attributes": "{clip}_attributes.xml",
    "annotations_vehicle": "{clip}_obd.xml",
}
PEDESTRIAN_LABEL = "pedestrian"
FLOAT32_MAX = float(np.finfo(np.float32).max)
image_file = None  # PIE ships videos, not image folders (see pipeline.datasets.DatasetParser)


class PedAttributes(NamedTuple):
    """One pedestrian's static attributes: ``values`` (C_a,) float32 codes and ``intention`` in [0, 1]."""

    values: np.ndarray
    intention: float


def list_clips(root: Path) -> list[str]:
    """``setXX/video_XXXX`` names that have a spatial annotation file, sorted."""
    base = Path(root) / "annotations"
    return sorted(f"{p.parent.name}/{p.name[: -len('_annt.xml')]}" for p in base.glob("set*/video_*_annt.xml"))


def annotation_files(root: Path, clip: str) -> list[Path]:
    """Every annotation file that ``parse_clip`` reads for ``clip`` (the unit's inputs)."""
    return [Path(root) / d / pat.format(clip=clip) for d, pat in ANNOTATION_DIRS.items()]


def video_path(root: Path, clip: str) -> Path:
    return Path(root) / "PIE_clips" / f"{clip}.mp4"


def read_split_lists(root: Path) -> dict[str, dict[str, str]]:
    """PIE ships no split files: its splits are by set, in ``data_manifest/pie.json``."""
    return {}


def _encode(path, col, value, where):
    try:
        return col.encode(value)
    except UnknownLabel as e:
        raise AnnotationError(path, f"{where}: {e}") from None
    except ValueError:
        raise AnnotationError(path, f"{where}: {col.name}={value!r} is not a number") from None


def _check_float32(path, value: float, where: str) -> float:
    """``value`` unless it is infinite or would overflow the float32 shard arrays (NaN = unknown passes)."""
    if abs(value) > FLOAT32_MAX:
        raise AnnotationError(path, f"{where}: {value} is too large (float32 holds at most {FLOAT32_MAX:.3g})")
    return value


def parse_attributes_file(path: Path, manifest: Manifest) -> dict[str, PedAttributes]:
    """One ``_attributes.xml`` file as pedestrian id -> :class:`PedAttributes`.

    The columns are the manifest's ``attributes`` group; ``intention_prob`` is
    the track intention and must be a number in [0, 1].
    """
    path = Path(path)
    el = read_xml(path)
    cols = manifest.group("attributes")
    key = manifest.crossing["intention_attribute"]
    out: dict[str, PedAttributes] = {}
    for ped in el.iter("pedestrian"):
        pid = ped.get("id")
        if not pid:
            raise AnnotationError(path, "a <pedestrian> has no id")
        if pid in out:
            raise AnnotationError(path, f"pedestrian {pid!r} is listed twice")
        where = f"pedestrian {pid!r}"
        vec = []
        for c in cols:
            value = ped.get(c.name)
            if value is None:
                raise AnnotationError(path, f"{where}: missing attribute {c.name!r}")
            vec.append(_check_float32(path, _encode(path, c, value, where), f"{where}: {c.name}"))
        intention = attr_float(path, ped, key, where)
        if not 0.0 <= intention <= 1.0:
            raise AnnotationError(path, f"{where}: {key}={intention} is outside [0, 1]")
        out[pid] = PedAttributes(np.asarray(vec, np.float32), intention)
    return out


def parse_obd_file(path: Path, manifest: Manifest) -> dict[int, list[float]]:
    """One ``_obd.xml`` file as frame -> the manifest's ``ego`` columns (floats)."""
    path = Path(path)
    el = read_xml(path)
    names = manifest.column_names("ego")
    table: dict[int, list[float]] = {}
    for fr in el.iter("frame"):
        f = attr_int(path, fr, "id", "OBD frame")
        if f in table:
            raise AnnotationError(path, f"OBD frame {f} is listed twice")
        table[f] = [_check_float32(path, attr_float(path, fr, n, f"OBD frame {f}"), f"OBD frame {f}: {n}") for n in names]
    return table


class _Scene:
    """Accumulates the scene objects seen per frame, then encodes the manifest's scene columns."""

    def __init__(self, path: Path, manifest: Manifest):
        self.path = path
        rules = manifest.facts["scene_rules"]
        self.columns = manifest.group("scene")
        self.rules = rules["columns"]
        self.types = {k: tuple(v) for k, v in rules["types"].items()}
        self.states = tuple(rules["light_states"])
        self.priority = tuple(rules["light_priority"])
        missing = [c.name for c in self.columns if c.name not in self.rules]
        if missing:
            raise ValueError(f"pie.json: scene columns {missing} have no rule in facts.scene_rules")
        self.labels = {r["label"] for r in self.rules.values()}
        self.seen: dict[int, list[tuple[str, str | None, str | None]]] = {}

    def add_track(self, track) -> None:
        label = track.get("label")
        obj_type = None
        for box in track.iter("box"):
            f = attr_int(self.path, box, "frame", f"{label} box")
            attrs = box_attributes(box)
            obj_type = attrs.get("type", obj_type)
            if box.get("outside", "0") == "1":
                continue
            where = f"{label} track {attrs.get('id')!r} frame {f}"
            if label in self.types and obj_type not in self.types[label]:
                raise AnnotationError(
                    self.path, f"{where}: unknown value {obj_type!r} for 'type' (allowed: {', '.join(self.types[label])})"
                )
            state = None
            if label == "traffic_light":
                state = attrs.get("state")
                if state not in self.states:
                    raise AnnotationError(
                        self.path, f"{where}: unknown value {state!r} for 'state' (allowed: {', '.join(self.states)})"
                    )
            self.seen.setdefault(f, []).append((label, obj_type, state))

    def _value(self, col, objects) -> str | float:
        rule = self.rules[col.name]
        hits = [(t, s) for lab, t, s in objects if lab == rule["label"] and ("types" not in rule or t in rule["types"])]
        if rule["kind"] == "count":
            return float(len(hits))
        if rule["kind"] == "flag":
            return "1" if hits else "0"
        if rule["kind"] == "light":
            states = {s for _, s in hits}
            return next((s for s in self.priority if s in states), "none")
        raise ValueError(f"pie.json: scene rule {col.name!r} has unknown kind {rule['kind']!r}")

    def row(self, frame: int) -> list[float]:
        objects = self.seen.get(frame, [])
        return [c.encode(self._value(c, objects)) if c.categorical else self._value(c, objects) for c in self.columns]


def _clip_meta(path: Path, el, manifest: Manifest) -> tuple[int, tuple[int, int]]:
    task = el.find("meta/task")
    if task is None:
        raise AnnotationError(path, "no meta/task element (not a CVAT dump?)")
    try:
        n_frames = int(task.findtext("size"))
        w, h = task.findtext("original_size/width"), task.findtext("original_size/height")
        size = manifest.image_size if w is None and h is None else (int(w), int(h))
    except (TypeError, ValueError):
        raise AnnotationError(path, "meta/task/size or original_size is missing or not an integer") from None
    if n_frames < 1 or min(size) < 1:
        raise AnnotationError(path, f"meta/task: size {n_frames} frames, image {size}: need positive numbers")
    return n_frames, tuple(size)


def _pedestrian_rows(path: Path, track, manifest: Manifest, n_frames: int) -> TrackRows | None:
    cols = manifest.group("behaviour")
    cross_col, values = manifest.crossing["column"], manifest.crossing["values"]
    occl = manifest.occlusion
    rows = None
    for pid, f, attrs, xyxy, where, box in cvat_boxes(path, track, n_frames):
        if rows is None:
            rows = TrackRows(ped_id=pid, label=PEDESTRIAN_LABEL)
        occlusion = attrs.get("occlusion", "part" if box.get("occluded", "0") == "1" else "none")
        behaviour = []
        for c in cols:
            if c.name not in attrs:
                raise AnnotationError(path, f"{where}: missing attribute {c.name!r}")
            behaviour.append(_encode(path, c, attrs[c.name], where))
        cross = attrs.get(cross_col)
        if cross not in values:
            raise AnnotationError(path, f"{where}: unknown value {cross!r} for {cross_col!r} (allowed: {', '.join(values)})")
        rows.frames.append(f)
        rows.boxes.append(xyxy)
        rows.occlusion.append(_encode(path, occl, occlusion, where))
        rows.crossing.append(int(values[cross]))
        rows.behaviour.append(behaviour)
    return rows


def parse_clip(root: Path, clip: str, manifest: Manifest, *, all_pedestrians: bool = False) -> list[TrackSegment]:
    """All pedestrian track segments of one clip.

    Every PIE pedestrian has behaviour labels and attributes, so
    ``all_pedestrians`` changes nothing (it exists for the common interface).
    Per-frame groups: ``behaviour`` (T, 3), ``scene`` (T, 9) from the scene
    objects, ``ego`` (T, 12) from the OBD file (NaN where a frame has no OBD
    entry), ``appearance`` (T, 0).
    """
    root = Path(root)
    path, attr_path, obd_path = annotation_files(root, clip)
    el = read_xml(path)
    n_frames, size = _clip_meta(path, el, manifest)
    scene = _Scene(path, manifest)
    tracks: list[TrackRows] = []
    for tr in el.iter("track"):
        label = tr.get("label")
        if label == PEDESTRIAN_LABEL:
            rows = _pedestrian_rows(path, tr, manifest, n_frames)
            if rows is not None and rows.frames:
                tracks.append(rows)
        elif label in scene.labels:
            scene.add_track(tr)

    attributes = parse_attributes_file(attr_path, manifest)
    ego = parse_obd_file(obd_path, manifest)
    n_beh, n_ego = len(manifest.group("behaviour")), len(manifest.group("ego"))
    no_ego = [math.nan] * n_ego
    splits = {s: manifest.split_of(clip, s) for s in manifest.split_schemes}
    segments: list[TrackSegment] = []
    for rows in tracks:
        if rows.ped_id not in attributes:
            raise AnnotationError(attr_path, f"no attributes for pedestrian {rows.ped_id!r}")
        vec, intention = attributes[rows.ped_id]
        t = len(rows.frames)
        per_frame = {
            "behaviour": np.asarray(rows.behaviour, np.float32).reshape(t, n_beh),
            "scene": np.asarray([scene.row(f) for f in rows.frames], np.float32).reshape(t, -1),
            "ego": np.asarray([ego.get(f, no_ego) for f in rows.frames], np.float32).reshape(t, n_ego),
            "appearance": np.zeros((t, 0), np.float32),
        }
        try:
            segments += cut_segments(
                dataset=NAME, clip=clip, rows=rows, behavioural=True, fps=manifest.fps, image_size=size,
                per_frame=per_frame, attributes=vec, intention=intention, splits=splits,
            )
        except ValueError as e:
            raise AnnotationError(path, str(e)) from None
    return segments
