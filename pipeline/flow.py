"""Stage 2, ``ptinet-prep flow``: dense optical flow between consecutive frames, into the shards.

Convention (see :mod:`pipeline.schema`): ``flow[t]`` is the flow (dx, dy), in
pixels of the stored 240x420 frames, from frame ``t-1`` to frame ``t`` of the
segment; ``flow[0]`` is zero. It is zero even when another track's shard of
the same clip holds the frame before, so a shard's flow depends only on its
own frames and the method, never on which other tracks were extracted. A
jump inside ``frame_numbers`` (not written by extract) gets zeros the same way.

Each frame pair of a clip is computed once, however many tracks' shards hold
it, and fanned out to those shards. Shards are rebuilt one at a time with
:func:`pipeline.schema.adding_flow` (temporary copy + rename), so a run killed
at any moment leaves every shard as it was or complete. One clip is one unit
of :class:`pipeline.resume.ResumeLog` ``(out, "flow")``: its input hash covers
the bytes of the clip's ``frames`` and ``frame_numbers`` datasets (not the
shard files, whose checksum changes when flow is added) and the flow
signature (method, model, weights hash, parameters).

``part=(K, N)`` keeps clip ``i`` of the sorted (dataset, clip) list of clips
with frames when ``i % N == K - 1``, as extract's parts do: the N parts are
disjoint and together are every clip. A part holds ``flow.partKofN.lock``
(:func:`pipeline.resume.stage_lock`), so the N parts of one array job run at
once on one folder, while a whole run, parts of another N, or any extract run
exclude it. Shards without frames and unreadable shards are reported by every part.
"""
from __future__ import annotations

import hashlib
import sys
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import h5py
import numpy as np
import torch
import torchvision
from tqdm import tqdm

from . import schema
from .device import resolve_device
from .raft import RAFT_MODELS, RaftFlow, require_weights
from .resume import STATE_DIR, ResumeLog, check_part, hash_inputs, part_of, sha256_file, stage_lock
from .shard_index import flow_signature_for, read_header

STAGE = "flow"
METHODS = ("raft", "farneback", "dis")
FARNEBACK_PARAMS = {"pyr_scale": 0.5, "levels": 3, "winsize": 15, "iterations": 3, "poly_n": 5, "poly_sigma": 1.2}
DIS_PRESET = "medium"
_DIS_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}
_CLIP_ERRORS = (OSError, ValueError, RuntimeError, KeyError, cv2.error)  # a clip failing for these is recorded


@dataclass(frozen=True)
class FlowConfig:
    """What ``ptinet-prep flow`` does. ``threads`` 0 leaves torch's and OpenCV's thread counts alone.

    ``part=(K, N)`` keeps clip ``i`` of the sorted clips with frames when ``i % N == K - 1``, as extract's
    ``--part`` does, so N machines or array jobs share one folder and together compute every clip once.
    """

    out: Path = Path("shards")
    method: str = "raft"
    model: str = "raft_large"
    weights: Path | None = None
    device: str = "auto"
    batch_size: int = 4
    num_flow_updates: int = 12
    threads: int = 0
    part: tuple[int, int] = (1, 1)
    progress: bool = True

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "part", check_part(self.part))
        if self.weights is not None:
            object.__setattr__(self, "weights", Path(self.weights))
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.model not in RAFT_MODELS:
            raise ValueError(f"model must be one of {', '.join(RAFT_MODELS)}, got {self.model!r}")
        resolve_device(self.device)
        for name in ("batch_size", "num_flow_updates"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0, got {self.threads}")


@dataclass(frozen=True)
class FlowResult:
    """What a run did. ``failures`` holds (clip or shard, reason); ``ok`` is False when any failed."""

    signature: str
    clips_done: int = 0
    clips_skipped: int = 0
    shards_written: int = 0
    shards_without_frames: int = 0
    pairs_computed: int = 0
    pairs_used: int = 0
    failures: tuple[tuple[str, str], ...] = ()

    @property
    def ok(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        lines = [f"flow: {self.clips_done} clips computed ({self.pairs_computed} frame pairs for "
                 f"{self.pairs_used} shard frames, {self.shards_written} shards written), "
                 f"{self.clips_skipped} clips already done"]
        if self.shards_without_frames:
            lines.append(f"{self.shards_without_frames} shards have no frames; run extract with videos")
        lines += [f"failed: {unit}: {reason}" for unit, reason in self.failures]
        return "\n".join(lines)


class FarnebackFlow:
    """OpenCV Farneback on grayscale frames: uint8 (B, H, W, 3) x2 -> float32 (B, 2, H, W) pixels."""

    def __init__(self):
        self.meta = {"method": "farneback", "model": "", "weights_sha256": "", "params": dict(FARNEBACK_PARAMS)}

    def __call__(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.stack([cv2.calcOpticalFlowFarneback(_gray(a), _gray(b), None, flags=0, **FARNEBACK_PARAMS)
                         .transpose(2, 0, 1) for a, b in zip(first, second)])


class DISFlow:
    """OpenCV DIS (``medium`` preset) on grayscale frames: uint8 (B, H, W, 3) x2 -> float32 (B, 2, H, W)."""

    def __init__(self):
        self.meta = {"method": "dis", "model": "", "weights_sha256": "", "params": {"preset": DIS_PRESET}}
        self._dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[DIS_PRESET])

    def __call__(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.stack([self._dis.calc(_gray(a), _gray(b), None).transpose(2, 0, 1) for a, b in zip(first, second)])


class TorchRaftFlow:
    """:class:`pipeline.raft.RaftFlow` on numpy batches, under ``torch.inference_mode`` on ``device``."""

    def __init__(self, *, model: str, weights: Path, num_flow_updates: int, device: str):
        self.net = RaftFlow.from_file(model=model, weights=weights, num_flow_updates=num_flow_updates).to(device)
        self.device = device
        self.meta = {"method": "raft", "model": model, "weights_sha256": sha256_file(weights),
                     "params": {"num_flow_updates": num_flow_updates}}

    def __call__(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            a = torch.from_numpy(np.ascontiguousarray(first)).to(self.device)
            b = torch.from_numpy(np.ascontiguousarray(second)).to(self.device)
            return self.net(a, b).cpu().numpy()


def _gray(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def build_estimator(config: FlowConfig):
    """The estimator for ``config``; for RAFT this finds and loads the weights or raises MissingWeights."""
    if config.method == "farneback":
        return FarnebackFlow()
    if config.method == "dis":
        return DISFlow()
    weights = require_weights(config.model, config.weights)
    return TorchRaftFlow(model=config.model, weights=weights, num_flow_updates=config.num_flow_updates,
                         device=resolve_device(config.device))


@dataclass
class _Shard:
    path: Path
    rel: str
    frames: np.ndarray  # frame numbers (T,)

    def pair_index(self) -> dict[int, int]:
        """Frame number -> index t >= 1 whose previous index holds the frame just before (flow[t] computed)."""
        return {int(self.frames[i]): int(i) for i in np.flatnonzero(np.diff(self.frames) == 1) + 1}


@dataclass
class _Clip:
    unit: str
    shards: list[_Shard] = field(default_factory=list)

    def pairs(self) -> list[int]:
        """Frame numbers t of the distinct pairs (t-1, t) over all shards, sorted."""
        return sorted({t for s in self.shards for t in s.pair_index()})

    def input_hash(self, signature: str) -> str:
        h = hashlib.sha256()
        for s in self.shards:
            with h5py.File(s.path, "r") as f:
                h.update(f"{s.rel}|".encode())
                h.update(np.ascontiguousarray(f["frame_numbers"][()]).tobytes())
                frames = f["frames"]
                for i in range(0, frames.shape[0], 64):
                    h.update(np.ascontiguousarray(frames[i : i + 64]).tobytes())
        return hash_inputs([], {"frames_sha256": h.hexdigest(), "flow": signature, "encoding": schema.FLOW_ENCODING})


def plan_clips(out: Path) -> tuple[list[_Clip], int, list[tuple[str, str]]]:
    """Group the shards under ``out`` that have frames by (dataset, clip); a clip's unit is its clip name,
    as in the extract stage's resume records.

    Returns the clips, the number of shards without frames, and (shard, reason)
    for shards that could not be read.
    """
    clips: dict[tuple[str, str], _Clip] = {}
    without, bad = 0, []
    for p in schema.list_shards(out):
        rel = p.relative_to(out).as_posix()
        try:
            with schema.open_shard(p) as f:
                fn = f["frame_numbers"][()]
                if "frames" not in f:
                    without += 1
                    continue
                expected = (len(fn), schema.FRAME_HEIGHT, schema.FRAME_WIDTH, 3)
                if f["frames"].shape != expected:
                    raise schema.ShardError(p, f"frames have shape {f['frames'].shape}, expected {expected}")
                key = (str(f.attrs["dataset"]), str(f.attrs["clip"]))
        except (schema.ShardError, KeyError, OSError) as e:
            bad.append((rel, str(e)))
            continue
        clips.setdefault(key, _Clip(key[1])).shards.append(_Shard(p, rel, fn))
    return [clips[k] for k in sorted(clips)], without, bad


class _FrameSource:
    """Frames of a clip by frame number, read from the first shard that holds each."""

    def __init__(self, clip: _Clip, stack: ExitStack):
        self._where: dict[int, tuple[h5py.Dataset, int]] = {}
        for s in clip.shards:
            ds = stack.enter_context(h5py.File(s.path, "r"))["frames"]
            for i, n in enumerate(s.frames):
                self._where.setdefault(int(n), (ds, i))

    def __getitem__(self, frame: int) -> np.ndarray:
        ds, i = self._where[frame]
        return ds[i]


class _FanOut:
    """Writes each computed pair into every shard of the clip that holds it; each shard is rebuilt whole.

    A shard's rebuild (:func:`pipeline.schema.adding_flow`) opens when the
    pairs reach its first frame and is committed once they pass its last (or
    at :meth:`finish`), so only the tracks present at the same time are open
    together; :meth:`abort` drops the open ones, leaving those shards as they were.
    """

    def __init__(self, clip: _Clip, meta: dict):
        self.meta = meta
        self.pending = sorted(clip.shards, key=lambda s: int(s.frames[0]))
        self.open: list[tuple[_Shard, ExitStack, object, dict[int, int]]] = []
        self.written = 0
        self.uses = 0

    def _open_upto(self, frame: int) -> None:
        while self.pending and int(self.pending[0].frames[0]) <= frame:
            s = self.pending.pop(0)
            stack = ExitStack()
            put = stack.enter_context(schema.adding_flow(s.path, meta=self.meta))
            self.open.append((s, stack, put, s.pair_index()))

    def put(self, frame: int, flow: np.ndarray) -> None:
        self._open_upto(frame)
        for _, _, put, index in self.open:
            if frame in index:
                put(index[frame], flow)
                self.uses += 1

    def commit_before(self, frame: int) -> None:
        """Commit every open shard whose last frame is before ``frame``."""
        keep = []
        for entry in self.open:
            if int(entry[0].frames[-1]) < frame:
                entry[1].close()
                self.written += 1
            else:
                keep.append(entry)
        self.open = keep

    def finish(self) -> None:
        self._open_upto(sys.maxsize)
        self.commit_before(sys.maxsize)

    def abort(self) -> None:
        for _, stack, _, _ in self.open:
            stack.__exit__(*sys.exc_info())
        self.open = []


def _compute_clip(clip: _Clip, estimator, meta: dict, batch_size: int, bar: tqdm) -> tuple[int, int, int]:
    """Flow for every distinct pair of ``clip`` into its shards; returns (pairs, shard frames, shards)."""
    pairs = clip.pairs()
    fan = _FanOut(clip, meta)
    with ExitStack() as readers:
        source = _FrameSource(clip, readers)
        try:
            for k in range(0, len(pairs), batch_size):
                batch = pairs[k : k + batch_size]
                first = np.stack([source[t - 1] for t in batch])
                second = np.stack([source[t] for t in batch])
                flows = estimator(first, second)
                for t, flow in zip(batch, flows):
                    fan.put(t, flow)
                fan.commit_before(batch[-1] + 1)
                bar.update(len(batch))
            fan.finish()
        except BaseException:
            fan.abort()
            raise
    return len(pairs), fan.uses, fan.written


def _verifier(signature: str):
    def verify(path: Path) -> None:
        with schema.open_shard(path) as f:
            t = len(f["frame_numbers"])
            if "flow" not in f or f["flow"].shape != (t, 2, schema.FRAME_HEIGHT, schema.FRAME_WIDTH):
                raise schema.ShardError(path, "no flow of the segment's length")
        if read_header(path).flow_signature != signature:
            raise schema.ShardError(path, "flow made by another method or parameters")
        schema.verify_shard(path)  # the content checksum: a corrupt shard makes its clip redone
    return verify


def _remove_temporaries(clip: _Clip) -> None:
    """Delete the temporary shard copies a killed run left beside the clip's shards (``.<name>.*.tmp``)."""
    for s in clip.shards:
        for tmp in s.path.parent.glob(f".{s.path.name}.*.tmp"):
            tmp.unlink(missing_ok=True)


def _set_threads(n: int) -> tuple[int, int]:
    before = torch.get_num_threads(), cv2.getNumThreads()
    if n:
        torch.set_num_threads(n)
        cv2.setNumThreads(n)
    return before


def run_flow(config: FlowConfig) -> FlowResult:
    """Compute flow for every shard with frames under ``config.out`` (see the module docstring).

    Raises a ValueError for a folder with neither shards nor stage records,
    :class:`pipeline.raft.MissingWeights` before any work when RAFT has no
    weights, and :class:`pipeline.resume.StageBusy` when another flow run (or
    an extract or visual run) holds the folder. A clip that fails is recorded and reported in the
    result; the other clips go on.
    """
    out = Path(config.out)
    if not out.is_dir():
        raise ValueError(f"{out}: no such shard folder; run `ptinet-prep extract` first")
    if not schema.list_shards(out) and not (out / STATE_DIR).exists():
        # the input before the weights: a folder no stage has touched has nothing for flow to do (one that an
        # extract is writing has its records, and the lock below says who holds it)
        raise ValueError(f"{out}: no shards (*.h5); run `ptinet-prep extract --out {out}` first")
    clips, without, failures = plan_clips(out)  # planned again under the lock, which an extract may be waiting on
    if not clips and without and not failures:  # nothing flow could ever do here, whatever the method: say so first
        raise ValueError(f"{out}: none of its {without} shards has frames (annotation-only shards), so there is no "
                         "flow to compute; extract them again with the videos present (without --no-frames), "
                         "then rerun flow")
    threads_before = _set_threads(config.threads)
    try:
        estimator = build_estimator(config)
        signature = flow_signature_for(estimator.meta)
        meta = {**estimator.meta, "versions": {"torch": torch.__version__, "torchvision": torchvision.__version__,
                                               "opencv": cv2.__version__}}
        with stage_lock(out, STAGE, part=config.part, excludes=("extract", "visual")):  # they rewrite the shards flow adds to
            return _run(out, config, estimator, meta, signature)
    finally:
        torch.set_num_threads(threads_before[0])
        cv2.setNumThreads(threads_before[1])


def _run(out: Path, config: FlowConfig, estimator, meta: dict, signature: str) -> FlowResult:
    log = ResumeLog(out, STAGE)
    clips, without, failures = plan_clips(out)
    clips = part_of(clips, config.part)
    verify = _verifier(signature)
    counts = {"done": 0, "skipped": 0, "written": 0, "pairs": 0, "uses": 0}
    total = sum(len(c.pairs()) for c in clips)
    with tqdm(total=total, unit="pair", desc=f"flow ({config.method})",
              disable=not config.progress) as bar:
        for clip in clips:
            n_pairs = len(clip.pairs())
            input_hash = ""
            try:
                input_hash = clip.input_hash(signature)
                if log.is_done(clip.unit, input_hash, verify=verify):
                    counts["skipped"] += 1
                    bar.update(n_pairs)
                    continue
                _remove_temporaries(clip)
                pairs, uses, written = _compute_clip(clip, estimator, meta, config.batch_size, bar)
            except _CLIP_ERRORS as e:
                log.mark_failed(clip.unit, input_hash, str(e))
                failures.append((clip.unit, str(e)))
                continue
            log.mark_done(clip.unit, input_hash, [s.rel for s in clip.shards], {"pairs": pairs})
            counts["done"] += 1
            counts["written"] += written
            counts["pairs"] += pairs
            counts["uses"] += uses
    return FlowResult(
        signature=signature, clips_done=counts["done"], clips_skipped=counts["skipped"],
        shards_written=counts["written"], shards_without_frames=without, pairs_computed=counts["pairs"],
        pairs_used=counts["uses"], failures=tuple(failures),
    )
