"""The predict stage: a checkpoint's boxes and crossing probabilities for every window, to a file.

Windows observe the checkpoint's ``obs_len`` frames and predict its horizon.
Which windows: by default (``cut="protocol"``) those of the protocol the
checkpoint was trained for, cut as ``ptinet evaluate`` cuts them (its stride,
pedestrians, minimum track length, and, for ``ptinet``, no window whose
observation already contains crossing); ``cut="training"`` (``--cut
training``) cuts them as the checkpoint's training windows were (its
``train_stride``, ``drop_crossing_in_obs`` and ``train_all_pedestrians``).
``stride`` overrides either's stride. Each window is keyed by clip, pedestrian id
and frame numbers: ``obs_first_frame`` (first observed), ``current_frame``
(last observed) and ``first_future_frame``; the prediction covers frames
``first_future_frame .. first_future_frame + horizon - 1``. Boxes are
``[x1, y1, x2, y2]`` in original-image pixels.

Output by suffix: ``.h5`` (datasets ``clip``, ``ped_id``, ``obs_first_frame``,
``current_frame``, ``first_future_frame`` (N,), ``boxes`` (N, n, 4) float64,
``crossing_prob`` (N, n) float64; attributes ``checkpoint``,
``checkpoint_sha256``, ``obs_len``, ``horizon``, ``fps``, ``units``) or ``.jsonl`` (one
object per window with the same keys and ``box_format``, :data:`BOX_FORMAT`). Written to a temporary name, then renamed.
Entry point: :func:`run_predict`.

With ``windows`` (``ptinet predict --windows FILE.jsonl``) the windows are not
cut at a stride but read from a list, one JSON object a line with exactly the
keys :data:`WINDOW_KEYS`: ``clip`` and ``ped_id`` (strings, the dataset's own
ids) and ``current_frame`` (integer, the dataset's own frame number of the last
observed frame). The window observes the checkpoint's ``obs_len`` frames ending
at ``current_frame`` (inclusive) and predicts the horizon after it, so it needs
``obs_len`` contiguous annotated frames ending there in one segment of that
pedestrian; its future may run past the track's end (nothing after
``current_frame`` is read). Any pedestrian in the shards may be named,
behavioural or not, and a window crossing during its observation is predicted
like any other. The output has one row per input row in input order
(duplicates included), with the same keys as above; blank lines are not rows.
A bad row (malformed JSON, other or missing keys, wrong types, a clip,
pedestrian or frame not in the shards, too little history) is a ``ValueError``
naming the file, the line and the reason, or with ``skip_bad`` is listed in
:attr:`PredictResult.skipped` and left out (:func:`read_window_rows`,
:func:`listed_windows`).
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from pipeline.atomic import atomic_path
from pipeline.device import model_device, resolve_device, set_threads
from pipeline.resume import sha256_file
from pipeline.schema import list_shards
from pipeline.shard_index import ShardIndex, ShardTrack, index_shards, read_tracks
from pipeline.userinput import InputError, read_json_lines

from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.config import TrainConfig
from model.evaluation.evaluate import MethodOutput, portable_path
from model.network.infer import predict_windows
from model.windows.protocols import get_protocol
from model.windows.cut import WindowColumns, WindowSpec, Windows, cut_windows, horizon_frames

SUFFIXES = (".h5", ".jsonl")
WINDOW_KEYS = ("clip", "ped_id", "current_frame")  # the keys of a --windows row, all required, no others
BOX_FORMAT = "x1,y1,x2,y2 px"  # each JSONL row says what its boxes are: corners in original-image pixels
CUTS = ("protocol", "training")  # which windows `ptinet predict` cuts (the module docstring)


@dataclass(frozen=True)
class PredictConfig:
    """``shards``: folders of shards and/or shard files. ``stride`` 0 means the cut's own.
    ``split`` None predicts every window; else only those in ``split`` of ``split_scheme``.
    ``cut``: which windows (:data:`CUTS`, see the module docstring).
    ``windows``: a .jsonl list of windows to predict instead (see the module docstring; neither
    ``stride`` nor ``split`` with it); ``skip_bad`` leaves its bad rows out instead of stopping."""

    checkpoint: Path
    shards: tuple[Path, ...]
    out: Path
    stride: int = 0
    split: str | None = None
    split_scheme: str = "default"
    batch_size: int = 256
    device: str = "auto"
    windows: Path | None = None
    skip_bad: bool = False
    threads: int = 0  # torch CPU threads; 0: pipeline.device.DEFAULT_THREADS
    progress: bool = False
    cut: str = "protocol"

    def __post_init__(self):
        resolve_device(self.device)
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0 (0: the default), got {self.threads}")
        if self.cut not in CUTS:
            raise ValueError(f"cut must be one of {CUTS}, got {self.cut!r}")
        if Path(self.out).suffix.lower() not in SUFFIXES:
            raise ValueError(f"--out must end in {' or '.join(SUFFIXES)}, got {self.out}")
        if self.stride < 0:
            raise ValueError(f"stride must be >= 0, got {self.stride}")
        if not self.shards:
            raise ValueError("no shards given")
        if self.windows is None and self.skip_bad:
            raise ValueError("--skip-bad applies to the rows of --windows only")
        if self.windows is not None and (self.stride or self.split is not None or self.cut != "protocol"):
            raise ValueError("--windows names its windows itself: give neither --stride nor --split with it, nor --cut training")


@dataclass
class PredictResult:
    """``skipped``: the bad rows of ``windows`` left out with ``skip_bad``, by line."""

    out: Path
    windows: int
    obs_len: int
    horizon: int
    skipped: list["BadRow"] = field(default_factory=list)


@dataclass(frozen=True)
class WindowRow:
    """One row of a ``--windows`` file: ``line`` (1-based) and the window it names."""

    line: int
    clip: str
    ped_id: str
    current_frame: int


@dataclass(frozen=True)
class BadRow:
    line: int
    reason: str


def _check_row(row) -> dict:
    """``row`` (a parsed JSON value) if it is a row of :data:`WINDOW_KEYS`, or ValueError with the reason."""
    if not isinstance(row, dict):
        raise ValueError(f"expected a JSON object with keys {', '.join(WINDOW_KEYS)}, got {type(row).__name__}")
    missing = [k for k in WINDOW_KEYS if k not in row]
    other = sorted(k for k in row if k not in WINDOW_KEYS)
    if missing or other:
        raise ValueError(f"expected exactly the keys {', '.join(WINDOW_KEYS)}"
                         + (f"; missing {', '.join(missing)}" if missing else "")
                         + (f"; unexpected {', '.join(repr(k[:40]) for k in other[:5])}" if other else ""))
    for k in ("clip", "ped_id"):
        if not isinstance(row[k], str) or not row[k]:
            raise ValueError(f"{k} must be a non-empty string (the dataset's own id), got {_short(row[k])}")
    frame = row["current_frame"]
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise ValueError(f"current_frame must be an integer frame number, got {_short(frame)}")
    return row


def _short(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def read_window_rows(path: Path) -> tuple[list[WindowRow], list[BadRow]]:
    """The rows of a ``--windows`` file in order, and its malformed rows (line, reason); blank lines are
    not rows. Each line is read by :func:`pipeline.userinput.read_json_lines` (bounded length and nesting)."""
    rows, bad = [], []
    try:
        for line, value in read_json_lines(path):
            if isinstance(value, InputError):
                bad.append(BadRow(line, value.reason))
                continue
            try:
                r = _check_row(value)
            except ValueError as e:
                bad.append(BadRow(line, str(e)))
                continue
            rows.append(WindowRow(line, r["clip"], r["ped_id"], r["current_frame"]))
    except InputError as e:
        raise ValueError(str(e)) from None
    return rows, bad


def _ranges(tracks: list[ShardTrack]) -> str:
    return ", ".join(f"{int(t.segment.frames[0])}-{int(t.segment.frames[-1])}" for t in tracks)


def listed_windows(index: ShardIndex, rows: list[WindowRow], spec: WindowSpec) -> tuple[Windows, list[BadRow]]:
    """The window of every row (in order, duplicates included) from the shards of ``index``, and the rows
    that name no window there (line, reason). Only the named pedestrians' shards are read."""
    peds: dict[str, set[str]] = {}
    for h in index:
        peds.setdefault(h.clip, set()).add(h.ped_id)
    wanted = {(r.clip, r.ped_id) for r in rows}
    segments: dict[tuple[str, str], list[ShardTrack]] = {}
    for t in read_tracks([h for h in index if (h.clip, h.ped_id) in wanted]):
        segments.setdefault((t.header.clip, t.header.ped_id), []).append(t)
    for ts in segments.values():
        ts.sort(key=lambda t: int(t.segment.frames[0]) if len(t.segment.frames) else 0)
    m = spec.obs_len
    cols, headers, bad = WindowColumns(), {}, []
    for r in rows:
        if r.clip not in peds:
            bad.append(BadRow(r.line, f"no clip {r.clip!r} in the shards"))
            continue
        if r.ped_id not in peds[r.clip]:
            bad.append(BadRow(r.line, f"no pedestrian {r.ped_id!r} in clip {r.clip!r} in the shards"))
            continue
        ts = segments[(r.clip, r.ped_id)]
        track = next((t for t in ts if len(t.segment.frames)
                      and int(t.segment.frames[0]) <= r.current_frame <= int(t.segment.frames[-1])), None)
        if track is None:
            bad.append(BadRow(r.line, f"frame {r.current_frame} is not annotated for pedestrian {r.ped_id!r} of clip "
                                      f"{r.clip!r} (annotated frames: {_ranges(ts)})"))
            continue
        i = r.current_frame - int(track.segment.frames[0])  # a segment's frame numbers are consecutive
        if i + 1 < m:
            bad.append(BadRow(r.line, f"too little history: pedestrian {r.ped_id!r} of clip {r.clip!r} has {i + 1} "
                                      f"contiguous annotated frame(s) up to frame {r.current_frame} (its segment "
                                      f"starts at frame {int(track.segment.frames[0])}); the model observes {m}"))
            continue
        cols.add(track, i - m + 1, spec)
        headers[str(track.header.path)] = track.header
    return cols.stack(spec, dropped=0, headers=headers), bad


def collect_shards(paths: tuple[Path, ...]) -> list[Path]:
    """Every shard named or under a named folder, once, sorted."""
    found: set[Path] = set()
    for p in map(Path, paths):
        if p.is_dir():
            found.update(list_shards(p))
        elif p.is_file():
            found.add(p)
        else:
            raise ValueError(f"{p}: no such shard or folder")
    if not found:
        raise ValueError(f"no shards (*.h5) in {', '.join(map(str, paths))}")
    return sorted(found)


def write_predictions(path: Path, windows: Windows, out: MethodOutput, *, meta: dict) -> None:
    """Write predictions keyed by clip, pedestrian and frame (format by the suffix of ``path``)."""
    m = windows.spec.obs_len
    keys = {
        "clip": list(windows.clip), "ped_id": list(windows.ped_id),
        "obs_first_frame": windows.first_frame.astype(np.int64),
        "current_frame": (windows.first_frame + m - 1).astype(np.int64),
        "first_future_frame": (windows.first_frame + m).astype(np.int64),
    }
    boxes = np.asarray(out.boxes, dtype=np.float64)
    prob = np.asarray(out.crossing_prob, dtype=np.float64)
    with atomic_path(path) as tmp:
        if Path(path).suffix.lower() == ".h5":
            with h5py.File(tmp, "w") as f:
                text = h5py.string_dtype()
                for k in ("clip", "ped_id"):
                    f.create_dataset(k, data=np.array(keys[k], dtype=object), dtype=text)
                for k in ("obs_first_frame", "current_frame", "first_future_frame"):
                    f.create_dataset(k, data=keys[k])
                f.create_dataset("boxes", data=boxes)
                f.create_dataset("crossing_prob", data=prob)
                for k, v in meta.items():
                    f.attrs[k] = v
        else:
            with open(tmp, "w", encoding="utf-8") as fh:
                for i in range(len(windows)):
                    row = {"clip": keys["clip"][i], "ped_id": keys["ped_id"][i],
                           **{k: int(keys[k][i]) for k in ("obs_first_frame", "current_frame", "first_future_frame")},
                           "boxes": boxes[i].round(3).tolist(), "box_format": BOX_FORMAT,
                           "crossing_prob": prob[i].round(6).tolist()}
                    fh.write(json.dumps(row) + "\n")


def window_spec(train_config: TrainConfig, horizon: int, *, cut: str, stride: int = 0) -> WindowSpec:
    """The windows ``ptinet predict`` cuts for a checkpoint of ``train_config``: its ``obs_len`` and
    ``horizon``, the rest from its protocol (``cut="protocol"``, as :func:`model.windows.protocols.window_sets`)
    or its training windows (``"training"``); ``stride`` > 0 overrides the stride
    (:meth:`model.windows.protocols.Protocol.predict_spec`)."""
    if cut not in CUTS:
        raise ValueError(f"cut must be one of {CUTS}, got {cut!r}")
    return get_protocol(train_config.protocol).predict_spec(train_config, horizon, cut=cut, stride=stride)


def run_predict(config: PredictConfig) -> PredictResult:
    """Predict every selected window with the checkpoint and write the file."""
    set_threads(config.threads)
    shards = collect_shards(config.shards)
    ckpt = load_checkpoint(Path(config.checkpoint))
    model, train_config = model_from_checkpoint(ckpt)
    model.to(model_device(config.device))
    index = index_shards(shards)
    fps = index.fps()
    horizon = int(ckpt.get("horizon") or horizon_frames(train_config.horizon_s, fps))
    spec = window_spec(train_config, horizon, cut=config.cut, stride=config.stride)
    skipped: list[BadRow] = []
    if config.windows is None:
        windows = cut_windows(read_tracks(index), spec, scheme=config.split_scheme if config.split else None,
                              split=config.split)
    else:
        windows, skipped = _windows_of_file(config, index, spec)
    out = _predict_with_progress(model, train_config, windows, horizon=horizon, batch_size=config.batch_size,
                                 progress=config.progress)
    meta = {"checkpoint": portable_path(config.checkpoint), "checkpoint_sha256": sha256_file(Path(config.checkpoint)),
            "obs_len": spec.obs_len, "horizon": horizon, "fps": fps, "stride": spec.stride, "cut": config.cut,
            "drop_crossing_in_obs": spec.drop_crossing_in_obs, "behavioural_only": spec.behavioural_only,
            "units": "boxes [x1, y1, x2, y2] in original-image pixels; crossing_prob per future step"}
    if config.windows is not None:
        meta.update(windows_file=portable_path(config.windows), skipped_rows=len(skipped))
        for k in ("stride", "cut", "drop_crossing_in_obs", "behavioural_only"):
            del meta[k]
    write_predictions(config.out, windows, out, meta=meta)
    return PredictResult(out=Path(config.out), windows=len(windows), obs_len=spec.obs_len, horizon=horizon,
                         skipped=skipped)


def _predict_with_progress(model, train_config, windows: Windows, *, horizon: int, batch_size: int,
                           progress: bool) -> MethodOutput:
    """``predict_windows`` over ``windows`` a few batches at a time, with a bar counting windows
    (deterministic decoding: the result does not depend on how the windows are grouped)."""
    step = batch_size * 4
    boxes, prob = [], []
    with tqdm(total=len(windows), desc="predict", unit="window", disable=not progress, leave=False,
              file=sys.stderr) as bar:
        for start in range(0, len(windows), step):
            part = windows.subset(np.arange(start, min(start + step, len(windows))))
            p = predict_windows(model, train_config, part, horizon=horizon, batch_size=batch_size)
            boxes.append(p.boxes)
            prob.append(p.crossing_prob)
            bar.update(len(part))
    if not boxes:
        return MethodOutput(boxes=np.zeros((0, horizon, 4)), crossing_prob=np.zeros((0, horizon)))
    return MethodOutput(boxes=np.concatenate(boxes), crossing_prob=np.concatenate(prob))


def _windows_of_file(config: PredictConfig, index: ShardIndex, spec: WindowSpec) -> tuple[Windows, list[BadRow]]:
    """The windows of ``config.windows`` and its bad rows by line; a bad row is a ValueError unless ``skip_bad``."""
    rows, bad = read_window_rows(config.windows)
    windows, unknown = listed_windows(index, rows, spec)
    bad = sorted(bad + unknown, key=lambda b: b.line)
    if bad and not config.skip_bad:
        more = f" (and {len(bad) - 1} more bad row(s))" if len(bad) > 1 else ""
        raise ValueError(f"{config.windows} line {bad[0].line}: {bad[0].reason}{more}; "
                         "--skip-bad predicts the good rows and lists the bad")
    if not len(windows):
        raise ValueError(f"{config.windows}: no window to predict"
                         + (f" ({len(bad)} bad row(s), first at line {bad[0].line}: {bad[0].reason})" if bad else
                            " (the file has no rows)"))
    return windows, bad
