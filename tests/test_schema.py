"""Shard schema: write-then-read round trips, verification, safe names."""
import math

import h5py
import numpy as np
import pytest

from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def make_segment(t=20, **kw) -> TrackSegment:
    rng = np.random.default_rng(0)
    x = np.linspace(100, 200, t, dtype=np.float32)
    boxes = np.stack([x, x * 0 + 300, x + 40, x * 0 + 400], 1)
    args = dict(
        dataset="jaad", clip="video_0001", ped_id="0_1_3b", segment=0, label="pedestrian", behavioural=True,
        fps=30.0, image_size=(1920, 1080), frames=np.arange(5, 5 + t, dtype=np.int32), boxes=boxes,
        occlusion=np.zeros(t, np.int8), crossing=(np.arange(t) > t // 2).astype(np.int8),
        groups={g: rng.integers(0, 3, (t, 3)).astype(np.float32) for g in PER_FRAME_GROUPS},
        attributes=np.array([1, 2, math.nan], np.float32), intention=1.0, splits={"default": "train"},
    )
    args.update(kw)
    return TrackSegment(**args)


def write(tmp_path, seg, frames=None):
    p = tmp_path / schema.shard_relpath(seg.dataset, seg.clip, seg.ped_id, seg.segment)
    schema.write_shard(p, seg, columns={"behaviour": ["a", "b", "c"]}, manifest_version=1, frames=frames)
    return p


def test_round_trip_annotations(tmp_path):
    seg = make_segment()
    p = write(tmp_path, seg)
    back = schema.read_record(p)
    for name in ("frames", "boxes", "occlusion", "crossing", "attributes"):
        np.testing.assert_array_equal(getattr(back, name), getattr(seg, name))
    for g in PER_FRAME_GROUPS:
        np.testing.assert_array_equal(back.groups[g], seg.groups[g])
    assert (back.clip, back.ped_id, back.image_size, back.splits, back.intention) == (
        seg.clip, seg.ped_id, seg.image_size, seg.splits, seg.intention)
    schema.verify_shard(p)
    with h5py.File(p) as f:
        assert f.attrs["schema_version"] == schema.SCHEMA_VERSION
        assert f.attrs["frames_note"] == "no frames" and "frames" not in f
        assert f["boxes"].dtype == np.float32 and f["crossing"].dtype == np.int8


def test_round_trip_frames(tmp_path):
    seg = make_segment(t=4)
    frames = np.random.default_rng(1).integers(0, 255, (4, 240, 420, 3), dtype=np.uint8)
    p = write(tmp_path, seg, frames)
    with schema.open_shard(p) as f:
        np.testing.assert_array_equal(f["frames"][()], frames)
        assert f["frames"].chunks == schema.FRAME_CHUNK
    with pytest.raises(ValueError, match="expected"):
        write(tmp_path, seg, frames[:, :100])


def test_verify_detects_corruption(tmp_path):
    p = write(tmp_path, make_segment())
    with h5py.File(p, "r+") as f:
        f["boxes"][0, 0] = 0.0
    with pytest.raises(schema.ShardError, match="checksum mismatch"):
        schema.verify_shard(p)
    p.write_bytes(p.read_bytes()[:500])
    with pytest.raises(schema.ShardError, match=str(p.name)):
        schema.verify_shard(p)


def test_failed_write_leaves_nothing_under_final_name(tmp_path):
    seg = make_segment()
    p = tmp_path / "x.h5"
    with pytest.raises(RuntimeError):
        with schema.atomic_shard(p) as f:
            f.create_dataset("boxes", data=seg.boxes)
            raise RuntimeError("killed")
    assert not p.exists() and list(tmp_path.iterdir()) == []


def test_foreign_hdf5_is_refused(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f["x"] = 1
    with pytest.raises(schema.ShardError, match="not a ptinet shard"):
        schema.read_record(p)


@pytest.mark.parametrize("bad", ["../../etc", "a/b", "x\x00y", "..", "/abs"])
def test_ids_cannot_escape_the_output_folder(tmp_path, bad):
    try:
        rel = schema.shard_relpath("jaad", bad, bad, 0)
    except ValueError:
        return
    target = (tmp_path / rel).resolve()
    assert str(target).startswith(str(tmp_path.resolve()))
    assert "\x00" not in str(rel)


def test_round_trip_visual_inputs_and_version_1_still_reads(tmp_path):
    seg = make_segment(t=4)
    p = write(tmp_path, seg)
    rng = np.random.default_rng(2)
    crop = rng.integers(0, 255, (4, schema.CROP_SIZE, schema.CROP_SIZE, 3), dtype=np.uint8)
    stats = rng.normal(size=(4, len(schema.FLOW_STATS_COLUMNS))).astype(np.float32)
    schema.write_visual(p, crop=crop, flow_stats=stats, meta={"version": 1})
    schema.verify_shard(p)
    with schema.open_shard(p) as f:
        np.testing.assert_array_equal(f["crop"][()], crop)
        np.testing.assert_array_equal(f["flow_stats"][()], stats)
        assert f["crop"].dtype == np.uint8 and f["flow_stats"].dtype == np.float32
        assert f.attrs["visual_meta"] == '{"version": 1}' and f.attrs["schema_version"] == 2 == schema.SCHEMA_VERSION
    schema.write_visual(p, crop=crop[::-1].copy(), flow_stats=None, meta={"version": 1})
    with schema.open_shard(p) as f:
        np.testing.assert_array_equal(f["crop"][()], crop[::-1])
        assert "flow_stats" not in f
    with pytest.raises(schema.ShardError, match=r"crop has shape \(4, 16, 16, 3\), expected \(4, 32, 32, 3\)"):
        schema.write_visual(p, crop=crop[:, :16, :16], flow_stats=None, meta={})
    with h5py.File(p, "r+") as f:
        f.attrs["schema_version"] = 1
        f.attrs["checksum"] = schema.content_checksum(f)
    schema.verify_shard(p)  # a version 1 shard is a version 2 shard without the visual inputs
    with h5py.File(p, "r+") as f:
        f.attrs["schema_version"] = 3
    with pytest.raises(schema.ShardError, match=r"schema version 3, this ptinet reads versions \[1, 2\]"):
        schema.read_record(p)


def test_adding_flow_drops_the_visual_inputs_made_from_the_old_flow(tmp_path):
    seg = make_segment(t=3)
    p = write(tmp_path, seg, np.zeros((3, 240, 420, 3), np.uint8))
    schema.write_visual(p, crop=np.zeros((3, 32, 32, 3), np.uint8),
                        flow_stats=np.zeros((3, len(schema.FLOW_STATS_COLUMNS)), np.float32), meta={"version": 1})
    with schema.adding_flow(p, meta={"method": "test"}) as put:
        put(1, np.ones((2, 240, 420), np.float32))
    with schema.open_shard(p) as f:
        assert "flow" in f and not {"crop", "flow_stats"} & set(f) and "visual_meta" not in f.attrs
