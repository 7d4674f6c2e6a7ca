"""pipeline/atomic.py: every kind of output lands whole with a normal mode, or not at all.

Each writer below is run twice: once normally (the file appears with the mode a
plain open() gives, and no temporary is left), and once with the final rename
failing (the file that was there keeps its bytes, and no temporary is left). A
writer that bypassed :func:`pipeline.atomic.atomic_path` would fail the second.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

import data_manifest
from model.network.checkpoint import CheckpointWriteError, save_checkpoint
from model.evaluation.evaluate import MethodOutput
from model.serving.predict import write_predictions
from model.evaluation.render import plot_training_curves, write_mp4, write_png
from model.windows.cut import WindowSpec, load_windows
from model_shards import make_segment, make_shards
from pipeline import atomic
from pipeline.atomic import atomic_path, write_json_atomic, write_text_atomic
from pipeline.record import PER_FRAME_GROUPS
from pipeline.sample import SampleConfig, plan_clip, write_video
from pipeline.schema import write_shard


@pytest.fixture(autouse=True)
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _shard(path: Path) -> None:
    manifest = data_manifest.load("jaad")
    seg = make_segment(np.random.default_rng(0), manifest, clip="video_0001", ped="0_1_1b", length=20, split="train")
    write_shard(path, seg, columns={g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")},
                manifest_version=manifest.version)


def _curves(path: Path) -> None:
    log = path.with_name("metrics.jsonl")
    log.write_text("".join(json.dumps({"epoch": e, "train_loss": 1.0 / e}) + "\n" for e in (1, 2)))
    plot_training_curves(log, path)


def _predictions(path: Path) -> None:
    shards = make_shards(path.parent / f"shards_{path.suffix[1:]}", tracks=2, length=40, val=0)
    w = load_windows(shards, WindowSpec(obs_len=8, horizon=8, stride=8))
    write_predictions(path, w, MethodOutput(boxes=np.zeros((len(w), 8, 4)), crossing_prob=np.zeros((len(w), 8))),
                      meta={"checkpoint": "x"})


def _sample_video(path: Path) -> None:
    write_video(path, plan_clip(SampleConfig(out=path.parent, clips=1, frames=61, width=320, height=180),
                                "video_0001", 0))


WRITERS = {
    "record.json": lambda p: write_json_atomic(p, {"a": 1}),
    "report.md": lambda p: write_text_atomic(p, "# report\n"),
    "best.pt": lambda p: save_checkpoint(p, {"model": {"w": torch.zeros(2)}}),
    "shard.h5": _shard,
    "window.png": lambda p: write_png(p, np.zeros((8, 8, 3), np.uint8)),
    "window.mp4": lambda p: write_mp4(p, [np.zeros((16, 16, 3), np.uint8)] * 3, fps=30.0),
    "curves.png": _curves,
    "predictions.h5": _predictions,
    "predictions.jsonl": _predictions,
    "video_0001.mp4": _sample_video,
}


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob(".*tmp*"))


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_output_appears_with_a_normal_mode(tmp_path, name):
    path = tmp_path / name
    WRITERS[name](path)
    assert path.stat().st_size > 0
    assert path.stat().st_mode & 0o777 == 0o644
    assert temporaries(tmp_path) == []


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_a_failed_write_leaves_the_old_file(tmp_path, name, monkeypatch):
    path = tmp_path / name
    path.write_bytes(b"old")

    def refuse(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", refuse)
    with pytest.raises((OSError, CheckpointWriteError)):
        WRITERS[name](path)
    assert path.read_bytes() == b"old"
    assert temporaries(tmp_path) == []


def test_an_exception_in_the_block_publishes_nothing(tmp_path):
    path = tmp_path / "out.txt"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert not path.exists() and temporaries(tmp_path) == []


def test_the_mode_follows_the_umask(tmp_path):
    os.umask(0o077)
    write_text_atomic(tmp_path / "private.txt", "x")
    assert (tmp_path / "private.txt").stat().st_mode & 0o777 == 0o600


def test_image_temporaries_end_as_their_target(tmp_path):
    with atomic_path(tmp_path / "a.png", suffix=".tmp.png") as tmp:
        assert tmp.name.startswith(".a.png.") and tmp.name.endswith(".tmp.png")
        tmp.write_bytes(b"x")
