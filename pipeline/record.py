"""The canonical track record: one pedestrian's contiguous run of frames.

Every dataset parser (JAAD, PIE, TITAN) produces :class:`TrackSegment`; the
extract stage writes each one to its own shard (see :mod:`pipeline.schema`).
Per-frame groups are ``float32`` arrays of shape ``(T, C)`` whose columns are
the manifest's group columns in order: categorical values as vocabulary codes
(``-1`` unknown), numeric values as such (``NaN`` unknown).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from data_manifest import GROUPS

PER_FRAME_GROUPS = tuple(g for g in GROUPS if g != "attributes")


class AnnotationError(ValueError):
    """Bad annotation input; the message names the file and the reason."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = str(path), reason


@dataclass
class TrackSegment:
    """One pedestrian's contiguous frames in one clip.

    Shapes (T frames): ``frames`` (T,) int32 frame numbers, consecutive;
    ``boxes`` (T, 4) float32 ``[x1, y1, x2, y2]`` in original-image pixels;
    ``occlusion`` (T,) int8 codes of the manifest's occlusion vocabulary;
    ``crossing`` (T,) int8: 1 crossing, 0 not crossing, -1 unknown;
    ``groups[g]`` (T, C_g) float32 for the per-frame groups and
    ``attributes`` (C_a,) float32 for the static pedestrian attributes.
    ``intention`` is the track-level label in [0, 1] (JAAD's ``crossing``
    attribute, PIE's ``intention_prob``) or NaN where the dataset has none.
    ``crossing_point`` is the frame number at which the dataset's annotators
    say the crossing starts (JAAD's ``crossing_point`` attribute; the PCPA
    benchmark's event), -1 where it has none, None where a shard written before
    it was stored is read. Both are labels, never inputs.
    """

    dataset: str
    clip: str
    ped_id: str
    segment: int
    label: str
    behavioural: bool
    fps: float
    image_size: tuple[int, int]  # (width, height)
    frames: np.ndarray
    boxes: np.ndarray
    occlusion: np.ndarray
    crossing: np.ndarray
    groups: dict[str, np.ndarray]
    attributes: np.ndarray
    intention: float = math.nan
    splits: dict[str, str] = field(default_factory=dict)
    crossing_point: int | None = -1

    def __post_init__(self):
        t = len(self.frames)
        expect = {"boxes": (t, 4), "occlusion": (t,), "crossing": (t,)}
        for name, shape in expect.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"{self.key}: {name} has shape {got}, expected {shape}")
        for g in PER_FRAME_GROUPS:
            arr = self.groups.get(g)
            if arr is None or arr.ndim != 2 or arr.shape[0] != t:
                got = None if arr is None else arr.shape
                raise ValueError(f"{self.key}: group {g!r} has shape {got}, expected ({t}, C)")
        if t and np.any(np.diff(self.frames) != 1):
            raise ValueError(f"{self.key}: frame numbers are not contiguous")

    @property
    def key(self) -> str:
        return f"{self.dataset}/{self.clip}/{self.ped_id}#{self.segment}"

    def __len__(self) -> int:
        return len(self.frames)


@dataclass
class TrackRows:
    """A parser's per-track accumulator before cutting into segments: one row per annotated frame."""

    ped_id: str
    label: str
    frames: list[int] = field(default_factory=list)
    boxes: list[list[float]] = field(default_factory=list)
    occlusion: list[float] = field(default_factory=list)
    crossing: list[int] = field(default_factory=list)
    behaviour: list[list[float]] = field(default_factory=list)


def contiguous_runs(frames: np.ndarray) -> list[slice]:
    """Slices of ``frames`` (sorted) where consecutive numbers differ by 1."""
    if len(frames) == 0:
        return []
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    edges = [0, *breaks.tolist(), len(frames)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def cut_segments(
    *,
    dataset: str,
    clip: str,
    rows: TrackRows,
    behavioural: bool,
    fps: float,
    image_size: tuple[int, int],
    per_frame: dict[str, np.ndarray],
    attributes: np.ndarray,
    intention: float,
    splits: dict[str, str],
    crossing_point: int = -1,
) -> list[TrackSegment]:
    """Sort a track's rows by frame and cut it where frame numbers jump.

    ``per_frame`` holds each per-frame group as (T, C) aligned with ``rows``.
    """
    lengths = {"frames": len(rows.frames), "boxes": len(rows.boxes), "occlusion": len(rows.occlusion),
               "crossing": len(rows.crossing), **{g: len(a) for g, a in per_frame.items()}}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"track {rows.ped_id!r}: per-frame rows differ in length: {lengths}")
    frames = np.asarray(rows.frames, dtype=np.int32)
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    dup = frames[1:][np.diff(frames) == 0]
    if len(dup):
        raise ValueError(f"track {rows.ped_id!r} has frame {int(dup[0])} more than once")
    boxes = np.asarray(rows.boxes, dtype=np.float32).reshape(-1, 4)[order]
    occl = np.asarray(rows.occlusion, dtype=np.int8)[order]
    cross = np.asarray(rows.crossing, dtype=np.int8)[order]
    groups = {g: np.asarray(a, dtype=np.float32)[order] for g, a in per_frame.items()}
    out = []
    for i, sl in enumerate(contiguous_runs(frames)):
        out.append(
            TrackSegment(
                dataset=dataset,
                clip=clip,
                ped_id=rows.ped_id,
                segment=i,
                label=rows.label,
                behavioural=behavioural,
                fps=fps,
                image_size=image_size,
                frames=frames[sl],
                boxes=boxes[sl],
                occlusion=occl[sl],
                crossing=cross[sl],
                groups={g: a[sl] for g, a in groups.items()},
                attributes=np.asarray(attributes, dtype=np.float32),
                intention=float(intention),
                splits=dict(splits),
                crossing_point=int(crossing_point),
            )
        )
    return out
