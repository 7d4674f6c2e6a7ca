"""The extract stage on the real JAAD annotations (no videos) and on tiny JAAD clips with MP4s written here."""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from click.testing import CliRunner

import data_manifest
from cli import prep
from pipeline import jaad, video
from pipeline.extract import DatasetNotFound, ExtractConfig, run_extract, select_clips
from pipeline.resume import StageBusy, stage_lock
from pipeline.sample import SampleConfig, write_sample
from pipeline.schema import list_shards, verify_shard
from pipeline.status import stage_status

REPO = Path(__file__).resolve().parents[1]
SIZE = (64, 48)  # width, height of the tiny clips
N_FRAMES = 14
CLIPS = ("video_0001", "video_0005", "video_0006")  # default split: train, test, val
# ped id -> (label, frames): B has a gap (two segments); frames 0, 1, 10 and 13 belong to no behavioural track
TRACKS = {"0_1_1b": ("pedestrian", range(2, 8)), "0_1_2b": ("pedestrian", [5, 6, 7, 8, 9, 11, 12]),
          "0_1_3": ("ped", range(0, 4))}
BEHAVIOUR = '<attribute name="action">walking</attribute><attribute name="look">looking</attribute>' \
            '<attribute name="nod">__undefined__</attribute><attribute name="hand_gesture">__undefined__</attribute>' \
            '<attribute name="reaction">__undefined__</attribute>'


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def write_clip(root: Path, clip: str, *, n_frames: int = N_FRAMES, video_frames: int | None = N_FRAMES) -> None:
    """One JAAD clip in the real formats (docs/DATASETS.md), 64x48, and its MP4 (``video_frames`` None: no video)."""
    tracks = []
    for pid, (label, frames) in TRACKS.items():
        boxes = []
        for f in frames:
            extra = BEHAVIOUR + f'<attribute name="cross">{"crossing" if f > 6 else "not-crossing"}</attribute>' \
                if label == "pedestrian" else ""
            boxes.append(f'<box frame="{f}" outside="0" occluded="0" keyframe="1" xtl="{2 + f}" ytl="10" '
                         f'xbr="{20 + f}" ybr="40"><attribute name="id">{pid}</attribute>'
                         f'<attribute name="occlusion">none</attribute>{extra}</box>')
        tracks.append(f'<track label="{label}">\n' + "\n".join(boxes) + "\n</track>")
    _write(root / "annotations" / f"{clip}.xml",
           f"<annotations><meta><task><size>{n_frames}</size><original_size><width>{SIZE[0]}</width>"
           f"<height>{SIZE[1]}</height></original_size><video_attributes><time_of_day>daytime</time_of_day>"
           "<weather>clear</weather><location>street</location></video_attributes></task></meta>\n"
           + "\n".join(tracks) + "\n</annotations>\n")
    peds = "".join(f'<pedestrian id="{pid}" old_id="p" age="adult" gender="female" group_size="1" crossing="1" '
                   'crossing_point="7" decision_point="5" designated="ND" intersection="yes" motion_direction="LAT" '
                   'num_lanes="2" signalized="NS" traffic_direction="TW" />\n'
                   for pid, (label, _) in TRACKS.items() if label == "pedestrian")
    _write(root / "annotations_attributes" / f"{clip}_attributes.xml", f"<ped_attributes>\n{peds}</ped_attributes>\n")
    rows = "\n".join(f'<frame id="{f}" ped_crossing="1" ped_sign="0" stop_sign="0" traffic_light="n/a" />'
                     for f in range(n_frames))
    _write(root / "annotations_traffic" / f"{clip}_traffic.xml",
           f"<traffic_scene><road_type>street</road_type>\n{rows}\n</traffic_scene>\n")
    rows = "\n".join(f'<frame id="{f}" action="moving_slow" />' for f in range(n_frames))
    _write(root / "annotations_vehicle" / f"{clip}_vehicle.xml", f"<vehicle_info>\n{rows}\n</vehicle_info>\n")
    _write(root / "annotations_appearance" / f"{clip}_appearance.xml", "<pedestrian_appearance></pedestrian_appearance>\n")
    if video_frames is not None:
        write_mp4(jaad.video_path(root, clip), video_frames, seed=CLIPS.index(clip) if clip in CLIPS else 9)


def write_mp4(path: Path, n_frames: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, SIZE)
    for i in range(n_frames):
        img = cv2.resize(rng.integers(0, 255, (6, 8, 3), dtype=np.uint8), SIZE, interpolation=cv2.INTER_NEAREST)
        img[:8] = (i * 17) % 256
        w.write(img)
    w.release()


@pytest.fixture
def tiny(tmp_path) -> Path:
    root = tmp_path / "JAAD"
    for clip in CLIPS:
        write_clip(root, clip)
    return root


def cfg(root, out, **kw) -> ExtractConfig:
    return ExtractConfig(**{"dataset": "jaad", "root": root, "out": out, "verbose": False, **kw})


def checksums(out: Path) -> dict[str, str]:
    result = {}
    for p in list_shards(out):
        with h5py.File(p, "r") as f:
            result[p.relative_to(out).as_posix()] = str(f.attrs["checksum"])
    return result


def expected_segments(root, clips, **kw):
    m = data_manifest.load("jaad")
    return [s for c in clips for s in jaad.parse_clip(root, c, m, **kw)]


# --- frames --------------------------------------------------------------------------------------

def test_frames_are_stored_resized_and_only_for_track_frames(tiny, tmp_path):
    out = tmp_path / "shards"
    result = run_extract(cfg(tiny, out))
    assert result.ok and [u.unit for u in result.done] == list(CLIPS)
    segs = expected_segments(tiny, CLIPS)
    assert len(list_shards(out)) == len(segs) == 3 * len(CLIPS)
    assert result.plan.store_frames and result.plan.frames == sum(len(s) for s in segs)
    assert sum(u.frames for u in result.done) == result.plan.frames
    for clip in CLIPS:
        cap = cv2.VideoCapture(str(jaad.video_path(tiny, clip)))
        decoded = [cap.read()[1] for _ in range(N_FRAMES)]
        cap.release()
        used = set()
        for p in sorted((out / "jaad" / clip).glob("*.h5")):
            verify_shard(p)
            with h5py.File(p, "r") as f:
                numbers, frames = f["frame_numbers"][()], f["frames"][()]
                assert f.attrs["frames_note"] == ""
            assert frames.shape == (len(numbers), 240, 420, 3) and frames.dtype == np.uint8
            for n, img in zip(numbers, frames):
                expect = cv2.cvtColor(cv2.resize(decoded[n], (420, 240), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
                np.testing.assert_array_equal(img, expect)
            used |= set(numbers.tolist())
        assert used == {2, 3, 4, 5, 6, 7, 8, 9, 11, 12}  # frames 0, 1, 10, 13 are in no behavioural track


def test_each_video_is_opened_once_and_never_seeked(tiny, tmp_path, monkeypatch):
    opened, seeks = [], []
    real = cv2.VideoCapture

    def counting(path, *a):
        opened.append(Path(path).name)
        cap = real(path, *a)
        return type("Cap", (), {"__getattr__": lambda self, n: getattr(cap, n),
                                "set": lambda self, *a: seeks.append(a)})()

    monkeypatch.setattr(video.cv2, "VideoCapture", counting)
    assert run_extract(cfg(tiny, tmp_path / "s", all_pedestrians=True)).ok
    assert sorted(opened) == [f"{c}.mp4" for c in CLIPS] and seeks == []


def test_no_frames_writes_annotation_only_shards_and_says_why(tiny, tmp_path):
    result = run_extract(cfg(tiny, tmp_path / "s", frames=False))
    assert result.ok and not result.plan.store_frames
    assert result.plan.notes == ("--no-frames: writing annotation-only shards",)
    for p in list_shards(tmp_path / "s"):
        with h5py.File(p, "r") as f:
            assert "frames" not in f and "--no-frames" in f.attrs["frames_note"]


def test_the_builtin_sample_extracts_with_frames(tmp_path):
    root = write_sample(SampleConfig(out=tmp_path / "JAAD", clips=2, frames=48, width=160, height=90))
    result = run_extract(cfg(root, tmp_path / "s", all_pedestrians=True))
    clips = jaad.list_clips(root)
    segs = expected_segments(root, clips, all_pedestrians=True)
    assert result.ok and len(result.done) == 2 and len(list_shards(tmp_path / "s")) == len(segs)
    assert sum(u.frames for u in result.done) == sum(len(s) for s in segs)
    for p in list_shards(tmp_path / "s"):
        verify_shard(p)
        with h5py.File(p, "r") as f:
            assert f["frames"].shape == (f["frame_numbers"].shape[0], 240, 420, 3)


TITAN_HEADER = ("frames,label,obj_track_id,top,left,height,width,attributes.Trunk Open,attributes.Motion Status,"
                "attributes.Doors Open,attributes.Communicative,attributes.Complex Contextual,"
                "attributes.Atomic Actions,attributes.Simple Context,attributes.Transporting,attributes.Age")


def write_titan_clip(root):
    """TITAN clip_1 (train): one person walking, 'waiting to cross street', images 6..30."""
    rows = [f"{n:06d}.png,person,1,400.0,{100 + n}.0,120.0,50.0,,,,none of the above,none of the above,walking,"
            f"waiting to cross street,none of the above,adult" for n in range(6, 31, 6)]
    csv = root / "dataset" / "titan_0_4" / "clip_1.csv"
    csv.parent.mkdir(parents=True)
    csv.write_text("\n".join([TITAN_HEADER, *rows]) + "\n", encoding="utf-8")
    (root / "dataset" / "train_set.txt").write_text("clip_1\n")


def test_titan_image_folders_give_frames_by_the_parsers_numbering(tmp_path):
    from pipeline import titan

    root, m = tmp_path / "TITAN", data_manifest.load("titan")
    write_titan_clip(root)
    folder = titan.video_path(root, "clip_1")
    folder.mkdir(parents=True)
    for i, n in enumerate(range(6, 37, 6)):  # image 000036.png belongs to no track
        cv2.imwrite(str(folder / f"{n:06d}.png"), np.full((1520, 2704, 3), 30 * i, np.uint8))
    result = run_extract(ExtractConfig(dataset="titan", root=root, out=tmp_path / "s", verbose=False))
    assert result.ok, result.summary()
    (shard,) = list_shards(tmp_path / "s")
    with h5py.File(shard, "r") as f:
        numbers, frames = f["frame_numbers"][()], f["frames"][()]
    assert numbers.tolist() == [1, 2, 3, 4, 5] and frames.shape == (5, 240, 420, 3)
    for n, img in zip(numbers, frames):
        np.testing.assert_array_equal(img, video.resize_frame(cv2.imread(str(titan.image_file(root, "clip_1", n, m)))))
    (folder / "000018.png").unlink()
    failed = run_extract(ExtractConfig(dataset="titan", root=root, out=tmp_path / "s", verbose=False)).failed
    assert len(failed) == 1 and "000018.png: missing image for annotated frame 3" in failed[0].error


def test_titan_crossing_rule_reaches_the_parser_and_the_resume_hash(tmp_path):
    # Simple Context says "waiting to cross street" (not crossing); the PTINet
    # reading counts the Atomic Action "walking" as crossing.
    root = tmp_path / "TITAN"
    write_titan_clip(root)
    out = tmp_path / "s"

    def crossing(rule):
        result = run_extract(ExtractConfig(dataset="titan", root=root, out=out, crossing_rule=rule, verbose=False))
        assert result.ok and result.done, result.summary()  # a changed rule redoes the clip
        (shard,) = list_shards(out)
        with h5py.File(shard, "r") as f:
            return f["crossing"][()].tolist()

    assert crossing(None) == [0] * 5
    assert crossing("ptinet") == [1] * 5
    with pytest.raises(ValueError, match="TITAN only"):
        ExtractConfig(dataset="jaad", crossing_rule="ptinet")


def test_vanished_videos_do_not_replace_frame_shards(tiny, tmp_path):
    out = tmp_path / "s"
    run_extract(cfg(tiny, out))
    kept = checksums(out)
    shutil.rmtree(tiny / "JAAD_clips")
    with pytest.raises(DatasetNotFound, match="holds shards with frames but no videos are under"):
        run_extract(cfg(tiny, out))
    assert checksums(out) == kept
    assert len(run_extract(cfg(tiny, out, frames=False)).done) == 3  # asked for: annotation-only now


# --- the real JAAD annotations (no videos) ----------------------------------------------------------

REAL_CLIPS = ("video_0001", "video_0005", "video_0061", "video_0100")


def test_real_annotations_without_videos_give_annotation_only_shards(jaad_root, tmp_path):
    out = tmp_path / "s"
    result = run_extract(cfg(jaad_root, out, clips=REAL_CLIPS))
    assert result.ok and len(result.done) == len(REAL_CLIPS)
    assert len(result.plan.notes) == 1 and "no videos found" in result.plan.notes[0]
    assert "JAAD_clips" in result.plan.notes[0]  # says how to get them
    segs = expected_segments(jaad_root, REAL_CLIPS)
    shards = list_shards(out)
    assert len(shards) == len(segs) == result.plan.segments
    m = data_manifest.load("jaad")
    for p in shards:
        verify_shard(p)
        with h5py.File(p, "r") as f:
            assert "frames" not in f and f.attrs["frames_note"].startswith("annotation-only: no videos")
            assert json.loads(f.attrs["columns"])["scene"] == list(m.column_names("scene"))
    actual = sum(p.stat().st_size for p in shards)
    assert 0.5 < result.plan.estimated_bytes / actual < 2  # the estimate is of the right size


@pytest.mark.slow
def test_all_real_clips_match_the_parser(jaad_root, tmp_path):
    out = tmp_path / "s"
    result = run_extract(cfg(jaad_root, out, jobs=2))
    assert result.ok and len(result.done) == 346
    m = data_manifest.load("jaad")
    for clip in jaad.list_clips(jaad_root):
        n = len(jaad.parse_clip(jaad_root, clip, m))
        assert len(list((out / "jaad" / clip).glob("*.h5"))) == n, clip
    assert len(list_shards(out)) == result.plan.segments


def test_split_filter_and_unknown_clip(jaad_root, tmp_path):
    m = data_manifest.load("jaad")
    config = cfg(jaad_root, tmp_path / "s", splits=("val",))
    chosen = select_clips(jaad.list_clips(jaad_root), config, m, {}, jaad_root)
    assert len(chosen) == 29 and all(m.split_of(c, "default") == "val" for c in chosen)
    with pytest.raises(ValueError, match=r"no annotations for clips \['video_9999'\]"):
        run_extract(cfg(jaad_root, tmp_path / "s", clips=("video_9999",)))


def test_missing_dataset_says_where_it_looked_and_how_to_get_it(tmp_path):
    with pytest.raises(DatasetNotFound, match=r"nowhere does not exist .*github.com/ykotseruba/JAAD"):
        run_extract(cfg(tmp_path / "nowhere", tmp_path / "s"))
    r = CliRunner().invoke(prep, ["extract", "--dataset", "jaad", "--root", str(tmp_path / "nowhere"),
                                  "--out", str(tmp_path / "s")])
    assert r.exit_code == 2 and "To get it" in r.output


# --- resume ---------------------------------------------------------------------------------------

def test_rerun_skips_touch_redoes_one_parameter_redoes_all(tiny, tmp_path):
    out = tmp_path / "s"
    first = run_extract(cfg(tiny, out))
    before = checksums(out)
    mtimes = {p: p.stat().st_mtime_ns for p in list_shards(out)}
    again = run_extract(cfg(tiny, out))
    assert [u.unit for u in again.skipped] == list(CLIPS) and not again.done and checksums(out) == before

    (tiny / "annotations_vehicle" / "video_0005_vehicle.xml").touch()  # mtime only: content unchanged
    assert len(run_extract(cfg(tiny, out)).skipped) == 3
    path = tiny / "annotations_vehicle" / "video_0005_vehicle.xml"
    path.write_text(path.read_text().replace('id="3" action="moving_slow"', 'id="3" action="stopped"'))
    changed = run_extract(cfg(tiny, out))
    assert [u.unit for u in changed.done] == ["video_0005"] and len(changed.skipped) == 2
    after = checksums(out)
    assert {k for k in after if after[k] != before[k]} == {"jaad/video_0005/0_1_1b_s0.h5"}  # the one with frame 3
    rewritten = {p.relative_to(out).parts[1] for p, t in mtimes.items() if p.stat().st_mtime_ns != t}
    assert rewritten == {"video_0005"}

    everyone = run_extract(cfg(tiny, out, all_pedestrians=True))
    assert len(everyone.done) == 3 and len(list_shards(out)) == 4 * len(CLIPS)
    back = run_extract(cfg(tiny, out))
    assert len(back.done) == 3 and not list(out.rglob("0_1_3_s0.h5"))  # stale bystander shards are removed
    assert len(list_shards(out)) == len(first.units) * 3


def test_a_corrupt_shard_makes_its_clip_redone(tiny, tmp_path):
    out = tmp_path / "s"
    run_extract(cfg(tiny, out, frames=False))
    reference = checksums(out)
    victim = out / "jaad" / "video_0001" / "0_1_1b_s0.h5"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    (victim.parent / ".0_1_1b_s0.h5.abc.tmp").write_bytes(b"left by a killed run")
    result = run_extract(cfg(tiny, out, frames=False))
    assert [u.unit for u in result.done] == ["video_0001"]
    assert checksums(out) == reference and not list(victim.parent.glob(".*.tmp"))


def test_parts_together_equal_a_full_run(tiny, tmp_path):
    write_clip(tiny, "video_0007")
    run_extract(cfg(tiny, tmp_path / "full"))
    one = run_extract(cfg(tiny, tmp_path / "parts", part=(1, 2)))
    two = run_extract(cfg(tiny, tmp_path / "parts", part=(2, 2)))
    assert [u.unit for u in one.done] == ["video_0001", "video_0006"]
    assert [u.unit for u in two.done] == ["video_0005", "video_0007"]
    assert checksums(tmp_path / "parts") == checksums(tmp_path / "full")


def test_parts_lock_separately_so_array_jobs_can_share_a_folder(tiny, tmp_path):
    out = tmp_path / "s"
    with stage_lock(out, "extract.part1of2"):
        assert run_extract(cfg(tiny, out, part=(2, 2))).ok
        with pytest.raises(StageBusy, match="another `extract.part1of2` run"):
            run_extract(cfg(tiny, out, part=(1, 2)))
    with stage_lock(out, "extract"):
        with pytest.raises(StageBusy):
            run_extract(cfg(tiny, out))


@pytest.mark.parametrize("backend", ["loky", "threading", "dask"])
def test_two_jobs_equal_one(tiny, tmp_path, backend):
    if backend == "dask":
        pytest.importorskip("distributed", reason="the dask backend needs dask.distributed: pip install 'ptinet[dask]'")
    run_extract(cfg(tiny, tmp_path / "one"))
    result = run_extract(cfg(tiny, tmp_path / "two", jobs=2, backend=backend))
    assert result.ok and len(result.done) == 3
    assert checksums(tmp_path / "two") == checksums(tmp_path / "one")


def _start_and_kill(root: Path, out: Path, *, delay: float, after_first_shard_s: float) -> None:
    """Run the CLI in a subprocess and SIGKILL it ``after_first_shard_s`` after its first shard appears."""
    cmd = [sys.executable, "-c", "import cli; cli.prep()", "extract", "--dataset", "jaad", "--root", str(root),
           "--out", str(out), "--no-progress", "--shard-delay", str(delay)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not list_shards(out) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)
        time.sleep(after_first_shard_s)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_kill_9_mid_run_then_rerun_equals_an_uninterrupted_run(tiny, tmp_path):
    reference = tmp_path / "reference"
    run_extract(cfg(tiny, reference))
    out = tmp_path / "killed"
    _start_and_kill(tiny, out, delay=0.4, after_first_shard_s=0.1)
    killed_with = list_shards(out)
    assert 0 < len(killed_with) < len(checksums(reference))
    for p in killed_with:
        verify_shard(p)  # nothing half-written under a final name
    assert stage_status(out)["stages"]["extract"]["pending"]  # the killed clip shows as pending
    rerun = run_extract(cfg(tiny, out))
    assert rerun.ok and rerun.done
    assert checksums(out) == checksums(reference)
    assert not [p for p in out.rglob("*.tmp")]


@pytest.mark.slow
def test_kill_9_at_many_moments(tiny, tmp_path):
    reference = tmp_path / "reference"
    run_extract(cfg(tiny, reference))
    for i, wait in enumerate((0.0, 0.013, 0.031, 0.057, 0.09, 0.15, 0.22)):
        out = tmp_path / f"killed{i}"
        _start_and_kill(tiny, out, delay=0.02, after_first_shard_s=wait)
        for p in list_shards(out):
            verify_shard(p)
        assert run_extract(cfg(tiny, out)).ok
        assert checksums(out) == checksums(reference), f"killed {wait} s after the first shard"


def test_bad_options_say_what_was_expected(tiny, tmp_path):
    for kw, msg in (({"jobs": 0}, "jobs must be >= 1, got 0"), ({"part": (3, 2)}, "1 <= K <= N, got 3/2"),
                    ({"backend": "mpi"}, "backend must be one of"), ({"splits": ("dev",)}, "got ['dev']")):
        with pytest.raises(ValueError, match=re.escape(msg)):
            cfg(tiny, tmp_path, **kw)
    r = CliRunner().invoke(prep, ["extract", "--dataset", "jaad", "--root", str(tiny), "--part", "3/2"])
    assert r.exit_code == 2 and "expected 1 <= K <= N, got '3/2'" in r.output


# --- bad input ------------------------------------------------------------------------------------

def _malformed(root):
    p = root / "annotations_traffic" / "video_0005_traffic.xml"
    p.write_text(p.read_text()[:-30])
    return r"video_0005_traffic\.xml: malformed XML"


def _missing_file(root):
    (root / "annotations_attributes" / "video_0005_attributes.xml").unlink()
    return r"video_0005_attributes\.xml: missing annotation file"


def _unknown_label(root):
    p = root / "annotations" / "video_0005.xml"
    p.write_text(p.read_text().replace(">walking<", ">dancing<", 1))
    return r"video_0005\.xml: track '0_1_1b' frame 2: unknown value 'dancing' for 'action'"


def _missing_video(root):
    jaad.video_path(root, "video_0005").unlink()
    return r"video_0005\.mp4: missing video file"


def _unreadable_video(root):
    jaad.video_path(root, "video_0005").write_bytes(b"\x00garbage" * 500)
    return r"video_0005\.mp4: cannot open as a video"


def _short_video(root):
    write_mp4(jaad.video_path(root, "video_0005"), 9)
    return r"video_0005\.mp4: video ends after 9 frames but frame 9 is annotated"


@pytest.mark.parametrize("breaker", [_malformed, _missing_file, _unknown_label, _missing_video, _unreadable_video,
                                     _short_video])
def test_bad_input_fails_only_its_clip_with_file_and_reason(tiny, tmp_path, breaker):
    pattern = breaker(tiny)
    result = run_extract(cfg(tiny, tmp_path / "s"))
    assert [u.unit for u in result.failed] == ["video_0005"]
    assert [u.unit for u in result.done] == ["video_0001", "video_0006"]
    assert re.search(pattern, result.failed[0].error), result.failed[0].error
    r = CliRunner().invoke(prep, ["extract", "--dataset", "jaad", "--root", str(tiny), "--out", str(tmp_path / "c"),
                                  "--no-progress"])
    assert r.exit_code == 1 and re.search(pattern, r.output), r.output
    assert "2 clips done" in r.output


def test_a_clip_that_fails_later_keeps_what_it_had(tiny, tmp_path):
    out = tmp_path / "s"
    run_extract(cfg(tiny, out))
    kept = checksums(out)
    _unreadable_video(tiny)
    result = run_extract(cfg(tiny, out))
    assert [u.unit for u in result.failed] == ["video_0005"] and len(result.skipped) == 2
    assert checksums(out) == kept  # nothing already written is lost
    write_clip(tiny, "video_0005")
    assert [u.unit for u in run_extract(cfg(tiny, out)).done] == ["video_0005"]
    assert checksums(out) == kept


def test_shards_of_the_built_in_sample_are_marked_synthetic(tmp_path):
    from pipeline.extract import sample_source
    from pipeline.sample import INFO_FILE, SOURCE, SampleConfig, write_sample
    from pipeline.shard_index import index_shards

    root = write_sample(SampleConfig(out=tmp_path / "JAAD", clips=1, frames=48, width=320, height=180))
    assert sample_source(root) == SOURCE and sample_source(tmp_path) == ""
    run_extract(ExtractConfig(dataset="jaad", root=root, out=tmp_path / "shards", frames=False, verbose=False))
    index = index_shards(tmp_path / "shards")
    assert len(index) and {h.source for h in index} == {SOURCE}  # every shard carries the mark
    (root / INFO_FILE).unlink()  # the same annotations, no longer the sample: the clips are redone, unmarked
    run_extract(ExtractConfig(dataset="jaad", root=root, out=tmp_path / "shards", frames=False, verbose=False))
    assert {h.source for h in index_shards(tmp_path / "shards")} == {""}


def test_a_folder_of_another_datasets_layout_is_named_as_such(tmp_path):
    from pipeline.sample import SampleConfig, write_sample

    root = write_sample(SampleConfig(out=tmp_path / "JAAD", clips=1, frames=48, width=320, height=180))
    assert (root / "annotations").is_dir()
    with pytest.raises(DatasetNotFound, match=r"has no PIE annotations: its layout is JAAD's, not PIE's \(use "
                                              r"--dataset jaad"):
        run_extract(ExtractConfig(dataset="pie", root=root, out=tmp_path / "s", verbose=False))
    r = CliRunner().invoke(prep, ["extract", "--dataset", "titan", "--root", str(root), "--out", str(tmp_path / "s")])
    assert r.exit_code == 2 and "its layout is JAAD's, not TITAN's" in r.output
