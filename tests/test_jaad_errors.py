"""Bad JAAD input: every error is an AnnotationError naming the file and the reason."""
import re

import pytest

import data_manifest
from jaad_fixture import edit_line, write_jaad_clip
from pipeline import jaad
from pipeline.record import AnnotationError

CLIP = "video_0001"


@pytest.fixture
def clip(tmp_path):
    return tmp_path, write_jaad_clip(tmp_path, CLIP)


def parse(root, **kw):
    return jaad.parse_clip(root, CLIP, data_manifest.load("jaad"), **kw)


def test_fixture_clip_parses(clip):
    root, _ = clip
    segs = parse(root, all_pedestrians=True)
    assert sorted((s.ped_id, len(s)) for s in segs) == [("0_1_1b", 20), ("0_1_2", 10)]


def test_malformed_xml_names_file(clip):
    root, files = clip
    path = files["annotations"]
    path.write_bytes(path.read_bytes()[:500])
    with pytest.raises(AnnotationError, match="malformed XML") as e:
        parse(root)
    assert e.value.path == str(path)


@pytest.mark.parametrize("kind", list(jaad.ANNOTATION_DIRS))
def test_missing_annotation_file_of_each_kind(clip, kind):
    root, files = clip
    files[kind].unlink()
    with pytest.raises(AnnotationError, match="missing annotation file") as e:
        parse(root)
    assert e.value.path == str(files[kind])


def test_unknown_behaviour_value_names_file_track_frame_value(clip):
    root, files = clip
    edit_line(files["annotations"], 'frame="3"', ">walking<", ">flying<")
    with pytest.raises(AnnotationError) as e:
        parse(root)
    msg = str(e.value)
    assert msg.startswith(str(files["annotations"]))
    assert "'0_1_1b'" in msg and "frame 3" in msg and "'flying'" in msg


def test_unknown_cross_value_names_track_frame_value(clip):
    root, files = clip
    edit_line(files["annotations"], 'frame="12"', ">crossing<", ">crossed<")
    with pytest.raises(AnnotationError, match=r"track '0_1_1b' frame 12: unknown value 'crossed' for 'cross'"):
        parse(root)


@pytest.mark.parametrize(
    "kind, contains, old, new, expect",
    [
        ("annotations_traffic", 'id="7"', 'traffic_light="n/a"', 'traffic_light="blue"', "frame 7.*'blue'"),
        ("annotations_vehicle", 'id="2"', "moving_slow", "flying", "frame 2.*'flying'"),
        ("annotations_appearance", 'frame="5"', 'cap="0"', 'cap="2"', "track '0_1_1b' frame 5.*'2'"),
        ("annotations_attributes", "0_1_1b", 'age="adult"', 'age="ancient"', "pedestrian '0_1_1b'.*'ancient'"),
        ("annotations_attributes", "0_1_1b", 'crossing="1"', 'crossing="yes"', "pedestrian '0_1_1b'.*crossing='yes'"),
    ],
)
def test_unknown_value_in_side_files(clip, kind, contains, old, new, expect):
    root, files = clip
    edit_line(files[kind], contains, old, new)
    with pytest.raises(AnnotationError, match=expect) as e:
        parse(root)
    assert e.value.path == str(files[kind])


def test_inverted_box(clip):
    root, files = clip
    edit_line(files["annotations"], 'frame="4"', 'xtl="108.0"', 'xtl="9999.0"')
    with pytest.raises(AnnotationError, match=r"frame 4: box .* is empty or inverted") as e:
        parse(root)
    assert e.value.path == str(files["annotations"])


def test_duplicate_frame(clip):
    root, files = clip
    edit_line(files["annotations"], 'xtl="110.0"', 'frame="5"', 'frame="4"')
    with pytest.raises(AnnotationError, match=r"track '0_1_1b' has frame 4 more than once") as e:
        parse(root)
    assert e.value.path == str(files["annotations"])


def test_non_numeric_coordinate(clip):
    root, files = clip
    edit_line(files["annotations"], 'frame="6"', 'ybr="520.0"', 'ybr="5x0"')
    with pytest.raises(AnnotationError, match=re.escape("frame 6: attribute 'ybr' is not a number: '5x0'")):
        parse(root)


def test_frame_beyond_clip_length(clip):
    root, files = clip
    edit_line(files["annotations"], 'xtl="100.0"', 'frame="0"', 'frame="30"')
    with pytest.raises(AnnotationError, match="frame outside the clip's 30 frames"):
        parse(root)


def test_huge_frame_number_is_an_annotation_error(clip):
    root, files = clip
    edit_line(files["annotations"], "<size>", "<size>30<", "<size>99999999999<")
    edit_line(files["annotations"], 'xtl="100.0"', 'frame="0"', 'frame="9999999999"')
    with pytest.raises(AnnotationError, match="frame"):
        parse(root)


def test_behavioural_pedestrian_without_attributes(clip):
    root, files = clip
    edit_line(files["annotations_attributes"], "0_1_1b", 'id="0_1_1b"', 'id="0_1_9b"')
    with pytest.raises(AnnotationError, match="no attributes for behavioural pedestrian '0_1_1b'"):
        parse(root)


def test_numeric_attribute_too_large_for_float32(clip):
    root, files = clip
    edit_line(files["annotations_attributes"], "0_1_1b", 'group_size="1"', 'group_size="1e39"')
    with pytest.raises(AnnotationError, match="pedestrian '0_1_1b': group_size='1e39' is too large"):
        parse(root)


def test_behavioural_box_without_a_behaviour_attribute(clip):
    root, files = clip
    edit_line(files["annotations"], 'frame="8"', '<attribute name="nod">__undefined__</attribute>', "")
    with pytest.raises(AnnotationError, match=r"track '0_1_1b' frame 8: missing attribute\(s\) \['nod'\]"):
        parse(root)


def _write_split(root, scheme, split, clips):
    path = root / "split_ids" / scheme / f"{split}.txt"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(c + "\n" for c in clips), encoding="utf-8")
    return path


def _other_split(split):
    return "val" if split == "train" else "train"


def test_split_files_that_agree_with_the_manifest_are_read(tmp_path):
    m = data_manifest.load("jaad")
    first = m.split_of(CLIP, "default")
    other = next(c for c in m.clips if m.split_of(c, "default") not in (first, "none"))
    second = m.split_of(other, "default")
    _write_split(tmp_path, "default", first, [CLIP])
    _write_split(tmp_path, "default", second, [other])
    _write_split(tmp_path, "my_scheme", "val", [CLIP])  # a scheme the manifest lacks is not checked
    assert jaad.read_split_lists(tmp_path) == {"default": {CLIP: first, other: second}, "my_scheme": {CLIP: "val"}}


def test_split_file_that_disagrees_with_the_manifest_names_the_file(tmp_path):
    m = data_manifest.load("jaad")
    listed, wrong = m.split_of(CLIP, "default"), _other_split(m.split_of(CLIP, "default"))
    path = _write_split(tmp_path, "default", wrong, [CLIP])
    expect = f"clip {CLIP!r} is in {wrong!r} here but in {listed!r} in data_manifest/jaad.json"
    with pytest.raises(AnnotationError, match=re.escape(expect)) as e:
        jaad.read_split_lists(tmp_path)
    assert e.value.path == str(path)
    with pytest.raises(AnnotationError, match=re.escape(expect)):
        jaad.check_split_lists(tmp_path, m)


def test_extract_stops_on_split_files_that_disagree_with_the_manifest(clip, tmp_path):
    from pipeline.extract import ExtractConfig, run_extract

    root, _ = clip
    wrong = _other_split(data_manifest.load("jaad").split_of(CLIP, "high_visibility"))
    path = _write_split(root, "high_visibility", wrong, [CLIP])
    config = ExtractConfig(dataset="jaad", root=root, out=tmp_path / "shards", frames=False, verbose=False)
    with pytest.raises(AnnotationError, match=f"{CLIP!r} is in {wrong!r} here") as e:
        run_extract(config)
    assert e.value.path == str(path)
    assert not (tmp_path / "shards" / "jaad").exists()
