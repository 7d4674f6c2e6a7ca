"""TITAN parser on tiny clip CSVs and split files written in the documented format."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest

import data_manifest
from pipeline import titan
from pipeline.record import AnnotationError

HEADER = ["frames", "label", "obj_track_id", "top", "left", "height", "width", "attributes.Trunk Open",
          "attributes.Motion Status", "attributes.Doors Open", "attributes.Communicative",
          "attributes.Complex Contextual", "attributes.Atomic Actions", "attributes.Simple Context",
          "attributes.Transporting", "attributes.Age"]
CROSSING = "crossing a street at pedestrian crossing"
WAITING = "waiting to cross street"


def person_row(number, track, *, left=100.0, atomic="walking", simple=CROSSING, age="adult",
               communicative="none of the above", transporting="none of the above"):
    return [f"{number:06d}.png", "person", str(track), "400.0", str(left + number), "120.0", "50.0", "", "", "",
            communicative, "none of the above", atomic, simple, transporting, age]


def vehicle_row(number, track):
    return [f"{number:06d}.png", "vehicle_4wheeled", str(track), "300.0", "900.0", "200.0", "300.0",
            "closed", "moving", "closed", "", "", "", "", "", ""]


def write_titan_clip(root: Path, clip: str = "clip_1", *, rows=None, header=HEADER, splits=None) -> Path:
    """One clip CSV (default: person 1 in images 6..60 (10 frames), waiting for the first 4, standing at 30;
    person 2 at images 6..24 and 42..48 (a gap), running, child; one vehicle) and the split files."""
    if rows is None:
        rows = []
        for i, number in enumerate(range(6, 61, 6)):
            rows.append(person_row(number, 1, simple=WAITING if i < 4 else CROSSING,
                                   atomic="standing" if number == 30 else "walking",
                                   communicative="looking at phone" if i == 0 else "none of the above"))
            rows.append(vehicle_row(number, 7))
        rows += [person_row(n, 2, atomic="running", simple="walking on the road", age="child", left=800)
                 for n in (6, 12, 18, 24, 42, 48)]
    path = root / "dataset" / "titan_0_4" / f"{clip}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    for split, clips in (splits if splits is not None else {"train": [clip], "val": [], "test": []}).items():
        (root / "dataset" / f"{split}_set.txt").write_text("".join(c + "\n" for c in clips), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def manifest():
    return data_manifest.load("titan")


def by_key(segs):
    return {(s.ped_id, s.segment): s for s in segs}


def test_fixture_clip_segments(tmp_path, manifest):
    write_titan_clip(tmp_path)
    assert titan.list_clips(tmp_path) == ["clip_1"]
    segs = by_key(titan.parse_clip(tmp_path, "clip_1", manifest))
    assert sorted(segs) == [("1", 0), ("2", 0), ("2", 1)]
    one = segs[("1", 0)]
    assert one.frames.tolist() == list(range(1, 11))  # images 6..60 in steps of 6
    assert segs[("2", 0)].frames.tolist() == [1, 2, 3, 4] and segs[("2", 1)].frames.tolist() == [7, 8]
    np.testing.assert_allclose(one.boxes[0], [106, 400, 156, 520])  # x2 = left + width, y2 = top + height
    assert one.fps == 10 and one.image_size == (2704, 1520) and one.label == "person" and one.behavioural
    assert (one.occlusion == -1).all() and math.isnan(one.intention)
    for g in ("scene", "ego", "appearance"):
        assert one.groups[g].shape == (10, 0)
    assert one.groups["behaviour"].shape == (10, 4)
    assert one.splits == {"default": "train"}
    assert segs[("2", 0)].attributes.tolist() == [manifest.column("attributes", "age").encode("child")]


def test_simple_context_rule_is_the_default(tmp_path, manifest):
    write_titan_clip(tmp_path)
    segs = by_key(titan.parse_clip(tmp_path, "clip_1", manifest))
    assert segs[("1", 0)].crossing.tolist() == [0] * 4 + [1] * 6
    assert (segs[("2", 0)].crossing == 0).all()  # walking on the road is not crossing


def test_ptinet_rule_counts_walking_and_running(tmp_path, manifest):
    write_titan_clip(tmp_path)
    segs = by_key(titan.parse_clip(tmp_path, "clip_1", manifest, crossing_rule="ptinet"))
    assert segs[("1", 0)].crossing.tolist() == [1, 1, 1, 1, 0, 1, 1, 1, 1, 1]  # standing at image 30
    assert (segs[("2", 0)].crossing == 1).all()
    with pytest.raises(ValueError, match="unknown TITAN crossing_rule 'paper'"):
        titan.parse_clip(tmp_path, "clip_1", manifest, crossing_rule="paper")


def test_behaviour_codes_and_alias(tmp_path, manifest):
    write_titan_clip(tmp_path)
    one = by_key(titan.parse_clip(tmp_path, "clip_1", manifest))[("1", 0)]
    names = manifest.column_names("behaviour")
    atomic = manifest.column("behaviour", "atomic_action")
    assert [atomic.decode(v) for v in one.groups["behaviour"][:, names.index("atomic_action")]] == (
        ["walking"] * 4 + ["standing"] + ["walking"] * 5)
    comm = manifest.column("behaviour", "communicative")
    assert comm.decode(one.groups["behaviour"][0, names.index("communicative")]) == "looking into phone"


def test_misspelled_communicative_header_is_accepted(tmp_path, manifest):
    header = [h.replace("Communicative", "Comunicative") for h in HEADER]
    write_titan_clip(tmp_path, header=header)
    assert len(titan.parse_clip(tmp_path, "clip_1", manifest)) == 3


def test_age_is_the_most_frequent_value_of_the_track(tmp_path, manifest):
    rows = [person_row(n, 5, age="senior over 65" if n == 6 else "adult") for n in (6, 12, 18)]
    write_titan_clip(tmp_path, rows=rows)
    (seg,) = titan.parse_clip(tmp_path, "clip_1", manifest)
    assert seg.attributes.tolist() == [manifest.column("attributes", "age").encode("adult")]


def test_split_lists_and_splits(tmp_path, manifest):
    write_titan_clip(tmp_path, "clip_3", splits={"train": ["clip_1"], "val": ["clip_2"], "test": ["clip_3"]})
    assert titan.read_split_lists(tmp_path) == {"default": {"clip_1": "train", "clip_2": "val", "clip_3": "test"}}
    (seg, *_) = titan.parse_clip(tmp_path, "clip_3", manifest)
    assert seg.splits == {"default": "test"}
    (tmp_path / "dataset" / "val_set.txt").write_text("clip_2\nclip_1\n", encoding="utf-8")
    with pytest.raises(AnnotationError, match="clip 'clip_1' is listed in both train and val"):
        titan.read_split_lists(tmp_path)
    (tmp_path / "dataset" / "val_set.txt").write_text("clip_2\nvideo 9\n", encoding="utf-8")
    with pytest.raises(AnnotationError, match="val_set.txt: line 2: 'video 9' is not a clip name"):
        titan.read_split_lists(tmp_path)


def test_clip_in_no_split_file_is_none(tmp_path, manifest):
    write_titan_clip(tmp_path, splits={"train": ["clip_2"], "val": [], "test": []})
    assert {s.splits["default"] for s in titan.parse_clip(tmp_path, "clip_1", manifest)} == {"none"}


def test_interface_paths(tmp_path, manifest):
    assert titan.video_path(tmp_path, "clip_4") == tmp_path / "dataset" / "images_anonymized" / "clip_4" / "images"
    assert titan.image_file(tmp_path, "clip_4", 1, manifest).name == "000006.png"
    names = [p.name for p in titan.annotation_files(tmp_path, "clip_4")]
    assert names == ["clip_4.csv", "train_set.txt", "val_set.txt", "test_set.txt"]
    for n in (10, 2, 1):
        write_titan_clip(tmp_path, f"clip_{n}")
    assert titan.list_clips(tmp_path) == ["clip_1", "clip_2", "clip_10"]  # by number, not as strings


@pytest.mark.parametrize(
    "row, expect",
    [
        (person_row(7, 3), r"row 2 track '3' frame '000007.png': frame number 7 is not a multiple of the frame step 6"),
        (person_row(6, 3, atomic="flying"), r"row 2 track '3' frame '000006.png': unknown value 'flying' for 'atomic_action'"),
        (person_row(6, 3, simple="dancing"), r"row 2 track '3' frame '000006.png': unknown value 'dancing' for 'attributes.Simple Context'"),
        (person_row(6, 3, age="teen"), r"row 2 track '3' frame '000006.png': unknown value 'teen' for 'age'"),
        (person_row(6, 3, transporting="juggling"), r"unknown value 'juggling' for 'transporting'"),
        (person_row(6, 3)[:5] + ["-50.0"] + person_row(6, 3)[6:], r"frame '000006.png': box .* is empty or inverted"),
        (person_row(6, 3)[:3] + ["abc"] + person_row(6, 3)[4:], r"frame '000006.png': top is not a number: 'abc'"),
        (person_row(6, 3)[:3] + ["nan"] + person_row(6, 3)[4:], r"top is not finite"),
        (person_row(6, 3)[:5] + ["1e300"] + person_row(6, 3)[6:], r"implausibly far"),
        (["img6.png"] + person_row(6, 3)[1:], r"frame name 'img6.png' is not like '000006.png'"),
        (person_row(6, 3)[:-1], r"row 2 has 15 fields, expected 16"),
    ],
)
def test_bad_rows_name_file_row_and_reason(tmp_path, manifest, row, expect):
    path = write_titan_clip(tmp_path, rows=[row])
    with pytest.raises(AnnotationError, match=expect) as e:
        titan.parse_clip(tmp_path, "clip_1", manifest)
    assert e.value.path == str(path)


def test_duplicate_frame_names_both_rows(tmp_path, manifest):
    write_titan_clip(tmp_path, rows=[person_row(6, 3), person_row(12, 3), person_row(6, 3)])
    with pytest.raises(AnnotationError, match=r"row 4 track '3' frame '000006.png': .* already in row 2"):
        titan.parse_clip(tmp_path, "clip_1", manifest)


def test_file_level_errors(tmp_path, manifest):
    with pytest.raises(AnnotationError, match="clip_1.csv: missing annotation file"):
        titan.parse_clip(tmp_path, "clip_1", manifest)
    path = write_titan_clip(tmp_path, header=[h for h in HEADER if h != "attributes.Age"], rows=[])
    with pytest.raises(AnnotationError, match=r"header lacks column\(s\) \['attributes.Age'\]"):
        titan.parse_clip(tmp_path, "clip_1", manifest)
    path.write_bytes(b"frames,label\n\xff\xfe,person\n")
    with pytest.raises(AnnotationError, match="not UTF-8 text"):
        titan.parse_clip(tmp_path, "clip_1", manifest)
    path.write_bytes(b"")
    with pytest.raises(AnnotationError, match="empty file"):
        titan.parse_clip(tmp_path, "clip_1", manifest)
    write_titan_clip(tmp_path)
    with pytest.raises(AnnotationError, match="above the 100-byte limit"):
        titan.read_csv(path, max_bytes=100)


def test_vehicles_are_ignored_even_with_odd_values(tmp_path, manifest):
    write_titan_clip(tmp_path, rows=[person_row(6, 1), vehicle_row(7, 2)])
    assert [s.ped_id for s in titan.parse_clip(tmp_path, "clip_1", manifest)] == ["1"]


def test_segments_round_trip_through_a_shard(tmp_path, manifest):
    from pipeline.schema import read_record, shard_relpath, write_shard

    write_titan_clip(tmp_path)
    columns = {g: list(manifest.column_names(g)) for g in data_manifest.GROUPS}
    for seg in titan.parse_clip(tmp_path, "clip_1", manifest):
        path = tmp_path / "shards" / shard_relpath(seg.dataset, seg.clip, seg.ped_id, seg.segment)
        write_shard(path, seg, columns=columns, manifest_version=manifest.version)
        back = read_record(path)
        np.testing.assert_array_equal(back.frames, seg.frames)
        np.testing.assert_array_equal(back.crossing, seg.crossing)
        assert all(back.groups[g].shape == (len(seg), 0) for g in ("scene", "ego", "appearance"))
