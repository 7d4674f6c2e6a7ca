"""Stage status and shard verification over a small extract of the real JAAD annotations."""
import json
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner

import data_manifest
from cli import prep
from pipeline import jaad
from pipeline.extract import ExtractConfig, run_extract
from pipeline.atomic import write_json_atomic
from pipeline.resume import ResumeLog, UnitRecord
from pipeline.schema import list_shards
from pipeline.status import format_status, stage_status, verify_shards

CLIPS = ("video_0001", "video_0005", "video_0006", "video_0007")  # default split: train, test, val, train
BROKEN = "video_0007"


@pytest.fixture
def extracted(jaad_root, tmp_path) -> tuple[Path, Path]:
    """A copy of four real clips' annotations (one made malformed), extracted into ``out``."""
    root = tmp_path / "JAAD"
    for clip in CLIPS:
        for src in jaad.annotation_files(jaad_root, clip):
            dst = root / src.relative_to(jaad_root)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
    (root / "annotations_vehicle" / f"{BROKEN}_vehicle.xml").write_text("<vehicle_info><frame")
    out = tmp_path / "shards"
    result = run_extract(ExtractConfig(dataset="jaad", root=root, out=out, verbose=False))
    assert [u.unit for u in result.failed] == [BROKEN]
    return root, out


def test_status_lists_done_failed_and_split_counts(extracted):
    root, out = extracted
    st = stage_status(out)
    ex = st["stages"]["extract"]
    assert ex["done"] == ["video_0001", "video_0005", "video_0006"] and ex["pending"] == []
    assert list(ex["failed"]) == [BROKEN] and "video_0007_vehicle.xml: malformed XML" in ex["failed"][BROKEN]
    m = data_manifest.load("jaad")
    for split, clip in (("train", "video_0001"), ("test", "video_0005"), ("val", "video_0006")):
        segs = jaad.parse_clip(root, clip, m)
        assert st["splits"]["jaad"][split] == {
            "clips": 1, "pedestrians": len({s.ped_id for s in segs}), "segments": len(segs),
            "frames": sum(len(s) for s in segs), "frames_stored": 0}
    assert st["shards"] == len(list_shards(out)) and st["unreadable"] == []
    text = format_status(st)
    assert "stage extract: 3 done, 1 failed, 0 pending" in text and f"failed {BROKEN}: " in text


def test_pending_units_and_other_stages_show_up(extracted):
    _, out = extracted
    rec = UnitRecord("video_0005", "h", "pending", finished=time.time())  # as a killed run leaves it
    write_json_atomic(out / ".ptinet" / "extract" / "video_0005.json", asdict(rec))
    ResumeLog(out, "flow").mark_done("video_0001", "h2", [])
    st = stage_status(out)
    assert st["stages"]["extract"]["pending"] == ["video_0005"]
    flow = st["stages"]["flow"]
    assert flow["done"] == ["video_0001"]
    assert flow["pending"] == ["video_0005", "video_0006", BROKEN]  # known to extract, not done by flow


def test_status_cli_text_and_json(extracted):
    _, out = extracted
    r = CliRunner().invoke(prep, ["status", str(out), "--json"])
    assert r.exit_code == 0 and json.loads(r.output) == json.loads(json.dumps(stage_status(out)))
    r = CliRunner().invoke(prep, ["status", str(out)])
    assert r.exit_code == 0 and "jaad (default split)" in r.output


def test_status_and_verify_do_not_succeed_on_nothing(tmp_path):
    missing = CliRunner().invoke(prep, ["status", str(tmp_path / "nothing")])
    assert missing.exit_code == 2 and "no such folder" in missing.output
    (tmp_path / "empty").mkdir()
    empty = CliRunner().invoke(prep, ["status", str(tmp_path / "empty")])
    assert empty.exit_code == 1 and "no stage has run here" in empty.stdout and "nothing here yet" in empty.stderr
    verify = CliRunner().invoke(prep, ["verify", str(tmp_path / "empty"), "--no-progress"])
    assert verify.exit_code == 2 and "no shards (*.h5) to verify" in verify.output
    tracks = CliRunner().invoke(prep, ["status", str(tmp_path / "empty"), "--tracks"])
    assert tracks.exit_code == 1 and "no shards" in tracks.output


def test_status_tracks_lists_what_a_windows_file_may_name(tmp_path):
    from model_shards import make_shards

    make_shards(tmp_path / "shards", tracks=3, length=70, val=1)
    r = CliRunner().invoke(prep, ["status", str(tmp_path / "shards"), "--tracks", "--json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)
    assert [(x["clip"], x["ped_id"], x["first_frame"], x["last_frame"], x["split"], x["behavioural"]) for x in rows] == [
        ("video_0001", "0_0_0b", 10, 79, "train", True), ("video_0002", "0_1_1b", 10, 79, "train", True),
        ("video_0003", "0_2_2b", 10, 79, "val", True)]
    text = CliRunner().invoke(prep, ["status", str(tmp_path / "shards"), "--tracks"]).output
    assert text.splitlines()[0].split()[:3] == ["clip", "ped_id", "frames"] and "10-79" in text


def test_verify_names_corrupt_and_truncated_shards(extracted):
    _, out = extracted
    first = verify_shards(out, progress=False)
    assert first.bad == () and list(first.unfinished["extract"]["failed"]) == [BROKEN]  # the malformed clip
    shards = list_shards(out)
    corrupt, truncated = shards[0], shards[-1]
    with h5py.File(corrupt, "r+") as f:  # change a value without updating the checksum
        f["boxes"][0, 0] += 1
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    report = verify_shards(out, progress=False)
    bad = dict(report.bad)
    assert report.checked == len(shards) and len(bad) == 2
    assert "checksum mismatch" in bad[corrupt.relative_to(out).as_posix()]
    assert truncated.relative_to(out).as_posix() in bad
    r = CliRunner().invoke(prep, ["verify", str(out), "--no-progress"])
    assert r.exit_code == 1 and corrupt.name in r.output and truncated.name in r.output
    assert stage_status(out)["unreadable"] == [f"{truncated.relative_to(out)}: " + bad[truncated.relative_to(out).as_posix()]]


def test_verify_reports_unfinished_clips_and_exits_1(extracted):
    _, out = extracted
    rec = UnitRecord("video_0005", "h", "pending", finished=time.time())  # as an interrupted extract leaves it
    write_json_atomic(out / ".ptinet" / "extract" / "video_0005.json", asdict(rec))
    report = verify_shards(out, progress=False)
    assert report.bad == () and not report.ok and report.unfinished["extract"]["pending"] == ["video_0005"]
    r = CliRunner().invoke(prep, ["verify", str(out), "--no-progress"])
    assert r.exit_code == 1, r.output
    assert "stage extract is not finished: 1 clips pending, 1 failed" in r.output
    assert "Rerun the same `ptinet-prep extract` command" in r.output


def test_status_counts_clips_that_give_no_shard(jaad_root, tmp_path):
    root = tmp_path / "JAAD"
    for clip in ("video_0001", "video_0013"):  # video_0013 has no pedestrian track at all
        for src in jaad.annotation_files(jaad_root, clip):
            dst = root / src.relative_to(jaad_root)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
    out = tmp_path / "shards"
    assert run_extract(ExtractConfig(dataset="jaad", root=root, out=out, verbose=False)).ok
    st = stage_status(out)
    ex = st["stages"]["extract"]
    in_splits = sum(c["clips"] for c in st["splits"]["jaad"].values())
    assert len(ex["done"]) == in_splits + len(ex["no_shard"])  # the totals reconcile
    assert list(ex["no_shard"]) == ["video_0013"]
    text = format_status(st)
    assert "stage extract: 2 done (1 with shards, 1 with no shard)" in text
    assert "no shard (1): video_0013: its annotations hold no pedestrian track" in text
    assert "  total " in text


def test_verify_of_a_missing_folder_is_a_usage_error(tmp_path):
    r = CliRunner().invoke(prep, ["verify", str(tmp_path / "absent")])
    assert r.exit_code == 2 and "absent: no such folder" in r.output
