"""Windows: fixed-length (observation, future) pieces cut from track segments.

A window starts at index ``start`` of a segment; its observation is
``[start, start + obs_len)`` and its future ``[start + obs_len, start + obs_len
+ horizon)``. Starts run ``range(0, T - obs_len - horizon + 1, stride)``, so
with ``stride == obs_len`` (the ``ptinet`` protocol) observations do not
overlap, and with ``stride = 7, obs_len = 15, horizon = 45`` this is exactly
PIEPredict's ``range(0, len(track) - 60 + 1, 7)``.

With ``join_gaps`` a pedestrian's segments are cut as one track, joined in
track order (:class:`TrackInOrder`), so a window may straddle a jump in frame
numbers: the published ``pie`` loaders (SGNet's ``jaad_data_layer.py``,
BiTraP's ``datasets/JAAD.py``, over the official ``jaad_data.py``) take a
track's boxes in order that way.

With ``min_horizon`` below ``horizon`` (multi-horizon training) windows run on
while ``min_horizon`` future frames remain; the missing end of such a future is
NaN in ``future_boxes`` and -1 (unknown) in ``future_crossing``, which the loss
leaves out.

The annotation arrays of every window are small, so they are cut in memory
(:func:`cut_windows`) from the tracks :func:`pipeline.shard_index.read_tracks`
read, one open per shard; frames and flow stay in the shards and are read per
window by the trainer's dataset. :func:`load_windows` does both for a list of shards.
"""
from __future__ import annotations

import hashlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.record import PER_FRAME_GROUPS
from pipeline.shard_index import ShardHeader, ShardTrack, index_shards, read_tracks


@dataclass(frozen=True)
class WindowSpec:
    """How windows are cut. Lengths in frames; ``min_horizon`` 0 means ``horizon``. ``join_gaps``: a
    pedestrian's segments are one track in track order (``min_track_len`` then applies to the whole track)."""

    obs_len: int = 16
    horizon: int = 45
    stride: int = 16
    min_track_len: int = 0
    drop_crossing_in_obs: bool = True
    behavioural_only: bool = True
    min_horizon: int = 0
    join_gaps: bool = False

    def __post_init__(self):
        for name in ("obs_len", "horizon", "stride"):
            if getattr(self, name) < 1:
                raise ValueError(f"WindowSpec.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.min_horizon <= self.horizon:
            raise ValueError(f"WindowSpec.min_horizon must be in [0, horizon={self.horizon}], got {self.min_horizon}")

    def starts(self, n_frames: int) -> range:
        if n_frames < self.min_track_len:
            return range(0)
        return range(0, n_frames - self.obs_len - (self.min_horizon or self.horizon) + 1, self.stride)


def horizon_frames(seconds: float, fps: float) -> int:
    """Prediction horizon in frames: 0.5/1.0/1.5 s -> 15/30/45 at 30 fps, 5/10/15 at 10 Hz."""
    n = round(seconds * fps)
    if n < 1 or abs(n - seconds * fps) > 1e-6:
        raise ValueError(f"horizon {seconds} s is not a whole number of frames at {fps} fps")
    return n


@dataclass(frozen=True)
class JoinedSegment:
    """A pedestrian's segments end to end in track order: the per-frame arrays of their
    :class:`pipeline.record.TrackSegment` concatenated (``frames`` jumps at each gap), the per-track
    fields of the first."""

    clip: str
    ped_id: str
    behavioural: bool
    intention: float
    crossing_point: int | None
    image_size: tuple[int, int]
    attributes: np.ndarray
    frames: np.ndarray
    boxes: np.ndarray
    crossing: np.ndarray
    groups: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.frames)


@dataclass(frozen=True)
class TrackInOrder:
    """One pedestrian's shards (``parts``, in segment order) read as one track, as the official
    ``jaad_data.py`` lists a track's boxes: ``segment`` is their :class:`JoinedSegment`."""

    parts: tuple[ShardTrack, ...]
    segment: JoinedSegment

    @property
    def header(self) -> ShardHeader:
        return self.parts[0].header

    @classmethod
    def of(cls, parts: list[ShardTrack]) -> "TrackInOrder":
        """The track of ``parts``, shards of one pedestrian (ValueError for two pedestrians)."""
        parts = sorted(parts, key=lambda t: t.segment.segment)
        first = parts[0].segment
        if len({(t.segment.clip, t.segment.ped_id) for t in parts}) != 1:
            raise ValueError(f"TrackInOrder: the parts are of more than one pedestrian, the first {first.key}")
        segs = [t.segment for t in parts]
        return cls(parts=tuple(parts), segment=JoinedSegment(
            clip=first.clip, ped_id=first.ped_id, behavioural=first.behavioural, intention=first.intention,
            crossing_point=first.crossing_point, image_size=first.image_size, attributes=first.attributes,
            frames=np.concatenate([s.frames for s in segs]), boxes=np.concatenate([s.boxes for s in segs]),
            crossing=np.concatenate([s.crossing for s in segs]),
            groups={g: np.concatenate([s.groups[g] for s in segs]) for g in PER_FRAME_GROUPS}))

    def locate(self, i: int) -> tuple[ShardHeader, int]:
        """The shard holding index ``i`` of the joined track, and ``i``'s index in it."""
        for t in self.parts:
            if i < t.header.n_frames:
                return t.header, i
            i -= t.header.n_frames
        raise IndexError(f"index past the end of the track {self.parts[0].segment.key}")


def in_track_order(tracks: list[ShardTrack]) -> list[TrackInOrder]:
    """``tracks`` grouped by pedestrian (clip, id), each pedestrian's shards one :class:`TrackInOrder`,
    in the order of each pedestrian's first shard."""
    by_ped: dict[tuple[str, str], list[ShardTrack]] = defaultdict(list)
    for t in tracks:
        by_ped[(t.segment.clip, t.segment.ped_id)].append(t)
    return [TrackInOrder.of(parts) for parts in by_ped.values()]


def _where(track: ShardTrack | TrackInOrder, s: int) -> tuple[ShardHeader, int]:
    """The shard a window starting at index ``s`` of ``track`` is read from, and its start there."""
    return track.locate(s) if isinstance(track, TrackInOrder) else (track.header, s)


@dataclass
class Windows:
    """Every window of a set of shards, annotation arrays stacked along axis 0 (N windows).

    ``obs_boxes`` (N, m, 4) and ``future_boxes`` (N, n, 4) in original pixels
    (NaN past a track's end, with ``spec.min_horizon``);
    ``groups[g]`` (N, m, C_g) observed per-frame features; ``attributes``
    (N, C_a); ``future_crossing`` (N, n) int8 (1/0/-1); ``obs_crossing`` (N, m);
    ``image_size`` (N, 2) (width, height); ``intention`` (N,) float (NaN = none).
    ``shard``, ``clip``, ``ped_id``, ``start``, ``first_frame`` identify each window;
    ``headers`` maps each of those shards to its :class:`pipeline.shard_index.ShardHeader`.
    """

    spec: WindowSpec
    obs_boxes: np.ndarray
    future_boxes: np.ndarray
    groups: dict[str, np.ndarray]
    attributes: np.ndarray
    obs_crossing: np.ndarray
    future_crossing: np.ndarray
    image_size: np.ndarray
    intention: np.ndarray
    shard: list[str] = field(default_factory=list)
    clip: list[str] = field(default_factory=list)
    ped_id: list[str] = field(default_factory=list)
    start: np.ndarray = None
    first_frame: np.ndarray = None
    dropped_crossing_in_obs: int = 0
    headers: dict[str, ShardHeader] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.obs_boxes)

    def index_hash(self) -> str:
        """Hash of the window index (clip, pedestrian, first frame), order-independent."""
        keys = sorted(f"{c}|{p}|{int(f)}" for c, p, f in zip(self.clip, self.ped_id, self.first_frame))
        return hashlib.sha256("\n".join(keys).encode()).hexdigest()[:16]

    def subset(self, idx) -> "Windows":
        idx = np.asarray(idx, dtype=np.int64)
        return Windows(
            spec=self.spec, obs_boxes=self.obs_boxes[idx], future_boxes=self.future_boxes[idx],
            groups={g: a[idx] for g, a in self.groups.items()}, attributes=self.attributes[idx],
            obs_crossing=self.obs_crossing[idx], future_crossing=self.future_crossing[idx],
            image_size=self.image_size[idx], intention=self.intention[idx],
            shard=[self.shard[i] for i in idx], clip=[self.clip[i] for i in idx],
            ped_id=[self.ped_id[i] for i in idx], start=self.start[idx], first_frame=self.first_frame[idx],
            dropped_crossing_in_obs=self.dropped_crossing_in_obs, headers=self.headers,
        )


def onset_windows(windows: Windows) -> np.ndarray:
    """(N,) bool: the windows whose future holds the pedestrian's first step after standing still, i.e. whose
    observed boxes all equal the last observed one and some future box does not. Exact on the built-in
    sample, whose waiting pedestrians' boxes stay the same to the pixel until they walk; real tracks jitter."""
    last = windows.obs_boxes[:, -1:]
    still = (windows.obs_boxes == last).all(axis=(1, 2))
    return still & (np.isfinite(windows.future_boxes) & (windows.future_boxes != last)).any(axis=(1, 2))


@dataclass
class WindowColumns:
    """Per-window pieces gathered while cutting, stacked into a :class:`Windows` at the end."""

    obs_boxes: list = field(default_factory=list)
    future_boxes: list = field(default_factory=list)
    groups: dict = field(default_factory=lambda: {g: [] for g in PER_FRAME_GROUPS})
    attributes: list = field(default_factory=list)
    obs_crossing: list = field(default_factory=list)
    future_crossing: list = field(default_factory=list)
    image_size: list = field(default_factory=list)
    intention: list = field(default_factory=list)
    shard: list = field(default_factory=list)
    clip: list = field(default_factory=list)
    ped_id: list = field(default_factory=list)
    start: list = field(default_factory=list)
    first_frame: list = field(default_factory=list)

    def add(self, track: ShardTrack | TrackInOrder, s: int, spec: WindowSpec) -> ShardHeader:
        """The window of ``track`` starting at index ``s``; a future past the track's end is padded
        with NaN boxes and unknown (-1) crossing. Returns the header of the shard its frames and flow
        are read from (a joined track's: the one holding its first observed frame)."""
        seg, m, n = track.segment, spec.obs_len, spec.horizon
        short = max(0, s + m + n - len(seg.boxes))
        self.obs_boxes.append(seg.boxes[s : s + m])
        self.future_boxes.append(np.pad(seg.boxes[s + m : s + m + n].astype(np.float32), ((0, short), (0, 0)),
                                        constant_values=np.nan))
        self.obs_crossing.append(seg.crossing[s : s + m])
        self.future_crossing.append(np.pad(seg.crossing[s + m : s + m + n], (0, short), constant_values=-1))
        for g in PER_FRAME_GROUPS:
            self.groups[g].append(seg.groups[g][s : s + m])
        self.attributes.append(seg.attributes)
        self.image_size.append(seg.image_size)
        self.intention.append(seg.intention)
        header, local = _where(track, s)
        self.shard.append(str(header.path))
        self.clip.append(seg.clip)
        self.ped_id.append(seg.ped_id)
        self.start.append(local)
        self.first_frame.append(int(seg.frames[s]))
        return header

    def stack(self, spec: WindowSpec, *, dropped: int, headers: dict) -> "Windows":
        m, n = spec.obs_len, spec.horizon

        def stacked(rows, shape, dtype):
            return np.stack(rows).astype(dtype) if rows else np.zeros((0, *shape), dtype)

        n_attr = len(self.attributes[0]) if self.attributes else 0
        return Windows(
            spec=spec,
            obs_boxes=stacked(self.obs_boxes, (m, 4), np.float32),
            future_boxes=stacked(self.future_boxes, (n, 4), np.float32),
            groups={g: stacked(v, (m, 0), np.float32) for g, v in self.groups.items()},
            attributes=stacked(self.attributes, (n_attr,), np.float32),
            obs_crossing=stacked(self.obs_crossing, (m,), np.int8),
            future_crossing=stacked(self.future_crossing, (n,), np.int8),
            image_size=stacked(self.image_size, (2,), np.int32),
            intention=np.asarray(self.intention, np.float32),
            shard=self.shard, clip=self.clip, ped_id=self.ped_id,
            start=np.asarray(self.start, np.int64), first_frame=np.asarray(self.first_frame, np.int64),
            dropped_crossing_in_obs=dropped, headers=headers,
        )


def cut_windows(tracks: list[ShardTrack], spec: WindowSpec, *, scheme: str | None = None,
                split: str | None = None) -> Windows:
    """Cut every window of ``spec`` from ``tracks`` (:func:`pipeline.shard_index.read_tracks`),
    keeping the tracks in ``split`` of ``scheme`` (both None: every track); with ``spec.join_gaps`` from
    each pedestrian's shards joined in track order (:func:`in_track_order`)."""
    cols, dropped, headers = WindowColumns(), 0, {}
    kept = [t for t in tracks if (t.header.behavioural or not spec.behavioural_only)
            and (scheme is None or split is None or t.header.split(scheme) == split)]
    for track in in_track_order(kept) if spec.join_gaps else kept:
        for s in spec.starts(len(track.segment.frames)):
            if spec.drop_crossing_in_obs and np.any(track.segment.crossing[s : s + spec.obs_len] == 1):
                dropped += 1
                continue
            h = cols.add(track, s, spec)
            headers[str(h.path)] = h
    return cols.stack(spec, dropped=dropped, headers=headers)


def load_windows(shards: list[Path], spec: WindowSpec, *, scheme: str | None = None, split: str | None = None) -> Windows:
    """:func:`cut_windows` of the shards at ``shards`` (paths), read for this call alone."""
    return cut_windows(read_tracks(index_shards(shards)), spec, scheme=scheme, split=split)
