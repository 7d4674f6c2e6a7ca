"""The extract stage: a dataset's annotations (and videos) -> one HDF5 shard per track segment.

Entry point: :func:`run_extract` with an :class:`ExtractConfig`. The unit of
work is one clip. A run

1. lists the dataset's clips and keeps those of ``splits`` / ``clips`` / ``part``;
2. hashes each clip's inputs (:func:`unit_hash`) and skips clips whose resume
   record says done with the same hash and whose shards verify;
3. parses the remaining clips (in parallel), prints what it will do, and
4. writes each clip's shards (in parallel, one clip per task). With frames,
   the clip's video is decoded once, in order (:func:`pipeline.video.iter_frames`);
   a track's shard is written as soon as the video passes its last frame, and a
   decoded frame is kept only while some unwritten track still needs it.

``part=(K, N)`` keeps clip ``i`` of the sorted selected clips when
``i % N == K - 1`` (round robin), so the N parts are disjoint, together are the
whole selection, and each is a fixed set for a fixed selection. A run holds
the lock ``<out>/.ptinet/extract.lock`` (``extract.partKofN.lock`` for a part),
so the N parts of an array job may run at once on one output folder: they
touch disjoint clips, clip folders and records. It does not start while
``ptinet-prep flow`` runs on the folder, nor flow while it runs.

Kill safety: every shard is written to a temporary name and renamed; a clip's
record is marked done only after all its shards are in place and the shards it
no longer writes are removed. A run killed at any moment leaves the clip
``pending``, and the rerun redoes it from scratch (removing the temporary files
a kill left in the clip's folder). A clip that fails keeps the shards it had.

Memory: a worker holds its clip's segments and, with frames, the decoded
240x420 frames (302 kB each) of the tracks not yet written, i.e. of the tracks
that overlap in time, each frame once however many tracks share it.
"""
from __future__ import annotations

import sys
import time
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable, Iterable, Iterator

import cv2
import numpy as np
from joblib import Parallel, delayed, parallel_config
from joblib.parallel import BACKENDS
from tqdm import tqdm

import data_manifest
from data_manifest import DATASETS, GROUPS, SPLITS

from . import datasets
from .record import TrackSegment
from .resume import ResumeLog, check_part, hash_inputs, part_of, stage_lock
from .sample import INFO_FILE as SAMPLE_INFO_FILE
from .sample import SOURCE as SAMPLE_SOURCE
from .schema import (EXTRACT_LAYOUT_VERSION, FRAME_HEIGHT, FRAME_WIDTH, OPTIONAL_ATTRS, SHARD_SUFFIX, ShardError, shard_relpath,
                     verify_shard, write_shard)
from .video import VideoError, clip_identity, iter_frames

STAGE = "extract"
FRAME_BYTES = FRAME_HEIGHT * FRAME_WIDTH * 3
# Measured on real JAAD annotation-only shards: HDF5 headers and attributes of one
# shard, before its per-frame rows.
SHARD_OVERHEAD_BYTES = 16 * 1024
UNIT_ERRORS = (ValueError, OSError, cv2.error)  # a unit failing for these is recorded; the others go on


class DatasetNotFound(FileNotFoundError):
    """No data where the stage looked (annotations, or the videos that earlier shards came from);
    the message says where it looked and what to do."""


@dataclass(frozen=True)
class ExtractConfig:
    """What to extract and where. ``root`` None means :func:`pipeline.datasets.default_root`.

    ``splits`` keeps clips whose split under ``split_scheme`` is listed (empty:
    every clip); ``clips`` keeps only those clips (empty: every clip);
    ``part=(K, N)`` keeps the K-th of N round-robin parts. ``frames=False``
    writes annotation-only shards even when videos are present. ``backend`` is a
    joblib backend name (``loky``, ``threading``, ``multiprocessing``, ``dask``).
    ``crossing_rule`` picks TITAN's crossing reading (``data_manifest/titan.json``:
    ``simple_context`` by default, or ``ptinet``, the PTINet code's reading);
    None means the manifest's default.
    ``shard_delay_s`` sleeps after each shard: a test aid so that a kill lands
    mid-clip; it is not part of the resume hash.
    """

    dataset: str
    root: Path | None = None
    out: Path = Path("shards")
    splits: tuple[str, ...] = ()
    split_scheme: str = "default"
    clips: tuple[str, ...] = ()
    all_pedestrians: bool = False
    crossing_rule: str | None = None
    frames: bool = True
    jobs: int = 1
    backend: str = "loky"
    part: tuple[int, int] = (1, 1)
    verbose: bool = True
    shard_delay_s: float = 0.0

    def __post_init__(self):
        if self.dataset not in DATASETS:
            raise ValueError(f"dataset must be one of {DATASETS}, got {self.dataset!r}")
        object.__setattr__(self, "out", Path(self.out))
        if self.root is not None:
            object.__setattr__(self, "root", Path(self.root))
        object.__setattr__(self, "splits", tuple(self.splits))
        object.__setattr__(self, "clips", tuple(self.clips))
        if self.crossing_rule is not None and self.dataset != "titan":
            raise ValueError(f"crossing_rule applies to TITAN only ({self.dataset} has its own crossing label)")
        bad = [s for s in self.splits if s not in (*SPLITS, "none")]
        if bad:
            raise ValueError(f"splits must be among {(*SPLITS, 'none')}, got {bad}")
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")
        check_part(self.part)
        if self.backend not in (*BACKENDS, "dask"):
            raise ValueError(f"backend must be one of {sorted({*BACKENDS, 'dask'})}, got {self.backend!r}")
        if self.shard_delay_s < 0:
            raise ValueError(f"shard_delay_s must be >= 0, got {self.shard_delay_s}")

    @property
    def data_root(self) -> Path:
        return self.root if self.root is not None else datasets.default_root(self.dataset)


@dataclass(frozen=True)
class UnitResult:
    """What happened to one clip: ``done``, ``skipped`` (already done) or ``failed`` (with ``error``)."""

    unit: str
    status: str
    shards: int = 0
    frames: int = 0
    error: str = ""


@dataclass(frozen=True)
class ExtractPlan:
    """What a run will do, known before it writes any shard."""

    dataset: str
    root: Path
    out: Path
    selected: int
    todo: tuple[str, ...]
    skipped: tuple[str, ...]
    failed: tuple[UnitResult, ...]
    tracks: int
    segments: int
    frames: int
    store_frames: bool
    estimated_bytes: int
    notes: tuple[str, ...] = ()

    def summary(self) -> str:
        what = "frames and annotations" if self.store_frames else "annotations only"
        lines = [
            f"extract {self.dataset}: {self.selected} clips selected under {self.root}; "
            f"{len(self.todo)} to do, {len(self.skipped)} already done, {len(self.failed)} failed to parse",
            f"  {self.tracks} tracks in {self.segments} segments, {self.frames} frames ({what}); "
            f"estimated disk {_human(self.estimated_bytes)} in {self.out}",
        ]
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])


@dataclass(frozen=True)
class ExtractResult:
    """Every selected clip's :class:`UnitResult`, sorted by clip."""

    plan: ExtractPlan
    units: tuple[UnitResult, ...]

    def _with(self, status: str) -> list[UnitResult]:
        return [u for u in self.units if u.status == status]

    @property
    def done(self) -> list[UnitResult]:
        return self._with("done")

    @property
    def skipped(self) -> list[UnitResult]:
        return self._with("skipped")

    @property
    def failed(self) -> list[UnitResult]:
        return self._with("failed")

    @property
    def ok(self) -> bool:
        return not self.failed

    def summary(self) -> str:
        shards = sum(u.shards for u in self.done)
        frames = sum(u.frames for u in self.done)
        lines = [f"{len(self.done)} clips done ({shards} shards, {frames} frames stored), "
                 f"{len(self.skipped)} skipped, {len(self.failed)} failed"]
        return "\n".join(lines + [f"  failed {u.unit}: {u.error}" for u in self.failed])


@dataclass(frozen=True)
class _Job:
    """One clip's work for a worker: everything it needs, nothing it must look up."""

    out: Path
    dataset: str
    clip: str
    input_hash: str
    segments: tuple[TrackSegment, ...] = field(repr=False)
    columns: dict = field(repr=False)
    manifest_version: int
    video: Path | None
    frames_note: str
    shard_delay_s: float
    source: str = ""  # pipeline.schema's ``source`` attribute: non-empty for the built-in sample
    image_of: Callable | None = None  # frame -> image file, for parsers with ``image_file`` (TITAN)


def _human(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def estimate_bytes(segments: Iterable[TrackSegment], *, frames: bool) -> int:
    """Disk a set of shards will take: frames 240*420*3 bytes each plus the annotation rows."""
    total = 0
    for s in segments:
        per_frame = 4 + 16 + 1 + 1 + 4 * sum(a.shape[1] for a in s.groups.values())
        total += SHARD_OVERHEAD_BYTES + len(s) * (per_frame + (FRAME_BYTES if frames else 0)) + 4 * len(s.attributes)
    return total


def unit_hash(parser, root: Path, clip: str, params: dict, split_lists: dict) -> str:
    """Hash of one clip's inputs: its annotation files' bytes, its video's identity
    (:func:`pipeline.video.clip_identity`, only when frames are stored), its entries
    in the dataset's split files, the stage parameters and the schema and manifest versions."""
    p = dict(params, clip=clip, split_files={s: m.get(clip, "none") for s, m in sorted(split_lists.items())})
    if params["store_frames"]:
        p["video"] = clip_identity(parser.video_path(root, clip))
    return hash_inputs(parser.annotation_files(root, clip), p)


def select_clips(clips: list[str], config: ExtractConfig, manifest, split_lists: dict, root: Path) -> list[str]:
    """The sorted clips a run works on: ``clips``, then ``splits``, then ``part`` (see the module doc)."""
    chosen = sorted(clips)
    if config.clips:
        unknown = sorted(set(config.clips) - set(chosen))
        if unknown:
            raise ValueError(f"{root}: no annotations for clips {unknown} (known: {chosen[0]} ... {chosen[-1]})")
        chosen = sorted(set(config.clips))
    if config.splits:
        listed = split_lists.get(config.split_scheme)
        chosen = [c for c in chosen if manifest.split_of(c, config.split_scheme, listed) in config.splits]
    return part_of(chosen, config.part)


def _parse_one(dataset: str, root: Path, clip: str, manifest, all_pedestrians: bool, options: dict):
    """A worker's task: one clip's segments, or the error that stops them (the message names the file)."""
    try:
        segs = datasets.parser(dataset).parse_clip(root, clip, manifest, all_pedestrians=all_pedestrians, **options)
        return clip, tuple(segs), ""
    except UNIT_ERRORS as e:
        return clip, (), str(e)


def _dask():
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ValueError("backend 'dask' needs dask.distributed: pip install 'ptinet[dask]'") from None
    return Client, LocalCluster


@contextmanager
def _backend(config: ExtractConfig):
    """joblib's backend for ``config``; ``dask`` runs on a local cluster of ``jobs`` single-thread workers."""
    if config.backend != "dask":
        with parallel_config(backend=config.backend, n_jobs=config.jobs):
            yield
        return
    Client, LocalCluster = _dask()
    with LocalCluster(n_workers=config.jobs, threads_per_worker=1) as cluster, Client(cluster):
        with parallel_config(backend="dask"):
            yield


def _map(fn: Callable, args: list[tuple], config: ExtractConfig, desc: str) -> Iterator:
    """``fn(*a)`` for each ``a``, in completion order, with a progress bar; in-process when jobs == 1."""
    bar = tqdm(total=len(args), desc=desc, unit="clip", disable=not config.verbose or not args, file=sys.stderr)
    with bar:
        if config.jobs == 1 or len(args) <= 1:
            for a in args:
                yield fn(*a)
                bar.update()
            return
        with _backend(config):
            for r in Parallel(n_jobs=config.jobs, return_as="generator_unordered")(delayed(fn)(*a) for a in args):
                bar.update()
                yield r


def _segment_frames(video: Path, segments: tuple[TrackSegment, ...], image_of: Callable | None = None,
                    ) -> Iterator[tuple[TrackSegment, np.ndarray]]:
    """Each segment with its frames (T, 240, 420, 3) uint8, in order of the segment's last frame.

    The video is read once; a frame is held only while an unwritten segment still needs it.
    ``image_of`` maps a frame to its image file for datasets that ship image folders.
    """
    uses = Counter(int(f) for s in segments for f in s.frames)
    by_end = sorted(segments, key=lambda s: (int(s.frames[-1]), s.ped_id, s.segment))
    kept: dict[int, np.ndarray] = {}
    i = 0
    for f, rgb in iter_frames(video, uses, expect_size=segments[0].image_size, image_of=image_of):
        kept[f] = rgb
        while i < len(by_end) and int(by_end[i].frames[-1]) <= f:
            seg = by_end[i]
            i += 1
            yield seg, np.stack([kept[int(x)] for x in seg.frames])
            for x in seg.frames:
                uses[int(x)] -= 1
                if uses[int(x)] == 0:
                    del kept[int(x)]


def _clip_dir(out: Path, dataset: str, clip: str) -> Path:
    return out / shard_relpath(dataset, clip, "x", 0).parent


def _write_clip(job: _Job) -> tuple[list[str], int]:
    """Write one clip's shards, remove those it no longer writes; return (outputs, frames stored)."""
    folder = _clip_dir(job.out, job.dataset, job.clip)
    if folder.is_dir():
        for tmp in folder.glob(f".*{SHARD_SUFFIX}.*.tmp"):  # left by a killed run
            tmp.unlink(missing_ok=True)
    before = {p.relative_to(job.out).as_posix() for p in folder.glob(f"*{SHARD_SUFFIX}")} if folder.is_dir() else set()
    written: list[str] = []
    stored = 0

    def put(seg: TrackSegment, frames: np.ndarray | None) -> None:
        rel = shard_relpath(job.dataset, job.clip, seg.ped_id, seg.segment)
        write_shard(job.out / rel, seg, columns=job.columns, manifest_version=job.manifest_version,
                    frames=frames, frames_note=job.frames_note, source=job.source)
        written.append(rel.as_posix())
        if job.shard_delay_s:
            time.sleep(job.shard_delay_s)

    if job.video is None or not job.segments:
        for seg in job.segments:
            put(seg, None)
    else:
        for seg, frames in _segment_frames(job.video, job.segments, job.image_of):
            put(seg, frames)
            stored += len(frames)
    for rel in sorted(before - set(written)):
        (job.out / rel).unlink(missing_ok=True)
    return written, stored


def _extract_clip(job: _Job) -> UnitResult:
    """A worker's task: one clip's shards and its resume record. Failures are returned, not raised."""
    log = ResumeLog(job.out, STAGE)
    try:
        outputs, stored = _write_clip(job)
    except UNIT_ERRORS as e:
        msg = str(e) if isinstance(e, (VideoError, ShardError)) else f"{job.clip}: {type(e).__name__}: {e}"
        log.mark_failed(job.clip, job.input_hash, msg)
        return UnitResult(job.clip, "failed", error=msg)
    info = {"dataset": job.dataset, "segments": len(outputs), "frames_stored": stored,
            "frames": int(sum(len(s) for s in job.segments)), "frames_note": job.frames_note}
    log.mark_done(job.clip, job.input_hash, outputs, info=info)
    return UnitResult(job.clip, "done", shards=len(outputs), frames=stored)


def _image_of(parser, root: Path, clip: str, manifest) -> Callable | None:
    """The parser's frame -> image file map for image-folder datasets (picklable), else None."""
    return None if parser.image_file is None else partial(parser.image_file, root, clip, manifest=manifest)


def _find_clips(parser, root: Path) -> list[str]:
    clips = parser.list_clips(root) if root.is_dir() else []
    if not clips:
        where = "does not exist" if not root.exists() else f"has no {parser.NAME.upper()} annotations"
        if root.is_dir():  # a dataset's folder given for another: name the layout it has
            others = [name for name, p in datasets.REGISTRY.items() if p is not parser and p.list_clips(root)]
            if others:
                where += (f": its layout is {others[0].upper()}'s, not {parser.NAME.upper()}'s (use --dataset "
                          f"{others[0]}, or --root the {parser.NAME.upper()} folder)")
            near = [p for p in (root.parent, *sorted(c for c in root.iterdir() if c.is_dir())) if parser.list_clips(p)]
            if near and not others:  # one level off: the parent or a child holds the dataset
                where += f"; {near[0]} does: use --root {near[0]}"
        raise DatasetNotFound(f"{root} {where} (set --root or ${datasets.ROOT_ENV.format(parser.NAME.upper())}). "
                              f"To get it: {parser.HOW_TO_GET}")
    return clips


def _is_done(out: Path, clip: str, input_hash: str) -> tuple[str, bool]:
    """A worker's task: whether ``clip`` is done with these inputs and its shards verify."""
    return clip, ResumeLog(out, STAGE).is_done(clip, input_hash, verify=verify_shard)


def _frames_setting(config: ExtractConfig, parser, root: Path, all_clips: list[str],
                    log: ResumeLog) -> tuple[bool, str, list[str]]:
    """(store frames?, the shards' ``frames_note``, notes to say once). Frames are stored when asked
    for and some clip of the dataset has its video; then a clip without one is a failure.

    When no video is found but earlier shards hold frames (videos unmounted?), stop rather than
    replace them with annotation-only shards; ``frames=False`` says that is wanted.
    """
    if not config.frames:
        return False, "annotation-only: run with --no-frames", ["--no-frames: writing annotation-only shards"]
    if any(parser.video_path(root, c).exists() for c in all_clips):
        return True, "", []
    if any(r.status == "done" and r.info.get("frames_stored", 0) > 0 for r in log.records()):
        raise DatasetNotFound(f"{config.out} holds shards with frames but no videos are under {root} now "
                              f"(looked for {parser.video_path(root, all_clips[0])}); put the videos back, or pass "
                              "--no-frames to replace those shards with annotation-only ones")
    note = (f"no videos found (looked for {parser.video_path(root, all_clips[0])} and the like): "
            f"writing annotation-only shards. {parser.HOW_TO_GET}")
    return False, f"annotation-only: no videos under {root}", [note]


def sample_source(root: Path) -> str:
    """The shards' ``source`` attribute for a dataset root: non-empty when the root is the built-in
    synthetic sample (it holds the sample's record, :data:`pipeline.sample.INFO_FILE`), else empty."""
    return SAMPLE_SOURCE if (Path(root) / SAMPLE_INFO_FILE).is_file() else ""


def run_extract(config: ExtractConfig) -> ExtractResult:
    """Run the extract stage; see the module doc. Raises :class:`DatasetNotFound` when there is no data."""
    if config.backend == "dask" and config.jobs > 1:
        _dask()  # fail before any work when dask is not installed
    parser = datasets.parser(config.dataset)
    manifest = data_manifest.load(config.dataset)
    root, out = config.data_root, config.out
    all_clips = _find_clips(parser, root)
    split_lists = parser.read_split_lists(root)
    chosen = select_clips(all_clips, config, manifest, split_lists, root)
    with stage_lock(out, STAGE, part=config.part, excludes=("flow", "visual")):  # they rewrite the shards extract writes
        log = ResumeLog(out, STAGE)
        store_frames, frames_note, notes = _frames_setting(config, parser, root, all_clips, log)
        options = {} if config.crossing_rule is None else {"crossing_rule": config.crossing_rule}
        source = sample_source(root)
        params = {"stage": STAGE, "dataset": config.dataset, "all_pedestrians": config.all_pedestrians, **options,
                  "store_frames": store_frames, "frame_size": [FRAME_HEIGHT, FRAME_WIDTH],
                  "schema_version": EXTRACT_LAYOUT_VERSION, "manifest_version": manifest.version,
                  "optional_attrs": list(OPTIONAL_ATTRS)}  # shards without one this version writes are redone
        if source:
            params["source"] = source  # only here, so that real datasets' clips keep their hashes
        hashes = {c: unit_hash(parser, root, c, params, split_lists) for c in chosen}
        done = {c for c, ok in _map(_is_done, [(out, c, hashes[c]) for c in chosen], config, "check") if ok}
        skipped = [c for c in chosen if c in done]
        parsed, failed = {}, []
        args = [(config.dataset, root, c, manifest, config.all_pedestrians, options) for c in chosen if c not in done]
        for clip, segs, error in _map(_parse_one, args, config, "parse"):
            if error:
                log.mark_failed(clip, hashes[clip], error)
                failed.append(UnitResult(clip, "failed", error=error))
            else:
                parsed[clip] = segs
        segments = [s for segs in parsed.values() for s in segs]
        plan = ExtractPlan(
            dataset=config.dataset, root=root, out=out, selected=len(chosen), todo=tuple(sorted(parsed)),
            skipped=tuple(skipped), failed=tuple(sorted(failed, key=lambda u: u.unit)),
            tracks=len({(s.clip, s.ped_id) for s in segments}), segments=len(segments),
            frames=int(sum(len(s) for s in segments)), store_frames=store_frames,
            estimated_bytes=estimate_bytes(segments, frames=store_frames), notes=tuple(notes),
        )
        if config.verbose:
            tqdm.write(plan.summary(), file=sys.stderr)
        columns = {g: list(manifest.column_names(g)) for g in GROUPS}
        jobs = []
        for clip in plan.todo:
            log.mark_pending(clip, hashes[clip])
            jobs.append((_Job(out=out, dataset=config.dataset, clip=clip, input_hash=hashes[clip], segments=parsed[clip],
                              columns=columns, manifest_version=manifest.version,
                              video=parser.video_path(root, clip) if store_frames else None,
                              frames_note=frames_note, shard_delay_s=config.shard_delay_s, source=source,
                              image_of=_image_of(parser, root, clip, manifest)),))
        units = list(_map(_extract_clip, jobs, config, "extract"))
    units += [UnitResult(c, "skipped") for c in skipped] + failed
    return ExtractResult(plan=plan, units=tuple(sorted(units, key=lambda u: u.unit)))
