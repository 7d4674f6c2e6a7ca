"""The built-in sample: parses as JAAD, agrees with the manifest, and its videos show its boxes."""
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import data_manifest
from pipeline import jaad
from pipeline.sample import (
    GROUP_LABEL, INFO_FILE, PALETTE, SampleConfig, describe, pick_clips, plan_clip, render_background, write_sample,
)

SMALL = dict(clips=3, frames=64, width=640, height=360)


@pytest.fixture(scope="module")
def manifest():
    return data_manifest.load("jaad")


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    config = SampleConfig(out=tmp_path_factory.mktemp("sample") / "JAAD", seed=3, **SMALL)
    return config, write_sample(config)


def _annotation_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.suffix in (".xml", ".txt")}


def test_every_clip_parses_into_the_written_tracks(sample, manifest):
    config, root = sample
    clips = jaad.list_clips(root)
    assert len(clips) == config.clips
    all_segments = []
    for index, clip in enumerate(pick_clips(manifest, config.clips)):
        plan = plan_clip(config, clip, index)
        segs = jaad.parse_clip(root, clip, manifest, all_pedestrians=True)
        all_segments += segs
        for tr in plan.tracks:
            if tr.label == GROUP_LABEL:
                assert not any(s.ped_id == tr.ped_id for s in segs)
                continue
            mine = sorted((s for s in segs if s.ped_id == tr.ped_id), key=lambda s: s.segment)
            assert np.array_equal(np.concatenate([s.frames for s in mine]), tr.frames)
            assert np.array_equal(np.concatenate([s.boxes for s in mine]), tr.boxes.astype(np.float32))
            assert np.array_equal(np.concatenate([s.crossing for s in mine]) == 1, tr.crossing)
            assert all(s.image_size == (config.width, config.height) for s in mine)
    behavioural = [s for s in all_segments if s.behavioural]
    assert any(s.crossing.any() for s in behavioural) and any(not s.crossing.any() for s in behavioural)
    assert {s.intention for s in behavioural if s.intention == s.intention} == {0.0, 1.0}
    assert any(np.isnan(s.intention) for s in behavioural)
    assert (np.concatenate([s.groups["behaviour"] for s in behavioural]) >= 0).all()


def test_a_gap_cuts_a_track_into_two_segments(sample, manifest):
    config, root = sample
    clip = pick_clips(manifest, config.clips)[0]
    segs = jaad.parse_clip(root, clip, manifest)
    by_ped = {}
    for s in segs:
        by_ped.setdefault(s.ped_id, []).append(s)
    gapped = [p for p, ss in by_ped.items() if len(ss) == 2]
    assert len(gapped) == 1
    a, b = sorted(by_ped[gapped[0]], key=lambda s: s.segment)
    assert b.frames[0] > a.frames[-1] + 1


def test_crossing_frames_move_laterally(sample, manifest):
    config, root = sample
    for clip in jaad.list_clips(root):
        for s in jaad.parse_clip(root, clip, manifest):
            if s.crossing.any():
                on_road = s.boxes[s.crossing == 1]
                cx = (on_road[:, 0] + on_road[:, 2]) / 2
                assert np.ptp(cx) > 0.1 * config.width  # crosses a good part of the road
                assert np.ptp(on_road[:, 3]) == 0  # at one depth: lateral motion


def test_split_files_agree_with_manifest(sample, manifest):
    config, root = sample
    jaad.check_split_lists(root, manifest)
    lists = jaad.read_split_lists(root)
    assert set(lists) == {"default", "all_videos", "high_visibility"}
    assert set(lists["default"].values()) == {"train", "val", "test"}
    for clip, split in lists["default"].items():
        assert manifest.split_of(clip, "ptinet70") == split


def test_videos_have_the_annotated_frame_count_and_size(sample):
    config, root = sample
    for clip in jaad.list_clips(root):
        cap = cv2.VideoCapture(str(jaad.video_path(root, clip)))
        n = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            assert frame.shape == (config.height, config.width, 3)
            n += 1
        cap.release()
        assert n == config.frames


def _patch(img, x, y, r=2):
    return img[y - r: y + r + 1, x - r: x + r + 1].reshape(-1, 3).astype(float).mean(0)


def test_figures_are_where_their_boxes_say(sample, manifest):
    """Boxes as parsed from the written XML against pixels decoded from the written MP4."""
    config, root = sample
    clip = pick_clips(manifest, 1)[0]
    plan = plan_clip(config, clip, 0)
    colour = {tr.ped_id: tr.colour for tr in plan.tracks}
    background = render_background(plan)
    cap = cv2.VideoCapture(str(jaad.video_path(root, clip)))
    frames = [cap.read()[1] for _ in range(config.frames)]
    cap.release()
    segments = jaad.parse_clip(root, clip, manifest, all_pedestrians=True)
    checked = 0
    for f in (4, config.frames // 2, config.frames - 4):
        everyone = [tr.boxes[list(tr.frames).index(f)] for tr in plan.tracks if f in tr.frames]  # groups too
        for s in segments:
            if f not in s.frames:
                continue
            i = list(s.frames).index(f)
            x1, y1, x2, y2 = s.boxes[i].astype(int)
            others = [b for b in everyone if not np.array_equal(b, s.boxes[i])]
            clear = all(b[2] < x1 - 10 or b[0] > x2 + 10 or b[3] < y1 - 10 or b[1] > y2 + 10 for b in others)
            if s.occlusion[i] != 0 or not clear or x2 - x1 < 12 or x1 < 8:
                continue
            cx, cy = (x1 + x2) // 2, (y1 + y2) // 2
            inside = _patch(frames[f], cx, cy, r=1)
            assert np.abs(inside - _patch(background, cx, cy, r=1)).sum() > 60
            # the torso has the track's colour, not another palette colour
            assert np.argmin([np.abs(inside - np.array(c)).sum() for c in PALETTE]) == PALETTE.index(colour[s.ped_id])
            for x in (x1 - 5, x2 + 4):  # x2 is exclusive
                if 2 <= x < config.width - 2:
                    assert np.abs(_patch(frames[f], x, cy) - _patch(background, x, cy)).sum() < 30
            checked += 1
    assert checked >= 4


def test_same_seed_same_bytes_other_seed_other_boxes(tmp_path, sample):
    config, root = sample
    again = write_sample(SampleConfig(out=tmp_path / "again", seed=config.seed, **SMALL))
    other = write_sample(SampleConfig(out=tmp_path / "other", seed=config.seed + 1, **SMALL))
    ref = _annotation_bytes(root)
    assert _annotation_bytes(again) == ref
    diff = _annotation_bytes(other)
    assert diff.keys() == ref.keys()
    assert any(diff[k] != ref[k] for k in ref if k.startswith("annotations/"))


def test_refuses_a_folder_that_is_not_a_sample(tmp_path):
    (tmp_path / "mine.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not empty"):
        write_sample(SampleConfig(out=tmp_path, **SMALL))
    assert (tmp_path / "mine.txt").read_text() == "keep me"


def test_rewriting_with_fewer_clips_removes_the_old_ones(tmp_path):
    root = write_sample(SampleConfig(out=tmp_path / "s", clips=3, frames=48, width=320, height=180))
    write_sample(SampleConfig(out=root, clips=1, frames=48, width=320, height=180))
    assert len(jaad.list_clips(root)) == 1
    assert len(list((root / "JAAD_clips").glob("*.mp4"))) == 1
    assert (root / INFO_FILE).exists() and "1 clips" in describe(root)


@pytest.mark.parametrize("bad, message", [
    (dict(clips=0), "clips must be >= 1"),
    (dict(frames=10), "frames must be >= 48"),
    (dict(width=641), "even and at least"),
    (dict(clips=10_000), "at most"),
])
def test_bad_config_is_a_clear_error(tmp_path, bad, message):
    with pytest.raises(ValueError, match=message):
        write_sample(SampleConfig(out=tmp_path, **{**SMALL, **bad}))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), index=st.integers(0, 5), frames=st.integers(48, 400),
       width=st.integers(80, 1000).map(lambda v: 2 * v), height=st.integers(45, 600).map(lambda v: 2 * v))
def test_every_plan_has_valid_boxes_inside_the_frame(seed, index, frames, width, height):
    config = SampleConfig(out=Path("unused"), frames=frames, width=width, height=height, seed=seed)
    plan = plan_clip(config, "video_0001", index)
    for tr in plan.tracks:
        b = tr.boxes
        assert (b[:, 2] > b[:, 0]).all() and (b[:, 3] > b[:, 1]).all(), tr.ped_id
        assert (b[:, :2] >= 0).all() and (b[:, 2] <= width).all() and (b[:, 3] <= height).all(), tr.ped_id
        assert len(tr.occlusion) == len(tr.frames) and np.all(np.diff(tr.frames) >= 1)
    crosser = plan.tracks[0]
    assert crosser.crossing.any() and not crosser.crossing[0] and crosser.attributes["crossing"] == "1"


def test_signal_cue_precedes_every_start_and_only_the_pixels_show_it():
    from pipeline.sample import (SIGNAL_COLOUR, SIGNAL_LEAD, SampleConfig, plan_clip, render_background, render_frame,
                                 sign_area)

    config = SampleConfig(out=Path("unused"), frames=150, width=320, height=180, visual_cue="signal")
    starts = waits = 0
    for index in range(4):
        plan = plan_clip(config, f"video_{index + 1:04d}", index)
        background = render_background(plan)
        assert len(plan.tracks) == 6
        for tr in plan.tracks:
            moved = np.flatnonzero(np.any(tr.boxes != tr.boxes[0], axis=1))
            assert not tr.looking.any()  # no annotated precursor
            if not len(moved):
                waits += 1
                assert not tr.signal.any() and not tr.walking.any()
                continue
            starts += 1
            go = int(np.flatnonzero(tr.walking)[0])
            assert go <= moved[0] <= go + 1 and not tr.walking[:go].any()
            up = np.flatnonzero(tr.signal)
            assert up[0] == max(go - SIGNAL_LEAD, 0) and up[-1] == go - 1 and len(up) == go - up[0]  # down at the step
            t = int(np.flatnonzero(tr.signal)[0])
            x1, y1, x2, y2 = sign_area(tr.boxes[t])
            top = render_frame(plan, t, background)[y1:y2, x1:x2].reshape(-1, 3)
            assert (top == SIGNAL_COLOUR).all(axis=1).mean() > 0.5  # the sign is drawn (unless covered)
    assert starts >= 6 and waits >= 6
    with pytest.raises(ValueError, match="visual_cue must be one of"):
        SampleConfig(out=Path("x"), visual_cue="turn")


def test_no_waiting_pedestrians_crop_holds_another_ones_sign():
    """Else yellow in a crop would say that someone, not who, is about to cross: the crop of the visual stage
    (CROP_CONTEXT box heights square, centred on the box) against the sign of every other figure (its box's
    top quarter), in every frame where the crop's own pedestrian waits with no sign."""
    from pipeline.sample import SampleConfig, plan_clip, sign_area
    from pipeline.visual import crop_square

    config = SampleConfig(out=Path("unused"), frames=150, width=320, height=180, visual_cue="signal")
    checked = 0
    for index in range(12):
        plan = plan_clip(config, f"video_{index + 1:04d}", index)
        for tr in plan.tracks:
            for i in np.flatnonzero(~tr.signal & ~tr.walking):
                left, top, side = crop_square(tr.boxes[i])
                for other in plan.tracks:
                    if other is tr or not other.signal[i]:
                        continue
                    sx1, sy1, sx2, sy2 = sign_area(other.boxes[i])
                    inside = sx2 > left and sx1 < left + side and sy2 > top and sy1 < top + side
                    assert not inside, f"{plan.clip} frame {i}: {other.ped_id}'s sign is in {tr.ped_id}'s crop"
                checked += 1
    assert checked > 3000


def test_visual_cue_is_checked():
    with pytest.raises(ValueError, match="visual_cue must be one of"):
        SampleConfig(out=Path("x"), visual_cue="turn")
