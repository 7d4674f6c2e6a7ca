"""model/windows/pcpa.py: the PCPA benchmark's samples, on tracks written in code and on the real JAAD annotations."""
from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

import data_manifest
from model.windows import pcpa
from model.windows.cut import WindowSpec, cut_windows
from model_shards import make_segment
from pipeline.record import PER_FRAME_GROUPS
from pipeline.schema import ShardError, shard_relpath, write_shard
from pipeline.shard_index import index_shards, read_tracks

MANIFEST = data_manifest.load("jaad")


def write(root, *, ped, length, crossing_point, behavioural=True, intention=1.0, split="test", frames_from=10,
          segment=0):
    seg = make_segment(np.random.default_rng(segment), MANIFEST, clip="video_0001", ped=ped, length=length, split=split)
    seg = replace(seg, behavioural=behavioural, label="pedestrian" if behavioural else "ped", intention=intention,
                  crossing_point=crossing_point, frames=np.arange(frames_from, frames_from + length, dtype=np.int32),
                  segment=segment)
    path = root / shard_relpath("jaad", seg.clip, seg.ped_id, segment)
    write_shard(path, seg, columns={g: list(MANIFEST.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")},
                manifest_version=MANIFEST.version)
    return path


def samples(root, *, behavioural_only=True, published=True):
    return pcpa.cut_samples(read_tracks(index_shards(root)), dataset="jaad", behavioural_only=behavioural_only,
                            scheme="default", split="test", published=published)


def test_training_samples_can_also_end_earlier_before_the_event_or_lie_closer():
    assert pcpa.sample_starts(151, "jaad", max_time_to_event=90) == range(151 - 16 - 90, 151 - 16 - 30 + 1, 3)
    assert pcpa.sample_starts(100, "jaad", max_time_to_event=90).start == 0  # no start before the track's first frame
    assert pcpa.sample_starts(151, "jaad") == pcpa.sample_starts(151, "jaad", max_time_to_event=60)
    assert pcpa.sample_starts(151, "jaad", stride=1) == range(151 - 16 - 60, 151 - 16 - 30 + 1)  # every frame
    assert pcpa.sample_starts(151, "jaad", stride=0) == pcpa.sample_starts(151, "jaad")  # 0: the benchmark's step


def test_samples_end_30_to_60_frames_before_the_crossing_point(tmp_path):
    write(tmp_path, ped="0_1_1b", length=200, crossing_point=10 + 150)  # the event is index 150: n = 151
    w = samples(tmp_path)
    assert list(w.start) == list(range(151 - 16 - 60, 151 - 16 - 30 + 1, 3))  # overlap 0.8: every 3 frames
    event = 150
    assert all(30 <= event + 1 - (s + 16) <= 60 for s in w.start)
    assert (w.future_crossing == 1).all() and w.future_crossing.shape == (len(w), pcpa.HORIZON)


def test_without_a_crossing_point_the_track_ends_two_frames_early_and_bystanders_join_all(tmp_path):
    write(tmp_path, ped="0_1_2b", length=100, crossing_point=-1, intention=0.0)
    write(tmp_path, ped="0_1_3", length=100, crossing_point=-1, behavioural=False, intention=float("nan"))
    beh, everyone = samples(tmp_path), samples(tmp_path, behavioural_only=False)
    assert list(beh.start) == list(range(98 - 76, 98 - 46 + 1, 3)) and (beh.future_crossing == 0).all()
    assert len(everyone) == 2 * len(beh) and sorted(set(everyone.ped_id)) == ["0_1_2b", "0_1_3"]


def test_the_benchmark_skips_tracks_shorter_than_76_frames_up_to_the_event_and_gives_the_rest_11(tmp_path):
    write(tmp_path, ped="0_1_4b", length=100, crossing_point=10 + 74)  # n = 75 = 16 + 60 - 1
    write(tmp_path, ped="0_1_5b", length=100, crossing_point=10 + 75)  # n = 76
    w = samples(tmp_path)
    assert "0_1_4b" not in w.ped_id and list(w.start) == list(range(0, 76 - 46 + 1, 3)) and len(w) == 11
    assert pcpa.MIN_TRACK_LEN == 76 and pcpa.min_track_len(15) == 75  # obs_length + time_to_event[1]


def test_pcpa_short_keeps_the_observations_of_short_tracks_that_start_in_the_track(tmp_path):
    write(tmp_path, ped="0_1_4b", length=60, crossing_point=10 + 59)  # n = 60: starts -16..-2+... only >= 0 kept
    assert list(samples(tmp_path, published=False).start) == list(range(0, 60 - 16 - 30 + 1, 3))
    assert len(samples(tmp_path)) == 0  # not the benchmark's: 60 < 76
    write(tmp_path, ped="0_1_5b", length=40, crossing_point=10 + 39)  # n = 40 < 46: no observation ends early enough
    assert "0_1_5b" not in samples(tmp_path, published=False).ped_id


def test_a_track_is_read_across_its_gaps_in_track_order(tmp_path):
    # frames 10-59, a gap, then 100-159 with the event at frame 140: 50 + 41 = 91 frames up to the event
    write(tmp_path, ped="0_1_8b", length=50, crossing_point=140, frames_from=10, segment=0)
    write(tmp_path, ped="0_1_8b", length=60, crossing_point=140, frames_from=100, segment=1)
    w, starts = samples(tmp_path), range(91 - 76, 91 - 46 + 1, 3)
    assert list(w.first_frame) == [10 + s if s < 50 else 100 + s - 50 for s in starts]
    assert any(s < 50 < s + 16 for s in starts)  # some observations straddle the gap
    # each sample's frames and flow are read from the shard holding its first observed frame
    assert [(Path(p).name, int(k)) for p, k in zip(w.shard, w.start)] == [
        ("0_1_8b_s0.h5", s) if s < 50 else ("0_1_8b_s1.h5", s - 50) for s in starts]
    short = samples(tmp_path, published=False)  # the segment holding the event alone: 41 frames, none
    assert len(short) == 0


def test_a_shard_without_the_crossing_point_is_named(tmp_path):
    path = write(tmp_path, ped="0_1_6b", length=100, crossing_point=50)
    with h5py.File(path, "r+") as f:  # as a shard written before the attribute existed
        del f.attrs["crossing_point"]
    with pytest.raises(ShardError, match="no crossing_point attribute.*rerun `ptinet-prep extract`"):
        samples(tmp_path)


def test_other_protocols_are_unchanged_by_the_attribute(tmp_path):
    write(tmp_path, ped="0_1_7b", length=80, crossing_point=50)
    assert len(cut_windows(read_tracks(index_shards(tmp_path)), WindowSpec(obs_len=16, horizon=45, stride=16))) == 2


def test_real_jaad_pedestrians_per_split_are_the_benchmarks(jaad_all_segments):
    beh = pcpa.pedestrians(jaad_all_segments, behavioural_only=True, scheme="default")
    everyone = pcpa.pedestrians(jaad_all_segments, behavioural_only=False, scheme="default")
    assert (beh["train"], beh["val"], beh["test"]) == (324, 48, 276)
    assert (everyone["train"], everyone["val"], everyone["test"]) == (1355, 202, 1023)


def test_real_jaad_crossing_points_are_annotated_frames(jaad_all_segments):
    by_ped = {}
    for s in jaad_all_segments:
        by_ped.setdefault((s.clip, s.ped_id), []).append(s)
    points = Counter()
    for segs in by_ped.values():
        cp = segs[0].crossing_point
        if not segs[0].behavioural:
            assert cp == -1
        elif cp != -1:
            points["in a segment" if any(cp in s.frames for s in segs) else "elsewhere"] += 1
    assert points["elsewhere"] == 0 and points["in a segment"] > 300


def test_the_observation_length_is_a_parameter_as_in_the_benchmarks_code(tmp_path):
    write(tmp_path, ped="0_1_1b", length=200, crossing_point=10 + 150)  # n = 151
    w = pcpa.cut_samples(read_tracks(index_shards(tmp_path)), dataset="jaad", behavioural_only=True,
                         scheme="default", split="test", obs_len=15)
    # the code's step, int((1 - 0.8) * 15), is 2 in floating point (1 - 0.8 = 0.19999999999999996)
    assert list(w.start) == list(range(151 - 15 - 60, 151 - 15 - 30 + 1, 2))
    assert w.obs_boxes.shape[1] == 15 and w.spec.obs_len == 15
    assert pcpa.step("jaad", 15) == 2 and pcpa.step("jaad", 16) == 3 and pcpa.step("pie", 15) == 6


# ../shared/docs/PROTOCOLS.md: the counts the benchmark's own code gives, samples (crossing)
REAL_COUNTS = {"JAAD_all": {"train": (8613, 1760), "val": (1265, 176), "test": (6732, 1177)},
               "JAAD_beh": {"train": (2134, 1760), "val": (242, 176), "test": (1881, 1177)}}


def check_real_counts(tracks, splits):
    for subset, behavioural_only in pcpa.SUBSETS.items():
        for split in splits:
            w = pcpa.cut_samples(tracks, dataset="jaad", behavioural_only=behavioural_only, scheme="default", split=split)
            assert (len(w), int((w.future_crossing[:, 0] == 1).sum())) == REAL_COUNTS[subset][split], (subset, split)
            assert set(Counter(zip(w.clip, w.ped_id)).values()) == {11}, (subset, split)  # 11 per kept track


def test_real_jaad_test_samples_are_the_benchmarks(jaad_all_tracks):
    check_real_counts(jaad_all_tracks, ("test",))


@pytest.mark.slow
def test_real_jaad_train_and_val_samples_are_the_benchmarks(jaad_all_tracks):
    check_real_counts(jaad_all_tracks, ("train", "val"))


def test_real_jaad_pcpa_short_samples_are_the_earlier_cut(jaad_all_tracks):
    w = pcpa.cut_samples(jaad_all_tracks, dataset="jaad", behavioural_only=False, scheme="default", split="test",
                         published=False)
    assert (len(w), int((w.future_crossing[:, 0] == 1).sum())) == (7559, 1325)
