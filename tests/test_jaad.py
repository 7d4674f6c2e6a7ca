"""JAAD parser against the real annotations (counts from docs/DATASETS.md)."""
from collections import Counter

import numpy as np
import pytest

import data_manifest
from pipeline import jaad


@pytest.fixture(scope="module")
def real_segments(jaad_all_segments):
    """The behavioural pedestrians' segments: what parse_clip gives without all_pedestrians."""
    return [s for s in jaad_all_segments if s.label == jaad.BEHAVIOURAL_LABEL]


def test_real_counts(jaad_root, real_segments):
    m = data_manifest.load("jaad")
    assert len(jaad.list_clips(jaad_root)) == 346
    peds = {(s.clip, s.ped_id) for s in real_segments}
    assert len(peds) == 686
    per_split = Counter(m.split_of(c, "default") for c, _ in peds)
    assert (per_split["train"], per_split["val"], per_split["test"], per_split["none"]) == (324, 48, 276, 38)
    assert all(s.behavioural and s.label == "pedestrian" for s in real_segments)
    for clip in ("video_0001", "video_0100", "video_0300"):  # without all_pedestrians: the behavioural ones alone
        direct = jaad.parse_clip(jaad_root, clip, m)
        assert [s.key for s in direct] == [s.key for s in real_segments if s.clip == clip]
        assert all(s.behavioural and s.label == "pedestrian" for s in direct)


def test_real_intention_counts(real_segments):
    by_ped = {(s.clip, s.ped_id): s.intention for s in real_segments}
    vals = np.array(list(by_ped.values()))
    assert (vals == 1).sum() == 495 and (vals == 0).sum() == 91 and np.isnan(vals).sum() == 100


def test_real_segments_are_contiguous_and_labelled(real_segments):
    for s in real_segments:
        assert np.all(np.diff(s.frames) == 1)
        assert np.all(s.boxes[:, 2] > s.boxes[:, 0]) and np.all(s.boxes[:, 3] > s.boxes[:, 1])
        assert set(np.unique(s.crossing)) <= {0, 1}
        # behavioural pedestrians carry every behaviour label (no unknown codes)
        assert (s.groups["behaviour"] >= 0).all()
    # some tracks have gaps, so there are more segments than pedestrians
    assert len(real_segments) > len({(s.clip, s.ped_id) for s in real_segments})


def test_real_image_sizes_match_manifest(real_segments):
    m = data_manifest.load("jaad")
    exceptions = m.facts["image_size_exceptions"]
    for s in real_segments:
        assert s.image_size == tuple(exceptions.get(s.clip, m.image_size))


def test_real_split_files_agree_with_manifest(jaad_root):
    jaad.check_split_lists(jaad_root, data_manifest.load("jaad"))
    lists = jaad.read_split_lists(jaad_root)
    assert {k: len(v) for k, v in lists.items()} == {"all_videos": 346, "default": 323, "high_visibility": 333}


def test_all_pedestrians_adds_bystanders_with_unknown_codes(jaad_root):
    m = data_manifest.load("jaad")
    segs = jaad.parse_clip(jaad_root, "video_0001", m, all_pedestrians=True)
    by = [s for s in segs if not s.behavioural]
    assert by and all(s.label == "ped" for s in by)
    for s in by:
        assert (s.crossing == -1).all() and (s.groups["behaviour"] == -1).all() and np.isnan(s.intention)
