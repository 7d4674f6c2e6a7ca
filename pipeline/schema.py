"""The shard schema: the single contract between the pipeline and the trainer.

One HDF5 file per track segment (see :class:`pipeline.record.TrackSegment`),
at ``<out>/<dataset>/<clip>/<ped_id>_s<segment>.h5`` with ids sanitised.

Datasets (T = frames in the segment)

=================  =========  ===================  ==========================================
name               dtype      shape                meaning / units
=================  =========  ===================  ==========================================
frame_numbers      int32      (T,)                 frame numbers in the clip, consecutive
boxes              float32    (T, 4)               [x1, y1, x2, y2], original-image pixels
occlusion          int8       (T,)                 code in the manifest's occlusion vocabulary
crossing           int8       (T,)                 1 crossing, 0 not, -1 unknown
behaviour          float32    (T, C_behaviour)     manifest group codes (-1 / NaN = unknown)
scene              float32    (T, C_scene)         manifest group codes
ego                float32    (T, C_ego)           codes (JAAD) or values (PIE OBD, km/h ...)
appearance         float32    (T, C_appearance)    manifest group codes
attributes         float32    (C_attributes,)      static pedestrian attributes
frames (opt.)      uint8      (T, 240, 420, 3)     RGB, resized from the original frame
flow (opt.)        int16      (T, 2, 240, 420)     optical flow (dx, dy) in pixels of the
                                                   240x420 frames, stored as round(px * 64)
                                                   (read with :func:`read_flow`); flow[t] goes
                                                   from frame t-1 to frame t; flow[0] is zero
crop (opt.)        uint8      (T, 32, 32, 3)       RGB of the pedestrian-centred square of side
                                                   CROP_CONTEXT x box height around the box
                                                   centre, from ``frames``, zero outside the
                                                   frame, area-resized (``ptinet-prep visual``)
flow_stats (opt.)  float32    (T, 12)              pooled flow, pixels of the 240x420 frames per
                                                   frame, (dx, dy) means over: the image's
                                                   quadrants top-left, top-right, bottom-left,
                                                   bottom-right (ego-motion); the box; the ring
                                                   from the box to the box grown CROP_CONTEXT
                                                   times (``FLOW_STATS_COLUMNS``); row 0 is 0
=================  =========  ===================  ==========================================

Attributes: ``schema_version``, ``manifest_version``, ``dataset``, ``clip``,
``ped_id``, ``segment``, ``label``, ``behavioural``, ``fps``, ``image_width``,
``image_height``, ``intention`` (NaN = none), ``crossing_point`` (frame
number where the annotated crossing starts, -1 none; absent from shards
written before it was stored, which read as None), ``splits`` (JSON: scheme ->
split), ``columns`` (JSON: group -> column names), ``frames_note`` (why frames
are absent, empty when stored), ``source`` (only in shards that are not from
the dataset itself: ``synthetic: ...`` for the built-in sample), ``flow_meta`` (JSON, when flow is present:
method, model, weights hash, parameters), ``visual_meta`` (JSON, when
``crop`` or ``flow_stats`` is present: what made them, see
:mod:`pipeline.visual`) and ``checksum`` (SHA-256 over every
dataset and attribute above, see :func:`content_checksum`).

Every write goes to a temporary name in the same folder and is renamed into
place, so a reader never sees a half-written shard under a final name. A write
that would not fit in the free space stops with :class:`DiskFull` before it
starts (:func:`require_space`).
"""
from __future__ import annotations

import errno
import hashlib
import json
import re
import shutil
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from .record import PER_FRAME_GROUPS, TrackSegment
from .atomic import atomic_path

SCHEMA_VERSION = 2
# Version 2 added the optional ``crop`` and ``flow_stats`` datasets and ``visual_meta``; a version 1
# shard is a version 2 shard without them, so it is still read (rerun extract to rewrite it).
READ_VERSIONS = (1, 2)
# What extract writes has not changed since version 1, so its resume hash keeps that number: a version bump
# that only adds another stage's datasets must not make every user re-extract (and lose their flow).
EXTRACT_LAYOUT_VERSION = 1
CROP_SIZE = 32
CROP_CONTEXT = 1.5  # the crop's side, and the flow ring's outer box, in box heights / box sizes
FLOW_STATS_COLUMNS = ("quad_tl_dx", "quad_tl_dy", "quad_tr_dx", "quad_tr_dy", "quad_bl_dx", "quad_bl_dy",
                      "quad_br_dx", "quad_br_dy", "box_dx", "box_dy", "ring_dx", "ring_dy")
VISUAL_DATASETS = ("crop", "flow_stats")
FRAME_HEIGHT, FRAME_WIDTH = 240, 420
SHARD_SUFFIX = ".h5"
# Chosen by bench/bench_shard_io.py (see its table in the README): one chunk per
# frame so a window read touches exactly its frames; no compression, since
# decompression costs more than the disk it saves on rendered and real frames.
FRAME_CHUNK = (1, FRAME_HEIGHT, FRAME_WIDTH, 3)
FRAME_COMPRESSION: str | None = None
FLOW_CHUNK = (1, 2, FRAME_HEIGHT, FRAME_WIDTH)
# Chosen by bench/bench_flow.py: flow as int16 in steps of 1/64 px (range +-512 px,
# beyond the 240x420 frame's diagonal; error <= 1/128 px against float32) with gzip
# took 62-83 kB a frame against float16's 403 kB (gzip'd float16: 280 kB; int8 would
# clip at +-16 px) and reads in a few ms a frame on a busy 2-core CPU.
FLOW_DTYPE = np.int16
FLOW_SCALE = 64
FLOW_ENCODING = "int16/64"
FLOW_COMPRESSION = "gzip"
FLOW_COMPRESSION_OPTS = 4

_ANNOTATION_DATASETS = ("frame_numbers", "boxes", "occlusion", "crossing", *PER_FRAME_GROUPS, "attributes")


# Kept free beyond a shard's own bytes when writing it: its HDF5 metadata and the records written after it.
DISK_HEADROOM_BYTES = 4 << 20


class DiskFull(OSError):
    """Too little free space for a shard (errno ENOSPC), raised before any of it is written: once HDF5
    itself meets ENOSPC, h5py cannot close the file and the process crashes on exit."""


class ShardError(ValueError):
    """A shard that cannot be used; the message names the file and the reason."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = str(path), reason


_SAFE = re.compile(r"[^A-Za-z0-9._-]")


def safe_name(text: str) -> str:
    """A file-name component from an annotation id: no separators, no NUL, no ``..``."""
    name = _SAFE.sub("_", str(text)).strip(".")
    if not name:
        raise ValueError(f"identifier {text!r} leaves no usable file name")
    return name


def shard_relpath(dataset: str, clip: str, ped_id: str, segment: int) -> Path:
    # PIE clips are "set01/video_0001": keep the set as a folder, each part sanitised.
    clip_parts = [safe_name(p) for p in str(clip).split("/") if p not in ("", ".", "..")]
    return Path(safe_name(dataset), *clip_parts, f"{safe_name(ped_id)}_s{int(segment)}{SHARD_SUFFIX}")


def content_checksum(f: h5py.File) -> str:
    """SHA-256 over every dataset's name, dtype, shape and bytes and every attribute but ``checksum``."""
    h = hashlib.sha256()
    for name in sorted(f.keys()):
        d = f[name]
        h.update(f"{name}|{d.dtype.str}|{d.shape}|".encode())
        if d.ndim and d.shape[0]:
            for i in range(0, d.shape[0], 64):
                h.update(np.ascontiguousarray(d[i : i + 64]).tobytes())
        else:
            h.update(np.ascontiguousarray(d[()]).tobytes())
    for key in sorted(k for k in f.attrs.keys() if k != "checksum"):
        h.update(f"{key}={f.attrs[key]!r}".encode())
    return h.hexdigest()


def require_space(path: Path, nbytes: int) -> None:
    """Raise :class:`DiskFull` naming ``path`` unless its folder has ``nbytes`` plus the headroom free."""
    free = shutil.disk_usage(Path(path).parent).free
    if free < nbytes + DISK_HEADROOM_BYTES:
        raise DiskFull(errno.ENOSPC, f"No space left on device for {path}: it needs about {nbytes / 1e6:.1f} MB "
                                     f"and {free / 1e6:.1f} MB are free; free some space and rerun")


@contextmanager
def atomic_shard(path: Path, *, copy_from: Path | None = None, size_hint: int = 0):
    """Yield an open HDF5 file at a temporary name; on success, checksum it and rename to ``path``.

    With ``copy_from`` the temporary starts as a copy of that shard (to add flow).
    ``size_hint`` (bytes the new datasets take) is checked against the free space
    first (:func:`require_space`). On any exception the temporary is removed and
    ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    require_space(path, size_hint + (Path(copy_from).stat().st_size if copy_from is not None else 0))
    with atomic_path(path) as tmp:
        if copy_from is not None:
            shutil.copyfile(copy_from, tmp)
        with h5py.File(tmp, "r+" if copy_from is not None else "w") as f:
            yield f
            f.attrs["checksum"] = content_checksum(f)


def write_shard(
    path: Path,
    seg: TrackSegment,
    *,
    columns: dict[str, list[str]],
    manifest_version: int,
    frames: np.ndarray | None = None,
    frames_note: str = "",
    source: str = "",
) -> None:
    """Write one segment (and its frames, uint8 (T, 240, 420, 3), when given) atomically.

    ``source`` non-empty marks the shard as not from the dataset itself (the built-in synthetic
    sample): stored as the ``source`` attribute, which reports read to label their figures."""
    t = len(seg)
    if frames is not None and frames.shape != (t, FRAME_HEIGHT, FRAME_WIDTH, 3):
        raise ValueError(f"{seg.key}: frames have shape {frames.shape}, expected ({t}, {FRAME_HEIGHT}, {FRAME_WIDTH}, 3)")
    arrays = [seg.frames, seg.boxes, seg.occlusion, seg.crossing, seg.attributes, *seg.groups.values()]
    size = sum(np.asarray(a).nbytes for a in arrays) + (frames.nbytes if frames is not None else 0)
    with atomic_shard(path, size_hint=size) as f:
        f.create_dataset("frame_numbers", data=seg.frames.astype(np.int32))
        f.create_dataset("boxes", data=seg.boxes.astype(np.float32))
        f.create_dataset("occlusion", data=seg.occlusion.astype(np.int8))
        f.create_dataset("crossing", data=seg.crossing.astype(np.int8))
        for g in PER_FRAME_GROUPS:
            f.create_dataset(g, data=seg.groups[g].astype(np.float32))
        f.create_dataset("attributes", data=seg.attributes.astype(np.float32))
        if frames is not None:
            f.create_dataset("frames", data=frames.astype(np.uint8), chunks=FRAME_CHUNK, compression=FRAME_COMPRESSION)
        a = f.attrs
        a["schema_version"] = SCHEMA_VERSION
        a["manifest_version"] = int(manifest_version)
        a["dataset"], a["clip"], a["ped_id"], a["segment"] = seg.dataset, seg.clip, seg.ped_id, int(seg.segment)
        a["label"], a["behavioural"], a["fps"] = seg.label, bool(seg.behavioural), float(seg.fps)
        a["image_width"], a["image_height"] = int(seg.image_size[0]), int(seg.image_size[1])
        a["intention"] = float(seg.intention)
        a["crossing_point"] = int(seg.crossing_point)
        a["splits"] = json.dumps(seg.splits, sort_keys=True)
        a["columns"] = json.dumps(columns, sort_keys=True)
        a["frames_note"] = "" if frames is not None else (frames_note or "no frames")
        if source:
            a["source"] = source


def encode_flow(flow: np.ndarray) -> np.ndarray:
    """Flow in pixels, float (..., 2, 240, 420) -> the stored int16 steps of 1/FLOW_SCALE px."""
    flow = np.asarray(flow, dtype=np.float32)
    if flow.shape[-3:] != (2, FRAME_HEIGHT, FRAME_WIDTH):
        raise ValueError(f"flow has shape {flow.shape}, expected (..., 2, {FRAME_HEIGHT}, {FRAME_WIDTH})")
    if not np.isfinite(flow).all():
        raise ValueError("flow has non-finite values")
    limit = np.iinfo(FLOW_DTYPE).max
    return np.clip(np.rint(flow * FLOW_SCALE), -limit, limit).astype(FLOW_DTYPE)


def read_flow(f: h5py.File, index=slice(None)) -> np.ndarray:
    """``f["flow"][index]`` decoded to float32 pixels, e.g. (T, 2, 240, 420) for the whole segment."""
    stored = f["flow"][index]
    if stored.dtype == FLOW_DTYPE:
        return stored.astype(np.float32) / FLOW_SCALE
    return stored.astype(np.float32)  # an unquantised float flow dataset


def _flow_bytes(path: Path, src: h5py.File) -> int:
    """Bytes a rebuild with flow may take at most: the shard as it is plus its flow uncompressed."""
    t = len(src["frame_numbers"])
    return path.stat().st_size + t * 2 * FRAME_HEIGHT * FRAME_WIDTH * np.dtype(FLOW_DTYPE).itemsize


@contextmanager
def adding_flow(path: Path, *, meta: dict):
    """Add or replace a shard's flow all-or-nothing; yield ``put(t, flow)`` taking (2, 240, 420) pixels.

    The shard is rebuilt at a temporary name from every dataset and attribute
    but its old ``flow``/``flow_meta`` (so replacing flow does not grow the
    file) and its visual inputs (``crop``, ``flow_stats``, ``visual_meta``: made
    from the old flow, so ``ptinet-prep visual`` redoes them); ``flow`` starts as zeros (an index never put, like ``flow[0]``, reads
    0) and ``flow_meta`` is ``meta`` plus the encoding, as JSON. On success the
    copy is checksummed and renamed over ``path``; on any exception ``path`` is
    untouched.
    """
    path = Path(path)
    with open_shard(path) as src, atomic_shard(path, size_hint=_flow_bytes(path, src)) as f:
        for name in src.keys():
            if name not in ("flow", *VISUAL_DATASETS):
                src.copy(src[name], f, name=name)
        for key, value in src.attrs.items():
            if key not in ("flow_meta", "visual_meta", "checksum"):
                f.attrs[key] = value
        t = len(src["frame_numbers"])
        ds = f.create_dataset(
            "flow", shape=(t, 2, FRAME_HEIGHT, FRAME_WIDTH), dtype=FLOW_DTYPE, chunks=FLOW_CHUNK,
            compression=FLOW_COMPRESSION, compression_opts=FLOW_COMPRESSION_OPTS, fillvalue=0,
        )
        f.attrs["flow_meta"] = json.dumps({**meta, "encoding": FLOW_ENCODING}, sort_keys=True)

        def put(index: int, flow: np.ndarray) -> None:
            if not 0 <= index < t:
                raise ShardError(path, f"flow index {index} outside the segment's {t} frames")
            try:
                ds[index] = encode_flow(flow)
            except ValueError as e:
                raise ShardError(path, f"flow[{index}]: {e}") from None

        yield put


def write_visual(path: Path, *, crop: np.ndarray | None, flow_stats: np.ndarray | None, meta: dict) -> None:
    """Add or replace a shard's visual inputs all-or-nothing: ``crop`` uint8 (T, CROP_SIZE, CROP_SIZE, 3),
    ``flow_stats`` float32 (T, len(FLOW_STATS_COLUMNS)) (either None: left out), ``visual_meta`` = ``meta``."""
    path = Path(path)
    with open_shard(path) as src:
        t = len(src["frame_numbers"])
    expected = {"crop": (t, CROP_SIZE, CROP_SIZE, 3), "flow_stats": (t, len(FLOW_STATS_COLUMNS))}
    arrays = {"crop": crop, "flow_stats": flow_stats}
    for name, a in arrays.items():
        if a is not None and a.shape != expected[name]:
            raise ShardError(path, f"{name} has shape {a.shape}, expected {expected[name]}")
    if flow_stats is not None and not np.isfinite(flow_stats).all():
        raise ShardError(path, "flow_stats has non-finite values")
    size = sum(a.nbytes for a in arrays.values() if a is not None)
    with atomic_shard(path, copy_from=path, size_hint=size) as f:
        for name in VISUAL_DATASETS:
            if name in f:
                del f[name]
        if crop is not None:
            f.create_dataset("crop", data=crop.astype(np.uint8))  # 768 B a frame: not worth decompressing per window
        if flow_stats is not None:
            f.create_dataset("flow_stats", data=flow_stats.astype(np.float32))
        f.attrs["visual_meta"] = json.dumps(meta, sort_keys=True)
        f.attrs["schema_version"] = SCHEMA_VERSION


def _check_version(path, f: h5py.File) -> None:
    v = f.attrs.get("schema_version")
    if v is None:
        raise ShardError(path, "not a ptinet shard (no schema_version attribute)")
    if int(v) not in READ_VERSIONS:
        raise ShardError(path, f"schema version {int(v)}, this ptinet reads versions {list(READ_VERSIONS)}; "
                               "rerun `ptinet-prep extract`")


def open_shard(path: Path) -> h5py.File:
    """Open a shard for reading, checking that it is one of ours and of this schema version."""
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as e:
        raise ShardError(path, f"cannot open as HDF5 ({e})") from None
    try:
        _check_version(path, f)
    except ShardError:
        f.close()
        raise
    return f


def _reading(path: Path, read):
    """``read(f)`` of the open shard; what h5py raises on a damaged file is a :class:`ShardError` naming it."""
    try:
        with open_shard(path) as f:
            return read(f)
    except (KeyError, OSError, RuntimeError, ValueError) as e:
        if isinstance(e, ShardError):
            raise
        raise ShardError(path, f"missing or unreadable field: {e}") from None


RECORD_ATTRS = ("dataset", "clip", "ped_id", "segment", "label", "behavioural", "fps", "image_width", "image_height",
                "intention", "splits")
OPTIONAL_ATTRS = ("crossing_point",)  # read when present: older shards lack them


def read_annotations(path: Path, *, attrs: tuple[str, ...] = RECORD_ATTRS,
                     verify: bool = False) -> tuple[dict, dict[str, np.ndarray]]:
    """The attributes ``attrs`` (``splits`` decoded) and the annotation datasets (``frame_numbers``,
    ``boxes``, ..., ``attributes``) of a shard, in one open; with ``verify`` the shard is first
    checked as :func:`verify_shard` checks it."""
    def read(f):
        if verify:
            _verify_open(path, f)
        values = {name: f.attrs[name] for name in attrs}
        values.update({name: f.attrs[name] for name in OPTIONAL_ATTRS if name in f.attrs})
        if "splits" in values:
            values["splits"] = json.loads(values["splits"])
        return values, {name: f[name][()] for name in _ANNOTATION_DATASETS}
    return _reading(path, read)


def segment_from(path: Path, attrs, arrays: dict[str, np.ndarray]) -> TrackSegment:
    """A :class:`TrackSegment` from :func:`read_annotations` (``attrs``: a mapping of :data:`RECORD_ATTRS`)."""
    a = attrs
    try:
        return TrackSegment(
            dataset=str(a["dataset"]), clip=str(a["clip"]), ped_id=str(a["ped_id"]), segment=int(a["segment"]),
            label=str(a["label"]), behavioural=bool(a["behavioural"]), fps=float(a["fps"]),
            image_size=(int(a["image_width"]), int(a["image_height"])),
            frames=arrays["frame_numbers"], boxes=arrays["boxes"], occlusion=arrays["occlusion"],
            crossing=arrays["crossing"], groups={g: arrays[g] for g in PER_FRAME_GROUPS},
            attributes=arrays["attributes"], intention=float(a["intention"]), splits=dict(a["splits"]),
            crossing_point=int(a["crossing_point"]) if "crossing_point" in a else None,
        )
    except (KeyError, ValueError) as e:
        raise ShardError(path, f"missing or unreadable field: {e}") from None


def read_record(path: Path) -> TrackSegment:
    """The annotation part of a shard as a :class:`TrackSegment` (no frames or flow)."""
    return segment_from(path, *read_annotations(path))


def _verify_open(path: Path, f: h5py.File) -> None:
    missing = [n for n in _ANNOTATION_DATASETS if n not in f]
    if missing:
        raise ShardError(path, f"missing datasets {missing}")
    stored = f.attrs.get("checksum")
    if stored is None:
        raise ShardError(path, "no checksum attribute")
    try:
        actual = content_checksum(f)
    except (KeyError, OSError, RuntimeError, ValueError) as e:
        raise ShardError(path, f"unreadable content ({e})") from None
    if actual != stored:
        raise ShardError(path, "checksum mismatch: the shard is corrupt")


def verify_shard(path: Path) -> None:
    """Raise :class:`ShardError` unless the shard opens, has every field and matches its checksum.

    A corrupt HDF5 header surfaces from h5py as KeyError, OSError or RuntimeError
    depending on where the damage is; all of them are reported as ShardError.
    """
    try:
        with open_shard(path) as f:
            _verify_open(path, f)
    except (KeyError, OSError, RuntimeError, ValueError) as e:
        if isinstance(e, ShardError):
            raise
        raise ShardError(path, f"unreadable content ({e})") from None


def list_shards(out: Path) -> list[Path]:
    """Every shard under ``out`` (temporary files excluded), sorted."""
    return sorted(p for p in Path(out).rglob(f"*{SHARD_SUFFIX}") if not p.name.startswith("."))
