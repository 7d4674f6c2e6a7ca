"""Windows: fixed-length (observation, future) pieces cut from track segments.

A window starts at index ``start`` of a segment; its observation is
``[start, start + obs_len)`` and its future ``[start + obs_len, start + obs_len
+ horizon)``. Starts run ``range(0, T - obs_len - horizon + 1, stride)``, so
with ``stride == obs_len`` (the ``ptinet`` protocol) observations do not
overlap, and with ``stride = 7, obs_len = 15, horizon = 45`` this is exactly
PIEPredict's ``range(0, len(track) - 60 + 1, 7)``.

With ``min_horizon`` below ``horizon`` (multi-horizon training) windows run on
while ``min_horizon`` future frames remain; the missing end of such a future is
NaN in ``future_boxes`` and -1 (unknown) in ``future_crossing``, which the loss
leaves out.

The annotation arrays of every window are small, so :func:`load_windows`
reads them all into memory at once; frames and flow stay in the shards and
are read per window by the trainer's dataset.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.record import PER_FRAME_GROUPS
from pipeline.schema import ShardError, open_shard


@dataclass(frozen=True)
class WindowSpec:
    """How windows are cut. Lengths in frames; ``min_horizon`` 0 means ``horizon``."""

    obs_len: int = 16
    horizon: int = 45
    stride: int = 16
    min_track_len: int = 0
    drop_crossing_in_obs: bool = True
    behavioural_only: bool = True
    min_horizon: int = 0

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


@dataclass
class Windows:
    """Every window of a set of shards, annotation arrays stacked along axis 0 (N windows).

    ``obs_boxes`` (N, m, 4) and ``future_boxes`` (N, n, 4) in original pixels
    (NaN past a track's end, with ``spec.min_horizon``);
    ``groups[g]`` (N, m, C_g) observed per-frame features; ``attributes``
    (N, C_a); ``future_crossing`` (N, n) int8 (1/0/-1); ``obs_crossing`` (N, m);
    ``image_size`` (N, 2) (width, height); ``intention`` (N,) float (NaN = none).
    ``shard``, ``clip``, ``ped_id``, ``start``, ``first_frame`` identify each window.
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
            dropped_crossing_in_obs=self.dropped_crossing_in_obs,
        )


def load_windows(shards: list[Path], spec: WindowSpec, *, scheme: str | None = None, split: str | None = None) -> Windows:
    """Cut every window of ``spec`` from ``shards``, keeping those in ``split`` of ``scheme``."""
    m, n = spec.obs_len, spec.horizon
    cols: dict[str, list] = {k: [] for k in ("obs", "fut", "attr", "oc", "fc", "size", "int", "shard", "clip", "ped", "start", "first")}
    grp: dict[str, list] = {g: [] for g in PER_FRAME_GROUPS}
    dropped = 0
    for path in shards:
        with open_shard(path) as f:
            a = f.attrs
            if spec.behavioural_only and not bool(a["behavioural"]):
                continue
            if scheme is not None and split is not None:
                splits = json.loads(a["splits"])
                if scheme not in splits:
                    raise ShardError(path, f"no split for scheme {scheme!r} (has {sorted(splits)})")
                if splits[scheme] != split:
                    continue
            starts = spec.starts(int(f["frame_numbers"].shape[0]))
            if not len(starts):
                continue
            boxes, crossing, frames = f["boxes"][()], f["crossing"][()], f["frame_numbers"][()]
            groups = {g: f[g][()] for g in PER_FRAME_GROUPS}
            attributes = f["attributes"][()]
            size = (int(a["image_width"]), int(a["image_height"]))
            intention = float(a["intention"])
            clip, ped = str(a["clip"]), str(a["ped_id"])
        for s in starts:
            if spec.drop_crossing_in_obs and np.any(crossing[s : s + m] == 1):
                dropped += 1
                continue
            short = max(0, s + m + n - len(boxes))  # future frames past the track's end
            cols["obs"].append(boxes[s : s + m])
            cols["fut"].append(np.pad(boxes[s + m : s + m + n].astype(np.float32), ((0, short), (0, 0)),
                                      constant_values=np.nan))
            cols["oc"].append(crossing[s : s + m])
            cols["fc"].append(np.pad(crossing[s + m : s + m + n], (0, short), constant_values=-1))
            for g in PER_FRAME_GROUPS:
                grp[g].append(groups[g][s : s + m])
            cols["attr"].append(attributes)
            cols["size"].append(size)
            cols["int"].append(intention)
            cols["shard"].append(str(path))
            cols["clip"].append(clip)
            cols["ped"].append(ped)
            cols["start"].append(s)
            cols["first"].append(int(frames[s]))

    def stack(key, shape, dtype):
        return np.stack(cols[key]).astype(dtype) if cols[key] else np.zeros((0, *shape), dtype)

    n_attr = len(cols["attr"][0]) if cols["attr"] else 0
    return Windows(
        spec=spec,
        obs_boxes=stack("obs", (m, 4), np.float32),
        future_boxes=stack("fut", (n, 4), np.float32),
        groups={g: (np.stack(v).astype(np.float32) if v else np.zeros((0, m, 0), np.float32)) for g, v in grp.items()},
        attributes=stack("attr", (n_attr,), np.float32),
        obs_crossing=stack("oc", (m,), np.int8),
        future_crossing=stack("fc", (n,), np.int8),
        image_size=stack("size", (2,), np.int32),
        intention=np.asarray(cols["int"], np.float32),
        shard=cols["shard"], clip=cols["clip"], ped_id=cols["ped"],
        start=np.asarray(cols["start"], np.int64), first_frame=np.asarray(cols["first"], np.int64),
        dropped_crossing_in_obs=dropped,
    )
