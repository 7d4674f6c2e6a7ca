"""Window cutting from shards."""
import math

import numpy as np
import pytest

from model.windows.cut import WindowSpec, horizon_frames, load_windows, onset_windows
from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def write(tmp_path, ped, t, crossing_from=None, split="train", behavioural=True, segment=0, frames_from=100,
          x_from=0):
    x = np.arange(x_from, x_from + t, dtype=np.float32)
    cross = np.zeros(t, np.int8)
    if crossing_from is not None:
        cross[crossing_from:] = 1
    seg = TrackSegment(
        dataset="jaad", clip=f"clip_{ped}", ped_id=ped, segment=segment, label="pedestrian", behavioural=behavioural,
        fps=30.0, image_size=(1920, 1080), frames=np.arange(frames_from, frames_from + t, dtype=np.int32),
        boxes=np.stack([x, x, x + 10, x + 20], 1), occlusion=np.zeros(t, np.int8), crossing=cross,
        groups={g: np.zeros((t, 2), np.float32) for g in PER_FRAME_GROUPS}, attributes=np.ones(3, np.float32),
        intention=math.nan, splits={"default": split},
    )
    p = tmp_path / schema.shard_relpath("jaad", seg.clip, ped, segment)
    schema.write_shard(p, seg, columns={}, manifest_version=1)
    return p


def test_starts_follow_protocol_formula():
    assert list(WindowSpec(obs_len=16, horizon=15, stride=16).starts(63)) == [0, 16, 32]
    assert list(WindowSpec(obs_len=15, horizon=45, stride=7, min_track_len=61).starts(60)) == []
    assert list(WindowSpec(obs_len=15, horizon=45, stride=7, min_track_len=61).starts(74)) == [0, 7, 14]
    with pytest.raises(ValueError, match="stride"):
        WindowSpec(stride=0)


def test_horizon_frames():
    assert [horizon_frames(s, 30) for s in (0.5, 1.0, 1.5)] == [15, 30, 45]
    assert [horizon_frames(s, 10) for s in (0.5, 1.0, 1.5)] == [5, 10, 15]
    with pytest.raises(ValueError):
        horizon_frames(0.25, 10)


def test_load_windows_contents_split_and_crossing_drop(tmp_path):
    a = write(tmp_path, "a", 70)
    b = write(tmp_path, "b", 70, crossing_from=20)  # second observation [16, 32) contains crossing
    write(tmp_path, "c", 70, split="test")
    write(tmp_path, "d", 70, behavioural=False)
    spec = WindowSpec(obs_len=16, horizon=15, stride=16)
    w = load_windows(sorted(tmp_path.rglob("*.h5")), spec, scheme="default", split="train")
    assert len(w) == 3 + 1 and w.dropped_crossing_in_obs == 2
    i = w.clip.index("clip_a")
    np.testing.assert_array_equal(w.obs_boxes[i, :, 0], np.arange(16))
    np.testing.assert_array_equal(w.future_boxes[i, :, 0], np.arange(16, 31))
    assert w.first_frame[i] == 100 and w.shard[i] == str(a)
    assert w.groups["scene"].shape == (4, 16, 2) and w.attributes.shape == (4, 3)
    assert str(b) in w.shard and w.future_crossing[w.shard.index(str(b))].max() == 1
    # order does not change the index hash; a different window set does
    assert w.index_hash() == w.subset(np.arange(len(w))[::-1]).index_hash()
    assert w.index_hash() != w.subset([0, 1]).index_hash()


def test_multi_horizon_windows_pad_the_missing_future(tmp_path):
    a = write(tmp_path, "a", 60)  # 16 observed + 44 future frames: one frame short of a 45-frame horizon
    assert len(load_windows([a], WindowSpec(obs_len=16, horizon=45, stride=8))) == 0
    w = load_windows([a], WindowSpec(obs_len=16, horizon=45, stride=8, min_horizon=15))
    assert list(w.start) == [0, 8, 16, 24]  # while 15 future frames remain: starts <= 60 - 16 - 15
    assert w.future_boxes.shape == (4, 45, 4)
    known = np.isfinite(w.future_boxes).all(axis=2).sum(axis=1)
    assert list(known) == [44, 36, 28, 20]
    assert np.all(w.future_crossing[1, 36:] == -1) and np.all(w.future_crossing[1, :36] == 0)
    np.testing.assert_array_equal(w.future_boxes[1, :36, 0], np.arange(24, 60))
    with pytest.raises(ValueError, match="min_horizon"):
        WindowSpec(horizon=15, min_horizon=30)


def test_join_gaps_cuts_a_pedestrians_segments_as_one_track_in_track_order(tmp_path):
    # 40 frames (100-139), a gap, 30 frames (200-229): 70 boxes in track order, x running on across the gap
    second = write(tmp_path, "a", 30, segment=1, frames_from=200, x_from=40)
    first = write(tmp_path, "a", 40, segment=0, frames_from=100)
    write(tmp_path, "b", 50, segment=0)
    spec = WindowSpec(obs_len=15, horizon=45, stride=7, min_track_len=61, drop_crossing_in_obs=False)
    shards = sorted(tmp_path.rglob("*.h5"))
    assert len(load_windows(shards, spec)) == 0  # every segment is shorter than 61 frames
    w = load_windows(shards, WindowSpec(**{**spec.__dict__, "join_gaps": True}))
    assert list(w.first_frame) == [100, 107]  # starts 0, 7 of the 70-frame track; b stays too short
    np.testing.assert_array_equal(w.obs_boxes[1, :, 0], np.arange(7, 22))
    np.testing.assert_array_equal(w.future_boxes[0, :, 0], np.arange(15, 60))  # straddles the gap at index 40
    assert w.shard == [str(first), str(first)] and list(w.start) == [0, 7]
    w = load_windows(shards, WindowSpec(obs_len=16, horizon=5, stride=24, join_gaps=True))
    a = [i for i, p in enumerate(w.ped_id) if p == "a"]  # starts 0, 24, 48: the last one in the second shard
    assert [int(w.first_frame[i]) for i in a] == [100, 124, 200 + 48 - 40]
    assert [(w.shard[i], int(w.start[i])) for i in a] == [(str(first), 0), (str(first), 24), (str(second), 8)]


def test_onset_windows_stand_still_through_the_observation_and_move_in_the_future():
    from types import SimpleNamespace

    still = np.tile([100.0, 200.0, 150.0, 300.0], (4, 1))
    walking = still + np.arange(4)[:, None] * [3.0, 0.0, 3.0, 0.0]
    obs = np.stack([still, still, walking, still])
    future = np.stack([still + [[0, 0, 0, 0], [2, 0, 2, 0], [4, 0, 4, 0], [6, 0, 6, 0]],  # starts: onset
                       still,  # waits on: no step
                       walking + 12.0,  # walking already: not its first step
                       np.concatenate([still[:2] + [5, 0, 5, 0], np.full((2, 4), np.nan)])])  # moves, then ends
    got = onset_windows(SimpleNamespace(obs_boxes=obs, future_boxes=future))
    assert got.tolist() == [True, False, False, True]
