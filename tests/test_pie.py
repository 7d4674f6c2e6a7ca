"""PIE parser: real attribute files (counts from docs/DATASETS.md) and tiny spatial + OBD fixtures."""
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import data_manifest
from jaad_fixture import Box, Track, cvat_xml, edit_line, ped_boxes
from pipeline import pie
from pipeline.record import AnnotationError

CLIP = "set01/video_0001"
OBD_COLUMNS = ("OBD_speed", "GPS_speed", "heading_angle", "latitude", "longitude", "yaw", "pitch", "roll",
               "accX", "accY", "accZ", "gyroX", "gyroY", "gyroZ")


@pytest.fixture(scope="module")
def manifest():
    return data_manifest.load("pie")


def _obj_track(label, oid, frames, **attrs_of_frame):
    """A scene object's track; each keyword is an attribute, a string or a function of the frame."""
    def attrs(f):
        return {"id": oid, **{k: v(f) if callable(v) else v for k, v in attrs_of_frame.items()}}
    return Track(label, [Box(f, (1000.0, 100.0, 1040.0, 180.0), attrs(f)) for f in frames])


def write_pie_clip(root: Path, clip: str = CLIP, *, n_frames: int = 40, obd_frames=range(15)) -> dict[str, Path]:
    """One PIE clip in the documented format. Pedestrian ``1_1_1`` frames 0-19 (outside at 12,
    crossing from 10), ``1_1_2`` frames 5-14 (crossing-irrelevant, looking, occlusion part);
    a regular light red 0-9 / green 10-19, a second regular light green 0-4, a pedestrian signal
    green 0-19, a ped_blue sign 3-6, a crosswalk 0-19, two cars 0-9 and a bus 5-14;
    OBD rows for ``obd_frames`` only. Returns kind -> path."""
    root = Path(root)

    def ped1(f):
        return {"id": "1_1_1", "occlusion": "none", "action": "walking", "gesture": "__undefined__",
                "look": "not-looking", "cross": "crossing" if f >= 10 else "not-crossing"}

    def ped2(f):
        return {"id": "1_1_2", "occlusion": "part", "action": "standing", "gesture": "hand_ack",
                "look": "looking", "cross": "crossing-irrelevant"}

    p1 = ped_boxes(range(20), ped1)
    p1[12].outside = 1
    tracks = [
        Track("pedestrian", p1),
        Track("pedestrian", ped_boxes(range(5, 15), ped2, x0=700)),
        _obj_track("traffic_light", "1_1_3tl", range(20), type="regular", state=lambda f: "red" if f < 10 else "green"),
        _obj_track("traffic_light", "1_1_4tl", range(5), type="regular", state="green"),
        _obj_track("traffic_light", "1_1_5tl", range(20), type="pedestrian", state="green"),
        _obj_track("sign", "1_1_6s", range(3, 7), type="ped_blue"),
        _obj_track("crosswalk", "1_1_7c", range(20)),
        _obj_track("vehicle", "1_1_8v", range(10), type="car"),
        _obj_track("vehicle", "1_1_9v", range(10), type="car"),
        _obj_track("vehicle", "1_1_10v", range(5, 15), type="bus"),
    ]
    stem = root / "annotations" / clip
    out = {"annotations": root / "annotations" / f"{clip}_annt.xml",
           "annotations_attributes": root / "annotations_attributes" / f"{clip}_attributes.xml",
           "annotations_vehicle": root / "annotations_vehicle" / f"{clip}_obd.xml"}
    for p in out.values():
        p.parent.mkdir(parents=True, exist_ok=True)
    out["annotations"].write_text(cvat_xml(name=stem.name, n_frames=n_frames, tracks=tracks), encoding="utf-8")
    out["annotations_attributes"].write_text(
        '<ped_attributes>'
        '<pedestrian age="adult" critical_point="8" crossing="1" crossing_point="10" exp_start_point="0" '
        'gender="male" id="1_1_1" intention_prob="0.75" intersection="four-way" num_lanes="4" signalized="CS" '
        'traffic_direction="TW" />\n'
        '<pedestrian age="senior" critical_point="9" crossing="-1" crossing_point="14" exp_start_point="5" '
        'gender="female" id="1_1_2" intention_prob="0.1" intersection="midblock" num_lanes="2" signalized="n/a" '
        'traffic_direction="OW" /></ped_attributes>\n',
        encoding="utf-8",
    )
    rows = "\n".join(
        "<frame " + " ".join(f'{k}="{f + i / 100}"' for i, k in enumerate(OBD_COLUMNS)) + f' id="{f}" />'
        for f in obd_frames
    )
    out["annotations_vehicle"].write_text(f"<vehicle_info>\n{rows}\n</vehicle_info>\n", encoding="utf-8")
    return out


@pytest.fixture
def clip(tmp_path):
    return tmp_path, write_pie_clip(tmp_path)


# --- real attribute files -------------------------------------------------------------


@pytest.fixture(scope="module")
def real_attributes(pie_attributes_root, manifest):
    files = sorted((pie_attributes_root / "annotations_attributes").glob("set*/video_*_attributes.xml"))
    out = {}
    for f in files:
        clip = f"{f.parent.name}/{f.name[: -len('_attributes.xml')]}"
        for pid, a in pie.parse_attributes_file(f, manifest).items():
            out[(clip, pid)] = a
    return out


def test_real_attribute_counts_and_default_split(real_attributes, manifest):
    assert len(real_attributes) == 1842
    per_split = Counter(manifest.split_of(clip, "default") for clip, _ in real_attributes)
    assert dict(per_split) == manifest.facts["pedestrians_per_default_split"] == {"train": 880, "val": 243, "test": 719}
    assert {clip for clip, _ in real_attributes} == set(manifest.clips)


def test_real_attributes_are_known_and_intention_is_a_probability(real_attributes, manifest):
    cols = manifest.group("attributes")
    vals = np.stack([a.values for a in real_attributes.values()])
    assert vals.shape == (1842, len(cols))
    for i, c in enumerate(cols):
        if c.categorical:
            assert ((vals[:, i] >= 0) & (vals[:, i] < len(c.vocab))).all(), c.name
        else:
            assert np.isfinite(vals[:, i]).all() and (vals[:, i] >= 1).all(), c.name
    intention = np.array([a.intention for a in real_attributes.values()])
    assert ((intention >= 0) & (intention <= 1)).all()
    assert 0 < (intention > 0.5).mean() < 1  # both classes present


def test_ptinet70_leaves_set01_out(manifest):
    assert manifest.split_of("set01/video_0001", "ptinet70") == "none"
    assert manifest.split_of("set05/video_0001", "ptinet70") == "train"
    assert manifest.split_of("set05/video_0001", "default") == "val"
    assert manifest.split_schemes["ptinet70"].note


def test_label_leaking_attributes_are_not_inputs(manifest):
    names = set(manifest.column_names("attributes"))
    assert not names & {"crossing", "crossing_point", "critical_point", "exp_start_point", "intention_prob"}


# --- spatial + OBD fixtures -----------------------------------------------------------


def test_fixture_clip_segments_and_labels(clip, manifest):
    root, _ = clip
    assert pie.list_clips(root) == [CLIP]
    segs = {(s.ped_id, s.segment): s for s in pie.parse_clip(root, CLIP, manifest)}
    assert sorted(segs) == [("1_1_1", 0), ("1_1_1", 1), ("1_1_2", 0)]
    a, b, c = segs[("1_1_1", 0)], segs[("1_1_1", 1)], segs[("1_1_2", 0)]
    assert a.frames.tolist() == list(range(12)) and b.frames.tolist() == list(range(13, 20))
    assert a.crossing.tolist() == [0] * 10 + [1, 1] and (b.crossing == 1).all()
    assert (c.crossing == -1).all()  # crossing-irrelevant
    assert a.intention == pytest.approx(0.75) and c.intention == pytest.approx(0.1)
    np.testing.assert_allclose(a.boxes[3], [106, 400, 156, 520])
    assert c.occlusion.tolist() == [1] * 10
    beh = manifest.column_names("behaviour")
    assert c.groups["behaviour"][0, beh.index("gesture")] == manifest.column("behaviour", "gesture").encode("hand_ack")
    assert a.groups["appearance"].shape == (12, 0)
    assert a.image_size == (1920, 1080) and a.fps == 30 and a.behavioural
    assert a.splits == {"default": "train", "ptinet70": "none"}
    age = manifest.column_names("attributes").index("age")
    assert c.attributes[age] == manifest.column("attributes", "age").encode("senior")


def test_scene_columns_follow_the_documented_rules(clip, manifest):
    root, _ = clip
    seg = next(s for s in pie.parse_clip(root, CLIP, manifest) if s.ped_id == "1_1_1" and s.segment == 0)
    names = manifest.column_names("scene")
    scene = seg.groups["scene"]

    def col(name):
        c = manifest.column("scene", name)
        return [c.decode(v) for v in scene[:, names.index(name)]]

    # frames 0-4: a red and a green regular light -> the most restrictive, red
    assert col("traffic_light") == ["red"] * 10 + ["green"] * 2
    assert col("ped_signal") == ["green"] * 12
    assert col("ped_sign") == ["0"] * 3 + ["1"] * 4 + ["0"] * 5
    assert col("crosswalk") == ["1"] * 12 and col("transit_station") == ["0"] * 12
    assert col("stop_sign") == ["0"] * 12
    assert col("num_vehicles") == [2.0] * 5 + [3.0] * 5 + [1.0] * 2


def test_ego_columns_from_obd_and_nan_without_a_row(clip, manifest):
    root, _ = clip
    seg = next(s for s in pie.parse_clip(root, CLIP, manifest) if s.ped_id == "1_1_1" and s.segment == 1)
    ego = seg.groups["ego"]
    names = manifest.column_names("ego")
    assert "latitude" not in names and "longitude" not in names
    assert ego.shape == (7, len(names))
    np.testing.assert_allclose(ego[0, names.index("OBD_speed")], 13.0)
    np.testing.assert_allclose(ego[1, names.index("accX")], 14 + OBD_COLUMNS.index("accX") / 100, rtol=1e-6)
    assert np.isnan(ego[2:]).all()  # OBD rows stop at frame 14


def test_unknown_pedestrian_value_names_file_track_frame_value(clip, manifest):
    root, files = clip
    edit_line(files["annotations"], 'xtl="718.0"', ">hand_ack<", ">wave<")
    with pytest.raises(AnnotationError) as e:
        pie.parse_clip(root, CLIP, manifest)
    msg = str(e.value)
    assert e.value.path == str(files["annotations"])
    assert "'1_1_2'" in msg and "frame 9" in msg and "'wave'" in msg


@pytest.mark.parametrize(
    "contains, old, new, expect",
    [
        (">1_1_6s<", ">ped_blue<", ">ped_purple<", "sign track '1_1_6s' frame 3: unknown value 'ped_purple' for 'type'"),
        (">1_1_3tl<", ">red<", ">blue<", "traffic_light track '1_1_3tl' frame 0: unknown value 'blue' for 'state'"),
        (">1_1_8v<", ">car<", ">tank<", "vehicle track '1_1_8v' frame 0: unknown value 'tank'"),
        (">1_1_1<", ">not-crossing<", ">maybe<", "track '1_1_1' frame 0: unknown value 'maybe' for 'cross'"),
        (">1_1_1<", "<attribute name=\"look\">not-looking</attribute>", "", "track '1_1_1' frame 0: missing attribute 'look'"),
    ],
)
def test_bad_spatial_values(clip, manifest, contains, old, new, expect):
    root, files = clip
    edit_line(files["annotations"], contains, old, new)
    with pytest.raises(AnnotationError, match=expect):
        pie.parse_clip(root, CLIP, manifest)


@pytest.mark.parametrize(
    "old, new, expect",
    [
        ('intention_prob="0.75"', 'intention_prob="1.5"', r"pedestrian '1_1_1': intention_prob=1.5 is outside \[0, 1\]"),
        ('intention_prob="0.75"', 'intention_prob="high"', "pedestrian '1_1_1'.*'intention_prob' is not a number"),
        ('intersection="four-way"', 'intersection="roundabout"', "pedestrian '1_1_1'.*'roundabout'"),
        ('num_lanes="4"', 'num_lanes="four"', "pedestrian '1_1_1': num_lanes='four' is not a number"),
        ('num_lanes="4"', 'num_lanes="1e39"', "pedestrian '1_1_1': num_lanes.*too large"),
        ('gender="male" ', "", "pedestrian '1_1_1': missing attribute 'gender'"),
    ],
)
def test_bad_attribute_values(clip, manifest, old, new, expect):
    root, files = clip
    edit_line(files["annotations_attributes"], "1_1_1", old, new)
    with pytest.raises(AnnotationError, match=expect) as e:
        pie.parse_clip(root, CLIP, manifest)
    assert e.value.path == str(files["annotations_attributes"])


@pytest.mark.parametrize(
    "old, new, expect",
    [
        ('OBD_speed="3.0"', 'OBD_speed="fast"', "OBD frame 3: attribute 'OBD_speed' is not a number"),
        ('OBD_speed="3.0"', "", "OBD frame 3: missing attribute 'OBD_speed'"),
        ('OBD_speed="3.0"', 'OBD_speed="inf"', "OBD frame 3: attribute 'OBD_speed' is not finite"),
        ('id="3"', 'id="2"', "OBD frame 2 is listed twice"),
    ],
)
def test_bad_obd_values(clip, manifest, old, new, expect):
    root, files = clip
    edit_line(files["annotations_vehicle"], 'id="3"', old, new)
    with pytest.raises(AnnotationError, match=expect) as e:
        pie.parse_clip(root, CLIP, manifest)
    assert e.value.path == str(files["annotations_vehicle"])


@pytest.mark.parametrize("kind", list(pie.ANNOTATION_DIRS))
def test_missing_file_of_each_kind(clip, manifest, kind):
    root, files = clip
    files[kind].unlink()
    with pytest.raises(AnnotationError, match="missing annotation file") as e:
        pie.parse_clip(root, CLIP, manifest)
    assert e.value.path == str(files[kind])


def test_pedestrian_without_attributes(clip, manifest):
    root, files = clip
    edit_line(files["annotations_attributes"], "1_1_2", 'id="1_1_2"', 'id="1_1_99"')
    with pytest.raises(AnnotationError, match="no attributes for pedestrian '1_1_2'"):
        pie.parse_clip(root, CLIP, manifest)


def test_interface_paths(tmp_path):
    assert pie.video_path(tmp_path, CLIP) == tmp_path / "PIE_clips" / "set01" / "video_0001.mp4"
    assert [p.name for p in pie.annotation_files(tmp_path, CLIP)] == [
        "video_0001_annt.xml", "video_0001_attributes.xml", "video_0001_obd.xml"]
    assert pie.read_split_lists(tmp_path) == {}
    assert pie.DEFAULT_ROOT == "data/PIE" and pie.HOW_TO_GET


def test_segments_round_trip_through_a_shard(clip, manifest, tmp_path):
    from pipeline.schema import read_record, shard_relpath, verify_shard, write_shard

    root, _ = clip
    columns = {g: list(manifest.column_names(g)) for g in data_manifest.GROUPS}
    for seg in pie.parse_clip(root, CLIP, manifest):
        path = tmp_path / "shards" / shard_relpath(seg.dataset, seg.clip, seg.ped_id, seg.segment)
        write_shard(path, seg, columns=columns, manifest_version=manifest.version)
        verify_shard(path)
        back = read_record(path)
        assert back.key == seg.key and back.splits == seg.splits and back.intention == pytest.approx(seg.intention)
        for g in seg.groups:
            np.testing.assert_array_equal(back.groups[g], seg.groups[g])  # NaN ego rows included
        assert back.groups["appearance"].shape == (len(seg), 0)
