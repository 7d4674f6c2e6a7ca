"""Reading one 16-frame window of frames: shard versus PNG files, and the shard's chunking/compression.

Frames are realistic: a 1920x1080 sample clip (``pipeline.sample``) is encoded
to MP4, decoded again, and each decoded frame is written as a full-size PNG,
as a 240x420 PNG (``pipeline.video.resize_frame``) and into shards. Every
method reads the same random window starts and returns the same thing, a
(16, 240, 420, 3) RGB uint8 array:

* ``shard``: ``h5py.File(path, "r", rdcc_nbytes=0)`` (chunk cache off), then
  ``frames[s:s+16]``; "open+read" opens the file for every window, "kept open"
  reuses one handle (what the trainer's dataset does);
* ``png 240x420``: 16 x ``cv2.imread`` + BGR->RGB;
* ``png 1920x1080 + resize``: 16 x ``cv2.imread`` + ``cv2.resize`` (INTER_AREA)
  + BGR->RGB, as the original PTINet loader feeds itself from full frames.

The files are in the page cache (just written), so this measures decode and
library cost, not the disk. OpenCV runs with one thread, like one loader worker.
Run: ``python bench/bench_shard_io.py [--frames 64] [--windows 40]``. Prints a table; asserts nothing.
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import click
import cv2
import h5py
import numpy as np

import data_manifest
from pipeline import jaad, schema
from pipeline.sample import SampleConfig, write_sample
from pipeline.video import resize_frame

WINDOW = 16
VARIANTS = [  # (name, chunk frames, compression, compression level)
    ("none, 1-frame chunks", 1, None, None),
    ("none, 16-frame chunks", 16, None, None),
    ("lzf, 1-frame chunks", 1, "lzf", None),
    ("lzf, 16-frame chunks", 16, "lzf", None),
    ("gzip-1, 1-frame chunks", 1, "gzip", 1),
    ("gzip-1, 16-frame chunks", 16, "gzip", 1),
    ("gzip-4, 1-frame chunks", 1, "gzip", 4),
    ("gzip-4, 16-frame chunks", 16, "gzip", 4),
]


def decode_to_files(video: Path, work: Path) -> tuple[np.ndarray, list[Path], list[Path]]:
    """Decode ``video``; write each frame as full-size and 240x420 PNG; return (small RGB frames, full PNGs, small PNGs)."""
    cap = cv2.VideoCapture(str(video))
    small, full_png, small_png = [], [], []
    (work / "full").mkdir()
    (work / "small").mkdir()
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        i = len(small)
        rgb = resize_frame(bgr)
        full_png.append(work / "full" / f"{i:06d}.png")
        small_png.append(work / "small" / f"{i:06d}.png")
        cv2.imwrite(str(full_png[-1]), bgr)
        cv2.imwrite(str(small_png[-1]), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        small.append(rgb)
    cap.release()
    return np.stack(small), full_png, small_png


def write_variant(path: Path, frames: np.ndarray, chunk: int, compression, level) -> float:
    """Write a frames-only HDF5 file; return seconds per frame written."""
    t0 = time.perf_counter()
    with h5py.File(path, "w") as f:
        f.create_dataset("frames", data=frames, chunks=(chunk, *frames.shape[1:]), compression=compression,
                         compression_opts=level)
    return (time.perf_counter() - t0) / len(frames)


def time_windows(read, starts: list[int]) -> float:
    """Median seconds to read one window."""
    times = []
    for s in starts:
        t0 = time.perf_counter()
        out = read(s)
        times.append(time.perf_counter() - t0)
        if out.shape != (WINDOW, schema.FRAME_HEIGHT, schema.FRAME_WIDTH, 3) or out.dtype != np.uint8:
            raise RuntimeError(f"reader returned {out.shape} {out.dtype}")
    return statistics.median(times)


def shard_reader(path: Path, *, keep_open: bool):
    if keep_open:
        f = h5py.File(path, "r", rdcc_nbytes=0)
        return lambda s: f["frames"][s: s + WINDOW]

    def read(s):
        with h5py.File(path, "r", rdcc_nbytes=0) as g:
            return g["frames"][s: s + WINDOW]
    return read


def png_reader(files: list[Path], *, resize: bool):
    def read(s):
        out = []
        for p in files[s: s + WINDOW]:
            bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if resize:
                bgr = cv2.resize(bgr, (schema.FRAME_WIDTH, schema.FRAME_HEIGHT), interpolation=cv2.INTER_AREA)
            out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        return np.stack(out)
    return read


@click.command()
@click.option("--frames", type=click.IntRange(min=WINDOW + 1), default=64, show_default=True,
              help="Frames in the clip and the shard.")
@click.option("--windows", type=click.IntRange(min=1), default=40, show_default=True,
              help="Windows timed per method (a quarter of them for full-size PNG, which is slow).")
@click.option("--seed", type=int, default=0, show_default=True)
def main(frames, windows, seed):
    """Time one 16-frame window read from a shard and from PNG files; print a table."""
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory(prefix="bench_shard_io.") as tmp:
        work = Path(tmp)
        root = write_sample(SampleConfig(out=work / "JAAD", clips=1, frames=frames, seed=seed))
        clip = jaad.list_clips(root)[0]
        small, full_png, small_png = decode_to_files(jaad.video_path(root, clip), work)
        manifest = data_manifest.load("jaad")
        seg = max(jaad.parse_clip(root, clip, manifest), key=len)  # a full-length track
        n = len(seg)
        columns = {g: list(manifest.column_names(g)) for g in data_manifest.GROUPS}
        shard = work / "track.h5"
        t0 = time.perf_counter()
        schema.write_shard(shard, seg, columns=columns, manifest_version=manifest.version,
                           frames=small[seg.frames[0]: seg.frames[0] + n])
        shard_write = (time.perf_counter() - t0) / n
        starts = rng.integers(0, n - WINDOW + 1, windows).tolist()
        few = starts[: max(windows // 4, 1)]

        rows = []  # (method, s/window, bytes/frame, write s/frame)
        t_full = time_windows(png_reader(full_png, resize=True), few)
        t_small = time_windows(png_reader(small_png, resize=False), starts)
        rows.append(("png 1920x1080 + resize", t_full, sum(p.stat().st_size for p in full_png) / len(full_png), None))
        rows.append(("png 240x420", t_small, sum(p.stat().st_size for p in small_png) / len(small_png), None))
        chosen = f"chunk {schema.FRAME_CHUNK[0]}, compression {schema.FRAME_COMPRESSION}"
        rows.append((f"shard from write_shard ({chosen}), open+read",
                     time_windows(shard_reader(shard, keep_open=False), starts), shard.stat().st_size / n, shard_write))
        rows.append(("  same, kept open", time_windows(shard_reader(shard, keep_open=True), starts), None, None))
        aligned = [s - s % WINDOW for s in starts if s - s % WINDOW + WINDOW <= n]
        for name, chunk, comp, level in VARIANTS:
            path = work / f"variant_{chunk}_{comp}_{level}.h5"
            w = write_variant(path, small[:n], chunk, comp, level)
            size = path.stat().st_size / n
            rows.append((f"{name}, open+read", time_windows(shard_reader(path, keep_open=False), starts), size, w))
            if chunk == WINDOW:
                rows.append((f"{name}, open+read, windows on chunk starts",
                             time_windows(shard_reader(path, keep_open=False), aligned), None, None))

    print(f"# one {WINDOW}-frame window of 240x420 RGB frames; median of {windows} windows "
          f"({len(few)} for full-size PNG); {n}-frame track from a rendered 1920x1080 sample clip "
          f"(MP4-decoded); page cache warm; OpenCV 1 thread; 2-core CPU shared with other work "
          f"(load average {os.getloadavg()[0]:.1f} at the end), no GPU")
    header = f"| {'method':<70} | {'ms/window':>9} | {'KiB/frame':>9} | {'write ms/frame':>14} | {'x full PNG':>10} | {'x 240x420 PNG':>13} |"
    print(header)
    print("|" + "|".join("-" * (len(c)) for c in header.split("|")[1:-1]) + "|")
    for name, t, size, w in rows:
        kib = f"{size / 1024:.1f}" if size is not None else ""
        wms = f"{w * 1e3:.2f}" if w is not None else ""
        print(f"| {name:<70} | {t * 1e3:>9.2f} | {kib:>9} | {wms:>14} | {t_full / t:>10.1f} | {t_small / t:>13.1f} |")
    print("(write ms/frame of write_shard includes its checksum and fsync; the variants write the frames alone)")
    t_shard = rows[2][1]
    ok_full, ok_small = t_full / t_shard >= 50, t_small / t_shard >= 5
    print(f"goal: shard read >= 50x faster than full-size PNG + resize ({t_full / t_shard:.0f}x: "
          f"{'met' if ok_full else 'NOT met'}) and >= 5x faster than 240x420 PNG ({t_small / t_shard:.1f}x: "
          f"{'met' if ok_small else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
