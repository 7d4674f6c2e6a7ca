"""The canonical track record: segment cutting and shape checks."""
import math

import numpy as np
import pytest

from pipeline.record import PER_FRAME_GROUPS, TrackRows, contiguous_runs, cut_segments


def rows(frames):
    r = TrackRows(ped_id="p1", label="pedestrian")
    for f in frames:
        r.frames.append(f)
        r.boxes.append([f, 0, f + 10, 20])
        r.occlusion.append(0)
        r.crossing.append(f % 2)
    return r


def cut(r):
    t = len(r.frames)
    return cut_segments(
        dataset="jaad", clip="c", rows=r, behavioural=True, fps=30.0, image_size=(100, 100),
        per_frame={g: np.arange(t, dtype=np.float32)[:, None] for g in PER_FRAME_GROUPS},
        attributes=np.zeros(2, np.float32), intention=math.nan, splits={"default": "train"},
    )


def test_contiguous_runs():
    assert contiguous_runs(np.array([], np.int32)) == []
    assert contiguous_runs(np.array([3, 4, 5, 9, 10, 12])) == [slice(0, 3), slice(3, 5), slice(5, 6)]


def test_gap_cuts_segments_and_keeps_rows_aligned():
    segs = cut(rows([5, 3, 4, 10, 11]))  # unsorted on purpose
    assert [s.frames.tolist() for s in segs] == [[3, 4, 5], [10, 11]]
    assert [s.segment for s in segs] == [0, 1]
    np.testing.assert_array_equal(segs[1].boxes[:, 0], [10, 11])
    np.testing.assert_array_equal(segs[0].crossing, [1, 0, 1])
    # the per-frame group rows follow their frames through the sort
    np.testing.assert_array_equal(segs[0].groups["scene"][:, 0], [1, 2, 0])


def test_duplicate_frame_is_an_error():
    with pytest.raises(ValueError, match="frame 4 more than once"):
        cut(rows([3, 4, 4, 5]))


def test_shape_mismatch_is_an_error():
    r = rows([1, 2, 3])
    r.boxes.pop()
    with pytest.raises(ValueError):
        cut(r)
