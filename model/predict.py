"""The predict stage: a checkpoint's boxes and crossing probabilities for every window, to a file.

Windows are cut as the checkpoint was trained (its ``obs_len`` and horizon;
stride ``obs_len`` unless given). Each window is keyed by clip, pedestrian id
and frame numbers: ``obs_first_frame`` (first observed), ``current_frame``
(last observed) and ``first_future_frame``; the prediction covers frames
``first_future_frame .. first_future_frame + horizon - 1``. Boxes are
``[x1, y1, x2, y2]`` in original-image pixels.

Output by suffix: ``.h5`` (datasets ``clip``, ``ped_id``, ``obs_first_frame``,
``current_frame``, ``first_future_frame`` (N,), ``boxes`` (N, n, 4) float64,
``crossing_prob`` (N, n) float64; attributes ``checkpoint``,
``checkpoint_sha256``, ``obs_len``, ``horizon``, ``fps``) or ``.jsonl`` (one
object per window with the same keys). Written to a temporary name, then renamed.
Entry point: :func:`run_predict`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from pipeline.atomic import atomic_path
from pipeline.device import resolve_device
from pipeline.resume import sha256_file
from pipeline.schema import list_shards
from pipeline.shard_index import index_shards, read_tracks

from .checkpoint import load_checkpoint, model_from_checkpoint
from .evaluate import MethodOutput, portable_path
from .infer import predict_windows
from .windows import WindowSpec, Windows, cut_windows, horizon_frames

SUFFIXES = (".h5", ".jsonl")


@dataclass(frozen=True)
class PredictConfig:
    """``shards``: folders of shards and/or shard files. ``stride`` 0 means the checkpoint's ``obs_len``.
    ``split`` None predicts every window; else only those in ``split`` of ``split_scheme``."""

    checkpoint: Path
    shards: tuple[Path, ...]
    out: Path
    stride: int = 0
    split: str | None = None
    split_scheme: str = "default"
    batch_size: int = 256
    device: str = "cpu"

    def __post_init__(self):
        resolve_device(self.device)
        if Path(self.out).suffix.lower() not in SUFFIXES:
            raise ValueError(f"--out must end in {' or '.join(SUFFIXES)}, got {self.out}")
        if self.stride < 0:
            raise ValueError(f"stride must be >= 0, got {self.stride}")
        if not self.shards:
            raise ValueError("no shards given")


@dataclass
class PredictResult:
    out: Path
    windows: int
    obs_len: int
    horizon: int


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
                           "boxes": boxes[i].round(3).tolist(), "crossing_prob": prob[i].round(6).tolist()}
                    fh.write(json.dumps(row) + "\n")


def run_predict(config: PredictConfig) -> PredictResult:
    """Predict every selected window with the checkpoint and write the file."""
    shards = collect_shards(config.shards)
    ckpt = load_checkpoint(Path(config.checkpoint))
    model, train_config = model_from_checkpoint(ckpt)
    model.to(resolve_device(config.device))
    index = index_shards(shards)
    fps = index.fps()
    horizon = int(ckpt.get("horizon") or horizon_frames(train_config.horizon_s, fps))
    spec = WindowSpec(obs_len=train_config.obs_len, horizon=horizon, stride=config.stride or train_config.obs_len,
                      drop_crossing_in_obs=train_config.drop_crossing_in_obs)
    windows = cut_windows(read_tracks(index), spec, scheme=config.split_scheme if config.split else None,
                          split=config.split)
    p = predict_windows(model, train_config, windows, horizon=horizon, batch_size=config.batch_size)
    out = MethodOutput(boxes=p.boxes, crossing_prob=p.crossing_prob)
    meta = {"checkpoint": portable_path(config.checkpoint), "checkpoint_sha256": sha256_file(Path(config.checkpoint)),
            "obs_len": spec.obs_len, "horizon": horizon, "fps": fps, "stride": spec.stride,
            "units": "boxes [x1, y1, x2, y2] in original-image pixels; crossing_prob per future step"}
    write_predictions(config.out, windows, out, meta=meta)
    return PredictResult(out=Path(config.out), windows=len(windows), obs_len=spec.obs_len, horizon=horizon)
