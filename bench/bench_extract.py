"""Extraction throughput: 1920x1080 MP4 clips -> 240x420 frame shards, with ``pipeline.extract.run_extract``.

The clips are the built-in sample (``pipeline.sample``) at full JAAD size.
Each run starts from an empty output folder. "video frames/s" counts the
clips' frames (each decoded once); "shard frames/s" counts frames stored in
shards (a frame shared by several tracks is stored once per track). Two
reference rows show where the time goes: decoding alone and decoding plus
resizing (``pipeline.video.iter_frames``), no shard writing.
Run: ``python bench/bench_extract.py [--clips 4] [--frames 150]``. Prints a table; asserts nothing.
"""
from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from pathlib import Path

import click
import cv2

from pipeline import jaad
from pipeline.extract import ExtractConfig, run_extract
from pipeline.sample import SampleConfig, write_sample
from pipeline.schema import list_shards
from pipeline.video import iter_frames


def _best(repeat: int, fn) -> float:
    """Fastest of ``repeat`` timed calls, in seconds."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _decode_only(root: Path, clips: list[str]) -> int:
    n = 0
    for clip in clips:
        cap = cv2.VideoCapture(str(jaad.video_path(root, clip)))
        while cap.grab():
            cap.retrieve()
            n += 1
        cap.release()
    return n


def _decode_resize(root: Path, clips: list[str], frames: int) -> int:
    return sum(1 for clip in clips for _ in iter_frames(jaad.video_path(root, clip), range(frames)))


@click.command()
@click.option("--clips", type=click.IntRange(min=1), default=4, show_default=True, help="Sample clips.")
@click.option("--frames", type=click.IntRange(min=48), default=150, show_default=True, help="Frames per clip.")
@click.option("--repeat", type=click.IntRange(min=1), default=3, show_default=True,
              help="Runs of each row; the table shows the fastest (the machine is shared).")
@click.option("--seed", type=int, default=0, show_default=True)
def main(clips, frames, repeat, seed):
    """Time run_extract on 1920x1080 sample clips with 1 and 2 jobs; print a table."""
    with tempfile.TemporaryDirectory(prefix="bench_extract.") as tmp:
        work = Path(tmp)
        root = write_sample(SampleConfig(out=work / "JAAD", clips=clips, frames=frames, seed=seed))
        names = jaad.list_clips(root)
        video_frames = clips * frames
        rows = []  # (run, seconds, shard frames, shards, bytes)
        n = _decode_only(root, names)
        if n != video_frames:
            raise RuntimeError(f"decoded {n} frames, expected {video_frames}")
        rows.append(("decode only (cv2.VideoCapture, 1920x1080)",
                     _best(repeat, lambda: _decode_only(root, names)), None, None, None))
        rows.append(("decode + resize to 240x420 RGB (iter_frames)",
                     _best(repeat, lambda: _decode_resize(root, names, frames)), None, None, None))
        for label, jobs, everyone in (("run_extract, jobs=1", 1, False), ("run_extract, jobs=2 (loky)", 2, False),
                                      ("run_extract, jobs=1, --all-pedestrians", 1, True)):
            seconds = math.inf
            for r in range(repeat):
                out = work / f"shards_{jobs}_{everyone}_{r}"  # a fresh folder: nothing to resume
                config = ExtractConfig(dataset="jaad", root=root, out=out, jobs=jobs, all_pedestrians=everyone,
                                       verbose=False)
                t0 = time.perf_counter()
                result = run_extract(config)
                seconds = min(seconds, time.perf_counter() - t0)
                if not result.ok:
                    raise RuntimeError(result.summary())
            shards = list_shards(out)
            rows.append((label, seconds, sum(u.frames for u in result.done), len(shards),
                         sum(p.stat().st_size for p in shards)))

    print(f"# extraction of {clips} sample clips x {frames} frames, 1920x1080 mp4v -> 240x420 uint8 shards "
          f"(pipeline.extract.run_extract); fastest of {repeat} runs; 2-core CPU shared with other work "
          f"(load average {os.getloadavg()[0]:.1f} at the end), no GPU")
    header = (f"| {'run':<44} | {'wall s':>7} | {'video frames/s':>14} | {'shard frames/s':>14} | {'shards':>6} "
              f"| {'frames stored':>13} | {'KiB/stored frame':>16} |")
    print(header)
    print("|" + "|".join("-" * len(c) for c in header.split("|")[1:-1]) + "|")
    for label, seconds, stored, shards, size in rows:
        sfps = f"{stored / seconds:.1f}" if stored else ""
        kib = f"{size / stored / 1024:.1f}" if stored else ""
        print(f"| {label:<44} | {seconds:>7.2f} | {video_frames / seconds:>14.1f} | {sfps:>14} | "
              f"{'' if shards is None else shards:>6} | {'' if stored is None else stored:>13} | {kib:>16} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
