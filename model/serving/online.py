"""A streaming predictor: one frame's tracked boxes in, every ready track's future boxes and crossing
probabilities out.

``Predictor.from_checkpoint(path, device="cpu")`` loads a checkpoint; ``update(frame, tracks, ego=...,
context=...)`` takes one camera frame:

* ``frame``: the frame number (an integer, strictly increasing from one update to the next; numbers
  may skip, see the gap rule).
* ``tracks``: ``{track_id: [x1, y1, x2, y2]}`` in original-image pixels (``image_size``, by default
  the dataset's of the checkpoint), for the tracks seen in this frame. Ids are any hashable values
  (the tracker's own); an id may be reused once its track has been dropped.
* ``ego``: the frame's raw codes of the ego group, in the manifest's column order, when the model reads
  ego (JAAD: the vehicle's action code; PIE: the OBD values); -1 or NaN is unknown.
* ``context``: ``{track_id: {group: codes}}`` for the annotated input set: ``behaviour``, ``scene``
  (and ``appearance`` where the model reads it) per frame, ``attributes`` (static; the last given is
  used), each as the manifest's raw codes (categorical: an integer code of its vocabulary or -1 /
  NaN unknown; numeric: a number or NaN). Every group the model reads is required for every track.

It returns ``{track_id: TrackPrediction}`` for each track of ``tracks`` that now has ``obs_len``
frames of history: ``boxes`` (horizon, 4) float64 pixels for frames ``frame + 1 ..``, and
``crossing_prob`` (horizon,) float64, exactly what ``ptinet predict`` gives for the window that
observes the same frames (the window whose ``current_frame`` is ``frame``).

**The gap rule.** A track's history is its last ``obs_len`` frames, which must be consecutive frame
numbers, as a window's observation in the shards is. A track seen at frame ``f`` and next at ``f + 1 +
k`` has missed ``k`` frames: with ``k <= max_gap`` the missed frames are filled in (boxes linearly
interpolated between the two seen ones, per-frame context and ego held from frame ``f``) and the
track goes on; with ``k > max_gap`` its history restarts at the new frame. A track not seen for more
than ``max_gap`` frames is dropped from the state at the first update that shows it (it could not go
on), so the state holds only tracks seen in the last ``max_gap + 1`` frames; an id seen again after
that is a new track. ``max_gap = 0`` (the default) is the shards' rule (a gap ends a segment), and
what the equivalence with ``ptinet predict`` holds for.

**Bad input** (a box that is not 4 finite numbers, a string or boolean where a number belongs, x2 <= x1
or y2 <= y1, a box further outside the image than the image's own size, a frame number that does not
increase, a missing or wrong-length context or ego field, a code outside its vocabulary, context for
a track with no box) is an :class:`UpdateError` naming the track and the field; the predictor's state
is unchanged by a rejected update (everything is checked before anything is stored). ``step`` (what
``ptinet stream`` calls, through :func:`answer`) rejects a bad track alone and answers the others, and
warns of a box whose centre jumps more than its height a frame and of a context group the model does
not read (ignored). :func:`serve` reads its lines with :mod:`pipeline.userinput` (bounded length and
nesting, no exception for any bytes) and refuses a frame of more than ``max_tracks`` tracks; the
limits and messages are in docs/input.md.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
import orjson
import torch

import data_manifest
from pipeline.device import model_device
from pipeline.userinput import MAX_LINE_BYTES, json_reason, read_lines

from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.config import SEQUENCE_GROUPS, TrainConfig
from model.network.infer import MIN_ROWS, padded
from model.windows.cut import horizon_frames

PER_FRAME = tuple(g for g in SEQUENCE_GROUPS if g != "ego")  # per track and frame; ego is per frame


class UpdateError(ValueError):
    """A rejected update; the message names the frame, the track (if any) and the field."""


@dataclass
class TrackPrediction:
    """``boxes`` (horizon, 4) float64 pixels of frames ``frame + 1 .. frame + horizon``;
    ``crossing_prob`` (horizon,) float64."""

    frame: int
    boxes: np.ndarray
    crossing_prob: np.ndarray


class _Track:
    """One track's last ``obs_len`` frames: boxes (m, 4) and each per-frame group (m, C) float32, as a
    shard stores them; ``length`` of them are filled (the newest last)."""

    def __init__(self, m: int, widths: dict[str, int]):
        self.boxes = np.zeros((m, 4), np.float32)
        self.groups = {g: np.zeros((m, c), np.float32) for g, c in widths.items()}
        self.attributes: np.ndarray | None = None
        self.length = 0
        self.last_frame = -1

    def push(self, box: np.ndarray, codes: dict[str, np.ndarray]) -> None:
        self.boxes[:-1] = self.boxes[1:]
        self.boxes[-1] = box
        for g, a in self.groups.items():
            a[:-1] = a[1:]
            a[-1] = codes[g]
        self.length = min(self.length + 1, len(self.boxes))


def _columns(config, group: str) -> tuple[int, ...]:
    return tuple(getattr(config, f"{group}_columns"))


def _numbers(values, *, where: str, what: str) -> np.ndarray:
    """``values`` as float64, refusing what only looks like a number: a string (``"680"``), a boolean
    (JSON ``true``) or a nested list. ``None`` (JSON null) is NaN."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "iuf":  # from code, not JSON: already numbers
        return values.astype(np.float64)
    items = values if isinstance(values, (list, tuple)) else None
    if items is None or any(isinstance(v, (str, bytes, bool, list, tuple, dict)) for v in items):
        bad = values if items is None else next(v for v in items if isinstance(v, (str, bytes, bool, list, tuple, dict)))
        raise UpdateError(f"{where}: expected {what}, got {_short(values)}" + (
            f" ({_short(bad)} is a {type(bad).__name__}, not a number)" if items is not None else ""))
    return np.array([math.nan if v is None else v for v in items], dtype=np.float64)


def _short(value, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters: an error echoes the input, not a megabyte of it."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def check_codes(values, columns: tuple[int, ...], *, where: str) -> np.ndarray:
    """``values`` (one frame's raw codes of a group whose columns are ``columns``: vocabulary size, 0
    numeric) as float32 (C,); :class:`UpdateError` naming ``where`` and the column when one is bad."""
    a = _numbers(values, where=where, what=f"a list of {len(columns)} numbers")
    if a.shape != (len(columns),):
        raise UpdateError(f"{where}: expected {len(columns)} values, got shape {a.shape}")
    for j, w in enumerate(columns):
        v = a[j]
        if math.isnan(v) or not w:
            if math.isinf(v):
                raise UpdateError(f"{where}[{j}]: expected a finite number or NaN (unknown), got {v}")
            continue
        if v != int(v) or not -1 <= v < w:
            raise UpdateError(f"{where}[{j}]: unknown code {v:g}; expected an integer in [0, {w}) or -1 (unknown)")
    return a.astype(np.float32)


def check_box(box, *, where: str, image_size: np.ndarray | None = None) -> np.ndarray:
    """``[x1, y1, x2, y2]`` as float32 (4,), or :class:`UpdateError` naming ``where``. With
    ``image_size`` (width, height), a box further outside the image than the image's own size is
    refused: it is in some other unit or image, not a pedestrian the camera sees."""
    a = _numbers(box, where=where, what="[x1, y1, x2, y2] numbers")
    if a.shape != (4,):
        raise UpdateError(f"{where}: expected [x1, y1, x2, y2] (4 values), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise UpdateError(f"{where}: expected finite numbers, got {a.tolist()}")
    if a[2] <= a[0] or a[3] <= a[1]:
        raise UpdateError(f"{where}: expected x2 > x1 and y2 > y1, got {a.tolist()}")
    if image_size is not None:
        w, h = (float(v) for v in image_size)
        if a[0] < -w or a[2] > 2 * w or a[1] < -h or a[3] > 2 * h:
            raise UpdateError(f"{where}: {a.tolist()} lies outside the {w:g}x{h:g} image by more than the image's "
                              "size; boxes are in pixels of the camera image (ptinet stream --image-size)")
    return a.astype(np.float32)


def jump_warning(last: np.ndarray, box: np.ndarray, frames: int) -> str | None:
    """A warning when a box centre moves more than the box's height per frame (the larger of the two
    boxes'): a walking pedestrian moves a few pixels a frame, so this is more likely an id switch."""
    step = float(np.hypot(*((box[:2] + box[2:]) - (last[:2] + last[2:])) / 2)) / max(frames, 1)
    height = float(max(last[3] - last[1], box[3] - box[1]))
    if step <= height:
        return None
    return (f"box centre moved {step:.0f} px a frame over {frames} frame(s), more than the box's height "
            f"({height:.0f} px): a tracker id switch?")


@dataclass
class FrameResult:
    """One frame's answer: ``predictions`` of the ready tracks, ``rejected`` tracks (id -> reason; their
    state is unchanged, as if not seen in this frame) and ``warnings`` (id -> text) for accepted ones."""

    predictions: dict
    rejected: dict
    warnings: dict


class Predictor:
    """Streaming PTINet over tracked boxes (see the module docstring for the input and the gap rule).

    ``forward(batch) -> (boxes (B, horizon, 4) px, crossing_prob (B, horizon))`` runs the network on
    a batch of windows (``obs_boxes``, ``image_size`` and the groups the model reads, as
    :func:`model.network.infer.array_batch` holds them); by default the eager model,
    or e.g. :func:`model.serving.export.load_exported`'s module for an exported one (:meth:`run_exported`).

    The eager model runs at least :data:`model.network.infer.MIN_ROWS` rows (fewer tracks are padded), so that
    it gives ``ptinet predict``'s bits; another ``forward`` runs the ready tracks alone, within 1e-3 px
    of it (tests/test_export.py): at 1 track, padding made the compiled update 8 times its arithmetic.
    """

    def __init__(self, *, model, config: TrainConfig, horizon: int, image_size: tuple[int, int], max_gap: int = 0,
                 forward: Callable[[dict], tuple[torch.Tensor, torch.Tensor]] | None = None):
        if max_gap < 0:
            raise ValueError(f"Predictor: max_gap must be >= 0, got {max_gap}")
        if horizon < 1:
            raise ValueError(f"Predictor: horizon must be >= 1, got {horizon}")
        mc = model.config
        media = [n for n in ("frames", "flow", "crop", "flow_stats") if getattr(mc, f"use_{n}")]
        if media:
            raise ValueError(f"Predictor: the model reads {' and '.join(media)}, which an update does not carry "
                             "(boxes, ego and context codes); stream a checkpoint trained without them")
        self.model, self.config, self.horizon, self.max_gap = model.eval(), config, horizon, max_gap
        self.obs_len = config.obs_len
        self.image_size = np.asarray(image_size, np.float32)
        self.groups = {g: _columns(mc, g) for g in PER_FRAME if mc.active(g)}
        self.ego = _columns(mc, "ego") if mc.active("ego") else None
        self.attributes = _columns(mc, "attributes") if mc.active("attributes") else None
        # The per-frame arrays a track keeps: the groups the model reads (it never looks at the others).
        self._widths = {g: len(c) for g, c in self.groups.items()}
        if self.ego is not None:
            self._widths["ego"] = len(self.ego)
        self.forward = forward or self._eager
        self.min_rows = MIN_ROWS if forward is None else 1
        self.device = next(model.parameters()).device
        self.tracks: dict = {}
        self.frame: int | None = None

    @classmethod
    def from_checkpoint(cls, path: Path, *, device: str = "auto", image_size: tuple[int, int] | None = None,
                        max_gap: int = 0, horizon: int | None = None) -> "Predictor":
        """The checkpoint's model on ``device`` (subnormal floats flushed, see
        :func:`pipeline.device.model_device`); ``image_size`` (width, height) and ``horizon`` (frames)
        default to the checkpoint's dataset's and its training horizon."""
        ckpt = load_checkpoint(Path(path))
        model, config = model_from_checkpoint(ckpt)
        model.to(model_device(device))
        manifest = data_manifest.load(ckpt.get("dataset") or "jaad")
        if horizon is None:
            horizon = int(ckpt.get("horizon") or horizon_frames(config.horizon_s, manifest.fps))
        try:
            return cls(model=model, config=config, horizon=horizon, max_gap=max_gap,
                       image_size=tuple(image_size or manifest.image_size))
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None

    def run_exported(self, forward: Callable[[dict], tuple[torch.Tensor, torch.Tensor]]) -> None:
        """Run ``forward`` (an export of this checkpoint: :func:`model.serving.export.load_exported`) in place of the
        eager model, on the ready tracks' rows alone."""
        self.forward, self.min_rows = forward, 1

    @torch.no_grad()
    def _eager(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model(batch, horizon=self.horizon, sample=False)
        return out["boxes"], torch.sigmoid(out["cross_logit"])

    @property
    def needs(self) -> dict[str, int]:
        """The input fields an update must carry beyond the boxes, with their widths: ``ego`` per
        frame, and per track each context group the model reads."""
        out = {"ego": len(self.ego)} if self.ego is not None else {}
        out.update({g: len(c) for g, c in self.groups.items()})
        if self.attributes is not None:
            out["attributes"] = len(self.attributes)
        return out

    def _checked(self, frame, tracks, ego, context):
        """Every value of one update, checked and converted; nothing is stored here."""
        if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
            raise UpdateError(f"frame: expected an integer frame number, got {_short(frame)}")
        frame = int(frame)
        if self.frame is not None and frame <= self.frame:
            raise UpdateError(f"frame {frame}: frame numbers must increase; the last update was frame {self.frame}")
        if not isinstance(tracks, Mapping):
            raise UpdateError(f"frame {frame}: tracks: expected {{track_id: [x1, y1, x2, y2]}}, got {type(tracks).__name__}")
        context = {} if context is None else context
        if not isinstance(context, Mapping):
            raise UpdateError(f"frame {frame}: context: expected {{track_id: {{group: codes}}}}, got {type(context).__name__}")
        bad = {t: f"frame {frame}: track {t!r}: context given for a track with no box in this frame"
               for t in context if t not in tracks}
        ego_codes = None
        if self.ego is not None:
            if ego is None:
                raise UpdateError(f"frame {frame}: ego: the model reads the ego group ({len(self.ego)} values a frame); "
                                  "none given")
            ego_codes = check_codes(ego, self.ego, where=f"frame {frame}: ego")
        elif ego is not None:
            raise UpdateError(f"frame {frame}: ego: this model does not read the ego group; give none")
        rows = {}
        for tid, box in tracks.items():
            try:
                rows[tid] = self._checked_track(frame, tid, box, context.get(tid, {}))
            except UpdateError as e:
                bad[tid] = str(e)
        return frame, rows, ego_codes, bad

    def _checked_track(self, frame: int, tid, box, ctx) -> tuple:
        """One track's box, per-frame codes and attributes, checked; :class:`UpdateError` naming it."""
        where = f"frame {frame}: track {tid!r}"
        b = check_box(box, where=f"{where}: box", image_size=self.image_size)
        if not isinstance(ctx, Mapping):
            raise UpdateError(f"{where}: context: expected {{group: codes}}, got {type(ctx).__name__}")
        wanted = set(self.groups) | ({"attributes"} if self.attributes is not None else set())
        other = sorted(set(ctx) - wanted)
        note = None
        if other:  # a tracker may send more than this model reads: warned of, not refused
            names = ", ".join(_short(k, 40) for k in other[:3]) + (" ..." if len(other) > 3 else "")
            note = f"{where}: context: {names} ignored: not a group this model reads (it reads {sorted(wanted)})"
        codes = {}
        for g, cols in self.groups.items():
            if g not in ctx:
                raise UpdateError(f"{where}: {g}: missing; the model reads it ({len(cols)} values a frame)")
            codes[g] = check_codes(ctx[g], cols, where=f"{where}: {g}")
        attrs = None
        if self.attributes is not None:
            if "attributes" in ctx:
                attrs = check_codes(ctx["attributes"], self.attributes, where=f"{where}: attributes")
            elif tid not in self.tracks or self._restarts(self.tracks[tid], frame):
                raise UpdateError(f"{where}: attributes: missing for a new track; the model reads them "
                                  f"({len(self.attributes)} values)")
        return b, codes, attrs, note

    def _restarts(self, track: _Track, frame: int) -> bool:
        """The gap rule (module docstring): ``track`` missed more than ``max_gap`` frames before ``frame``."""
        return frame - track.last_frame - 1 > self.max_gap

    def update(self, frame: int, tracks: Mapping, *, ego: Sequence | None = None,
               context: Mapping | None = None) -> dict:
        """Take one frame (see the module docstring); returns ``{track_id: TrackPrediction}`` for every
        track of ``tracks`` with ``obs_len`` frames of history. Any bad value, of the frame or of one
        track, is an :class:`UpdateError` and changes nothing (:meth:`step` rejects only the bad track)."""
        return self.step(frame, tracks, ego=ego, context=context, strict=True).predictions

    def step(self, frame: int, tracks: Mapping, *, ego: Sequence | None = None, context: Mapping | None = None,
             strict: bool = False) -> FrameResult:
        """:meth:`update`, but a bad track is rejected alone: the other tracks go on and are answered,
        and the bad one's state is as if it was not seen in this frame. A bad frame number, ``ego`` or
        structure is still an :class:`UpdateError` for the whole frame, which then changes nothing."""
        frame, rows, ego_codes, bad = self._checked(frame, tracks, ego, context)
        if strict and bad:
            raise UpdateError(next(iter(bad.values())))
        self.frame = frame
        warnings = {}
        for tid in [t for t, tr in self.tracks.items() if self._restarts(tr, frame)]:
            del self.tracks[tid]  # it missed more than max_gap frames: it cannot go on
        ready = []
        for tid, (box, codes, attrs, note) in rows.items():
            if note:
                warnings[tid] = note
            track = self.tracks.get(tid)
            if track is None:
                track = self.tracks[tid] = _Track(self.obs_len, self._widths)
            if ego_codes is not None:
                codes = {**codes, "ego": ego_codes}
            missed = frame - track.last_frame - 1 if track.length else 0
            if track.length:
                warning = jump_warning(track.boxes[-1], box, missed + 1)
                if warning:
                    text = f"frame {frame}: track {tid!r}: {warning}"
                    warnings[tid] = f"{warnings[tid]}; {text}" if tid in warnings else text
            if missed:  # within max_gap (a longer gap was dropped above): fill the missed frames in
                last_box, held = track.boxes[-1].copy(), {g: a[-1].copy() for g, a in track.groups.items()}
                for k in range(1, missed + 1):
                    track.push(last_box + (box - last_box) * np.float32(k / (missed + 1)), held)
            track.push(box, codes)
            track.last_frame = frame
            if attrs is not None:
                track.attributes = attrs
            if track.length == self.obs_len:
                ready.append(tid)
        return FrameResult(predictions=self._predict(frame, ready), rejected=bad, warnings=warnings)

    def _predict(self, frame: int, ready: list) -> dict:
        if not ready:
            return {}
        tracks = [self.tracks[t] for t in ready]
        batch = {
            "obs_boxes": np.stack([t.boxes for t in tracks]),
            "image_size": np.broadcast_to(self.image_size, (len(tracks), 2)).copy(),
            **{g: np.stack([t.groups[g] for t in tracks]) for g in self._widths},
        }
        if self.attributes is not None:
            batch["attributes"] = np.stack([t.attributes for t in tracks])
        batch, rows = padded({k: torch.from_numpy(v).to(self.device) for k, v in batch.items()}, self.min_rows)
        boxes, prob = self.forward(batch)
        boxes, prob = boxes[:rows].double().cpu().numpy(), prob[:rows].double().cpu().numpy()
        return {t: TrackPrediction(frame, boxes[i], prob[i]) for i, t in enumerate(ready)}


@dataclass
class StreamSummary:
    """What :func:`serve` answered: ``lines`` read (blank ones not counted), ``failed`` lines answered
    with a whole-line error, ``with_rejected`` lines of which some track was rejected."""

    lines: int = 0
    failed: int = 0
    with_rejected: int = 0

    @property
    def with_errors(self) -> int:
        return self.failed + self.with_rejected


FIELDS = ("frame", "tracks", "ego", "context")
MAX_TRACKS = 1000  # a frame's tracks; one update's cost grows with them and stalls every other track
WARNED_FIELDS = 10  # unknown fields warned of one by one; more are counted, so an answer stays small


def _pointer(key: str) -> str:
    """The JSON pointer (RFC 6901) of a top-level field: the key of its warning."""
    return "/" + key.replace("~", "~0").replace("/", "~1")


def refused(number: int, reason: str, frame=None) -> dict:
    """The answer to a line refused whole: its number, its frame when that is an integer, and the reason."""
    frame = frame if isinstance(frame, int) and not isinstance(frame, bool) else None
    return {"line": number, "frame": frame, "error": f"input line {number}: {reason}"}


def answer(predictor: Predictor, number: int, line: str | bytes, *, max_tracks: int = MAX_TRACKS) -> tuple[dict, str]:
    """The answer to input line ``number`` (``ptinet stream``'s format, its numbers as rounded numpy
    arrays: :func:`encode` writes it) and its kind: ``"ok"``, ``"rejected"`` (some track was rejected,
    the rest answered) or ``"failed"`` (the whole line). Bytes are read as
    :func:`pipeline.userinput.parse_json` reads them; a frame of more than ``max_tracks`` tracks (or
    context entries) is refused whole. An unknown top-level field is ignored with a warning keyed by
    its JSON pointer (``"/timestamp"``)."""
    frame = None
    try:
        msg, reason = json_reason(line)
        if reason is not None:
            raise UpdateError(reason)
        if not isinstance(msg, dict):
            raise UpdateError(f"expected a JSON object with frame and tracks, got {type(msg).__name__}")
        frame = msg.get("frame")
        tracks, context = msg.get("tracks", {}), msg.get("context")
        for name, part in (("tracks", tracks), ("context", context)):
            if isinstance(part, Mapping) and len(part) > max_tracks:
                raise UpdateError(f"frame {_short(frame)}: {name}: {len(part)} entries, more than the limit of "
                                  f"{max_tracks} tracks a frame (ptinet stream --max-tracks)")
        got = predictor.step(frame, tracks, ego=msg.get("ego"), context=context)
    except UpdateError as e:
        return refused(number, str(e), frame), "failed"
    out = {"frame": frame, "predictions": {str(t): {"boxes": p.boxes.round(3), "crossing_prob": p.crossing_prob.round(6)}
                                           for t, p in got.predictions.items()}}
    if got.rejected:
        out["line"] = number
        out["errors"] = {str(t): why for t, why in got.rejected.items()}
    unknown = [k for k in msg if k not in FIELDS]
    warnings = {_pointer(k): f"frame {frame}: unknown field {_short(k, 40)} ignored (a line has {', '.join(FIELDS)})"
                for k in unknown[:WARNED_FIELDS]}
    if len(unknown) > WARNED_FIELDS:
        last = _pointer(unknown[WARNED_FIELDS - 1])
        warnings[last] += f"; and {len(unknown) - WARNED_FIELDS} more unknown fields ignored"
    warnings.update((str(t), why) for t, why in got.warnings.items())
    if warnings:
        out["warnings"] = warnings
    return out, "rejected" if got.rejected else "ok"


def encode(out: dict) -> str:
    """One answer as its JSON line. orjson writes the arrays itself: with the standard library, turning
    100 tracks' 45 future boxes into Python floats and text took longer than the model's update (about
    14 of 50 ms a frame on one AMD EPYC core, bench/bench_stream.py); the numbers are the same either way
    (the shortest text that reads back as the same float64). What orjson cannot write, an input's own
    value echoed back (a ``frame`` beyond 64 bits), the standard library does."""
    try:
        return orjson.dumps(out, option=orjson.OPT_SERIALIZE_NUMPY).decode()
    except orjson.JSONEncodeError:
        return json.dumps(out, default=np.ndarray.tolist)


def serve(predictor: Predictor, source: BinaryIO | Iterable[str | bytes], emit: Callable[[str], None], *,
          max_line_bytes: int = MAX_LINE_BYTES, max_tracks: int = MAX_TRACKS) -> StreamSummary:
    """Answer each non-blank line of ``source`` (a binary stream, or lines; one JSON update each) with one
    JSON line through ``emit``. A line over ``max_line_bytes`` is refused without being read whole
    (:func:`pipeline.userinput.read_lines`); every refused line changes nothing."""
    summary = StreamSummary()
    for line in read_lines(source, max_line_bytes=max_line_bytes):
        if line.blank:
            continue
        if line.data is None:
            out, kind = refused(line.number, line.too_long(max_line_bytes)), "failed"
        else:
            out, kind = answer(predictor, line.number, line.data, max_tracks=max_tracks)
        summary.lines += 1
        summary.failed += kind == "failed"
        summary.with_rejected += kind == "rejected"
        emit(encode(out))
    return summary
