"""The shard index: one pass over a shard folder's headers, typed.

What the trainer, the evaluator, ``predict``, ``render`` and ``status`` need
to know before reading any array (which dataset and fps, which clip and split,
whether frames or flow are stored and how the flow was made, whether a
checksum is stored) is read once per shard by :func:`index_shards`, from the
attributes and dataset shapes alone. The annotation arrays are then read in
one more open per shard by :func:`read_tracks`, which can verify the checksum
in the same open; so before the first epoch each shard is opened twice.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import h5py
from tqdm import tqdm

from .record import TrackSegment
from .schema import ShardError, list_shards, open_shard, read_annotations, segment_from


class FlowMismatch(ValueError):
    """Shards whose flow came from different methods, models, weights or parameters."""


def flow_signature_for(meta: dict) -> str:
    """Canonical JSON of what makes flow: method, model, weights hash and parameters (KeyError when one is missing)."""
    return json.dumps({k: meta[k] for k in ("method", "model", "weights_sha256", "params")}, sort_keys=True)


def _flow_signature(path: Path, f: h5py.File) -> str | None:
    if "flow" not in f:
        return None
    try:
        return flow_signature_for(json.loads(f.attrs["flow_meta"]))
    except (KeyError, ValueError) as e:
        raise ShardError(path, f"flow present but flow_meta unreadable ({e})") from None


@dataclass(frozen=True)
class ShardHeader:
    """What a shard holds, from its attributes and dataset shapes.

    ``n_frames`` is the segment's length T; ``splits`` maps each split scheme
    to the shard's split; ``flow_signature`` is None without flow;
    ``has_checksum`` says whether a content checksum is stored (a shard
    without one cannot be verified).
    h5py reads attributes one by one (about 0.15 ms each), so the index reads
    only these; :func:`read_tracks` reads the rest of a track's with its arrays.
    """

    path: Path
    dataset: str
    clip: str
    ped_id: str
    behavioural: bool
    fps: float
    image_size: tuple[int, int]
    n_frames: int
    splits: dict[str, str]
    has_frames: bool
    flow_signature: str | None
    has_checksum: bool
    source: str = ""  # non-empty: not from the dataset itself (pipeline.sample.SOURCE for the built-in sample)
    has_crop: bool = False
    has_flow_stats: bool = False

    def frames_note(self) -> str:
        """Why the shard has no frames, as extract recorded it (read from the shard: only errors need it)."""
        with open_shard(self.path) as f:
            return str(f.attrs.get("frames_note", ""))

    @property
    def has_flow(self) -> bool:
        return self.flow_signature is not None

    def has(self, media: str) -> bool:
        """``media`` is ``frames``, ``flow``, ``crop`` or ``flow_stats``."""
        return {"frames": self.has_frames, "flow": self.has_flow, "crop": self.has_crop,
                "flow_stats": self.has_flow_stats}[media]

    def split(self, scheme: str) -> str:
        if scheme not in self.splits:
            raise ShardError(self.path, f"no split for scheme {scheme!r} (has {sorted(self.splits)})")
        return self.splits[scheme]


def read_header(path: Path) -> ShardHeader:
    """The :class:`ShardHeader` of one shard (:class:`ShardError` naming it when unreadable)."""
    path = Path(path)
    with open_shard(path) as f:
        try:
            a = f.attrs
            return ShardHeader(
                path=path, dataset=str(a["dataset"]), clip=str(a["clip"]), ped_id=str(a["ped_id"]),
                behavioural=bool(a["behavioural"]), fps=float(a["fps"]),
                image_size=(int(a["image_width"]), int(a["image_height"])), n_frames=int(f["frame_numbers"].shape[0]),
                splits=json.loads(a["splits"]), has_frames="frames" in f, flow_signature=_flow_signature(path, f),
                has_checksum="checksum" in a, source=str(a.get("source", "")), has_crop="crop" in f,
                has_flow_stats="flow_stats" in f,
            )
        except (KeyError, OSError, ValueError) as e:
            if isinstance(e, ShardError):
                raise
            raise ShardError(path, f"missing or unreadable header field: {e}") from None


@dataclass(frozen=True)
class ShardIndex:
    """The headers of a set of shards, sorted by path; ``unreadable`` lists (path, reason) of the
    shards that could not be indexed (only with ``index_shards(..., skip_unreadable=True)``)."""

    headers: tuple[ShardHeader, ...]
    unreadable: tuple[tuple[Path, str], ...] = ()

    def __len__(self) -> int:
        return len(self.headers)

    def __iter__(self):
        return iter(self.headers)

    def dataset(self) -> str:
        """The one dataset every shard belongs to (ValueError naming two shards when they disagree)."""
        return self._one("dataset")

    def fps(self) -> float:
        return self._one("fps")

    def _one(self, name: str):
        if not self.headers:
            raise ValueError("no shards (*.h5) found; run `ptinet-prep extract` first")
        first = self.headers[0]
        for h in self.headers:
            if getattr(h, name) != getattr(first, name):
                raise ValueError(f"shards of one {name} expected: {first.path} has {getattr(first, name)!r}, "
                                 f"{h.path} has {getattr(h, name)!r}")
        return getattr(first, name)

    def flow_signature(self) -> str | None:
        """The one flow signature shared by every shard (None: none has flow); :class:`FlowMismatch`
        names two shards that disagree, including one with flow and one without."""
        if not self.headers:
            return None
        first = self.headers[0]
        for h in self.headers:
            if h.flow_signature != first.flow_signature:
                raise FlowMismatch(
                    f"shards disagree on their flow: {first.path} has {first.flow_signature or 'no flow'}, {h.path} "
                    f"has {h.flow_signature or 'no flow'}; rerun `ptinet-prep flow` with one method on all of them")
        return first.flow_signature


def index_shards(where: Path | Iterable[Path], *, skip_unreadable: bool = False, progress: bool = False) -> ShardIndex:
    """Index every shard under the folder ``where``, or the shard paths ``where`` lists.

    An unreadable shard is a :class:`ShardError` naming it, or with ``skip_unreadable``
    is listed in :attr:`ShardIndex.unreadable`.
    """
    paths = list_shards(where) if isinstance(where, (str, Path)) else sorted({Path(p) for p in where})
    headers, unreadable = [], []
    for path in tqdm(paths, desc="index shards", unit="shard", disable=not progress, leave=False, file=sys.stderr):
        try:
            headers.append(read_header(path))
        except ShardError as e:
            if not skip_unreadable:
                raise
            unreadable.append((path, e.reason))
    return ShardIndex(tuple(headers), tuple(unreadable))


_TRACK_ATTRS = ("segment", "label", "intention")  # the attributes of a TrackSegment that the header lacks


@dataclass(frozen=True)
class ShardTrack:
    """A shard's annotations in memory: its header and its :class:`TrackSegment`."""

    header: ShardHeader
    segment: TrackSegment


def read_tracks(index: ShardIndex | Iterable[ShardHeader], *, verify: bool = False,
                progress: bool = False) -> list[ShardTrack]:
    """Every shard's annotation arrays, in one open per shard; with ``verify`` each is also checked
    against its checksum in that open (:class:`ShardError` naming the first bad one)."""
    headers = list(index)
    out = []
    desc = "verify and read shards" if verify else "read shards"
    for h in tqdm(headers, desc=desc, unit="shard", disable=not progress, leave=False, file=sys.stderr):
        more, arrays = read_annotations(h.path, attrs=_TRACK_ATTRS, verify=verify)
        attrs = {"dataset": h.dataset, "clip": h.clip, "ped_id": h.ped_id, "behavioural": h.behavioural, "fps": h.fps,
                 "image_width": h.image_size[0], "image_height": h.image_size[1], "splits": h.splits, **more}
        out.append(ShardTrack(h, segment_from(h.path, attrs, arrays)))
    return out
