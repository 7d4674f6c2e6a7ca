"""Tiny shards for the model tests, written in code with :func:`pipeline.schema.write_shard`.

Each track walks along a straight line or a gentle curve, its crossing label
turns on late in the track (so the first observation is never crossing), and
its context codes are random but within the manifest's vocabularies. Frames
(random uint8) and flow (a smooth field) are added on request.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import data_manifest
from pipeline.record import PER_FRAME_GROUPS, TrackSegment
from pipeline.schema import FRAME_HEIGHT, FRAME_WIDTH, adding_flow, shard_relpath, write_shard

FLOW_META = {"method": "farneback", "model": "", "weights_sha256": "", "params": {"test": 1}}


def _codes(rng, cols, t):
    out = np.zeros((t, len(cols)), np.float32)
    for j, c in enumerate(cols):
        out[:, j] = rng.integers(-1, c.width, size=t) if c.categorical else rng.normal(3.0, 1.0, size=t)
    return out


def make_segment(rng, manifest, *, clip: str, ped: str, length: int, split: str, curve: float = 0.0) -> TrackSegment:
    w, h = manifest.image_size
    t = np.arange(length, dtype=np.float32)
    x0, y0 = rng.uniform(100, w - 600), rng.uniform(300, h - 400)
    vx, vy = rng.uniform(-4, 4), rng.uniform(-1, 1)
    cx = x0 + vx * t + curve * t**2
    cy = y0 + vy * t
    bw, bh = 50 + 0.2 * t, 120 + 0.5 * t
    boxes = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1).astype(np.float32)
    crossing = (t >= length * 0.6).astype(np.int8)
    groups = {g: _codes(rng, manifest.group(g), length) for g in PER_FRAME_GROUPS}
    attrs = _codes(rng, manifest.group("attributes"), 1)[0]
    attrs[attrs < 0] = 0
    return TrackSegment(
        dataset=manifest.dataset, clip=clip, ped_id=ped, segment=0, label="pedestrian", behavioural=True,
        fps=manifest.fps, image_size=(w, h), frames=np.arange(10, 10 + length, dtype=np.int32), boxes=boxes,
        occlusion=np.zeros(length, np.int8), crossing=crossing, groups=groups, attributes=attrs,
        intention=1.0, splits={name: split for name in manifest.split_schemes},
    )


def make_shards(root: Path, *, tracks: int = 4, length: int = 61, val: int = 1, frames: bool = False,
                flow: bool = False, seed: int = 0, dataset: str = "jaad") -> list[Path]:
    """``tracks`` shards under ``root`` (the last ``val`` of them in the val split of every scheme)."""
    manifest = data_manifest.load(dataset)
    rng = np.random.default_rng(seed)
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    paths = []
    for i in range(tracks):
        split = "val" if i >= tracks - val else "train"
        seg = make_segment(rng, manifest, clip=f"video_{i + 1:04d}", ped=f"0_{i}_{i}b", length=length, split=split,
                           curve=0.02 * (i % 2))
        path = Path(root) / shard_relpath(seg.dataset, seg.clip, seg.ped_id, seg.segment)
        img = rng.integers(0, 256, size=(length, FRAME_HEIGHT, FRAME_WIDTH, 3), dtype=np.uint8) if frames else None
        write_shard(path, seg, columns=columns, manifest_version=manifest.version, frames=img)
        if flow:
            yy, xx = np.mgrid[0:FRAME_HEIGHT, 0:FRAME_WIDTH].astype(np.float32)
            with adding_flow(path, meta=FLOW_META) as put:
                for k in range(1, length):
                    put(k, np.stack([np.sin(xx / 40 + k) * 2, np.cos(yy / 30 - k) * math.pi]))
        paths.append(path)
    return paths


# (clip, ped_id, split, JAAD crossing attribute, crossing_point): crossers cross at frame 160 (index 150)
PCPA_TRACKS = (("video_0001", "0_1_1b", "train", 1.0, 10 + 150), ("video_0002", "0_2_2b", "train", 0.0, -1),
               ("video_0003", "0_3_3b", "train", 0.0, -1), ("video_0004", "0_4_4b", "val", 1.0, 10 + 150))


def make_pcpa_shards(root: Path, *, tracks=PCPA_TRACKS, length: int = 200, seed: int = 3) -> list[Path]:
    """Behavioural tracks with the attributes the PCPA benchmark reads (``crossing`` and ``crossing_point``)."""
    from dataclasses import replace

    manifest = data_manifest.load("jaad")
    rng = np.random.default_rng(seed)
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    paths = []
    for clip, ped, split, intention, crossing_point in tracks:
        seg = replace(make_segment(rng, manifest, clip=clip, ped=ped, length=length, split=split),
                      intention=intention, crossing_point=crossing_point)
        path = Path(root) / shard_relpath(seg.dataset, seg.clip, seg.ped_id, 0)
        write_shard(path, seg, columns=columns, manifest_version=manifest.version)
        paths.append(path)
    return paths
