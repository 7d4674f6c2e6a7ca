"""Flow stage: convention, OpenCV accuracy on known shifts, RAFT plumbing, fan-out, resume, atomicity."""
import hashlib
import json
import math

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from torchvision.models import optical_flow

from pipeline import flow as flowmod
from pipeline import schema
from pipeline.flow import FlowConfig, run_flow
from pipeline.shard_index import FlowMismatch, index_shards, read_header
from pipeline.raft import MissingWeights
from pipeline.record import PER_FRAME_GROUPS, TrackSegment

H, W = schema.FRAME_HEIGHT, schema.FRAME_WIDTH
SHIFT = (3, -2)  # content moves by +3 px in x and -2 px in y per frame
MARGIN = 32


def textured(seed=0) -> np.ndarray:
    """A smooth random RGB texture larger than a frame, so shifted crops stay inside it."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, ((H + 2 * MARGIN) // 4, (W + 2 * MARGIN) // 4, 3), dtype=np.uint8)
    big = cv2.resize(small, (W + 2 * MARGIN, H + 2 * MARGIN), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(big, (0, 0), 1.0)


def shifted_frames(first: int, n: int, shift=SHIFT, seed=0) -> np.ndarray:
    """Frames ``first .. first+n-1`` of a clip whose content moves by ``shift`` px per frame number."""
    base, (dx, dy) = textured(seed), shift
    if (first + n - 1) * max(abs(dx), abs(dy)) > MARGIN:
        raise ValueError(f"frames up to {first + n - 1} shift beyond the {MARGIN} px margin")
    return np.stack([base[MARGIN - k * dy : MARGIN - k * dy + H, MARGIN - k * dx : MARGIN - k * dx + W]
                     for k in range(first, first + n)])


def write_track(out, clip, ped, first, n, *, frames=True, seed=0):
    t = n
    seg = TrackSegment(
        dataset="jaad", clip=clip, ped_id=ped, segment=0, label="pedestrian", behavioural=True, fps=30.0,
        image_size=(1920, 1080), frames=np.arange(first, first + t, dtype=np.int32),
        boxes=np.tile(np.array([10, 20, 50, 120], np.float32), (t, 1)), occlusion=np.zeros(t, np.int8),
        crossing=np.zeros(t, np.int8), groups={g: np.zeros((t, 2), np.float32) for g in PER_FRAME_GROUPS},
        attributes=np.array([1, math.nan], np.float32), intention=0.0, splits={"default": "train"},
    )
    p = out / schema.shard_relpath("jaad", clip, ped, 0)
    schema.write_shard(p, seg, columns={"behaviour": ["a", "b"]}, manifest_version=1,
                       frames=shifted_frames(first, n, seed=seed) if frames else None)
    return p


def cfg(out, **kw):
    kw.setdefault("method", "farneback")
    return FlowConfig(out=out, progress=False, threads=1, **kw)


def file_sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def interior(flow):
    return flow[..., 20:-20, 20:-20]


@pytest.mark.parametrize("estimator", [flowmod.FarnebackFlow, flowmod.DISFlow])
def test_opencv_recovers_a_known_shift(estimator):
    """Second frame = first shifted by (3, -2) px: within 0.25 px everywhere and 0.05 px on average, 20 px in."""
    f = shifted_frames(0, 2)
    fl = estimator()(f[:1], f[1:])
    assert fl.shape == (1, 2, H, W) and fl.dtype == np.float32
    err = np.abs(interior(fl[0]) - np.array(SHIFT, np.float32)[:, None, None])
    assert err.max() < 0.25 and err.mean() < 0.05


def test_shapes_convention_and_meta(tmp_path):
    p = write_track(tmp_path, "video_0001", "p1", 2, 4)
    frames_before = schema.open_shard(p)["frames"][()]
    res = run_flow(cfg(tmp_path))
    assert res.ok and (res.clips_done, res.shards_written, res.pairs_computed) == (1, 1, 3)
    schema.verify_shard(p)
    with schema.open_shard(p) as f:
        fl = schema.read_flow(f)
        assert f["flow"].dtype == schema.FLOW_DTYPE and f["flow"].chunks == schema.FLOW_CHUNK
        np.testing.assert_array_equal(f["frames"][()], frames_before)
        meta = json.loads(f.attrs["flow_meta"])
    assert fl.shape == (4, 2, H, W) and fl.dtype == np.float32
    assert not fl[0].any(), "flow[0] is zero by convention"
    for t in (1, 2, 3):  # flow[t] goes from frame t-1 to frame t: the content's shift, not its negative
        np.testing.assert_allclose(np.median(interior(fl[t]), axis=(1, 2)), SHIFT, atol=0.05)
    assert meta["method"] == "farneback" and meta["params"] == flowmod.FARNEBACK_PARAMS
    assert meta["encoding"] == schema.FLOW_ENCODING and "opencv" in meta["versions"]


def test_encoding_round_trip_error_and_range():
    rng = np.random.default_rng(0)
    fl = rng.uniform(-400, 400, (2, H, W)).astype(np.float32)
    back = schema.encode_flow(fl).astype(np.float32) / schema.FLOW_SCALE
    assert np.abs(back - fl).max() <= 0.5 / schema.FLOW_SCALE + 1e-6
    with pytest.raises(ValueError, match="expected"):
        schema.encode_flow(fl[:, :10])
    with pytest.raises(ValueError, match="non-finite"):
        schema.encode_flow(np.full((2, H, W), np.nan, np.float32))


def test_each_pair_once_per_clip_and_fanned_out(tmp_path, monkeypatch):
    a = write_track(tmp_path, "video_0001", "a", 0, 6)  # frames 0..5
    b = write_track(tmp_path, "video_0001", "b", 3, 6)  # frames 3..8, overlaps 3..5
    write_track(tmp_path, "video_0002", "c", 0, 3)
    calls = []
    real = flowmod.FarnebackFlow.__call__
    monkeypatch.setattr(flowmod.FarnebackFlow, "__call__", lambda self, x, y: calls.append(len(x)) or real(self, x, y))
    res = run_flow(cfg(tmp_path, batch_size=3))
    # clip 1: distinct pairs t = 1..8 (8), used by a at 1..5 and by b at 4..8 (10); clip 2: 2 pairs
    assert (res.pairs_computed, res.pairs_used, sum(calls)) == (10, 12, 10)
    assert max(calls) <= 3
    with schema.open_shard(a) as fa, schema.open_shard(b) as fb:
        np.testing.assert_array_equal(fa["flow"][4:6], fb["flow"][1:3])  # frames 4, 5 in both
        assert not fb["flow"][0].any(), "b's first frame (3) gets zero although a holds frame 2"


def test_shards_without_frames_are_counted_not_failed(tmp_path):
    write_track(tmp_path, "video_0001", "a", 0, 3)
    bare = write_track(tmp_path, "video_0002", "b", 0, 3, frames=False)
    res = run_flow(cfg(tmp_path))
    assert res.ok and res.shards_without_frames == 1 and res.clips_done == 1
    assert "1 shards have no frames; run extract with videos" in res.summary().splitlines()
    assert read_header(bare).flow_signature is None


def test_rerun_skips_and_changed_parameter_recomputes(tmp_path):
    p = write_track(tmp_path, "video_0001", "a", 0, 3)
    first = run_flow(cfg(tmp_path))
    again = run_flow(cfg(tmp_path))
    assert (again.clips_skipped, again.clips_done, again.pairs_computed) == (1, 0, 0)
    sig_f = read_header(p).flow_signature
    changed = run_flow(cfg(tmp_path, method="dis"))
    assert (changed.clips_done, changed.pairs_computed) == (1, 2)
    assert read_header(p).flow_signature != sig_f and json.loads(read_header(p).flow_signature)["method"] == "dis"
    assert first.signature == sig_f and changed.signature == read_header(p).flow_signature


def test_changed_frames_recompute(tmp_path):
    write_track(tmp_path, "video_0001", "a", 0, 3)
    run_flow(cfg(tmp_path))
    write_track(tmp_path, "video_0001", "a", 0, 3, seed=1)  # extract rewrote the shard: new frames, no flow
    res = run_flow(cfg(tmp_path))
    assert res.clips_done == 1 and res.clips_skipped == 0


def test_failed_clip_does_not_stop_others_and_resumes(tmp_path, monkeypatch):
    for i in (1, 2, 3):
        write_track(tmp_path, f"video_000{i}", "a", 0, 3)
    real, seen = schema.adding_flow, []

    def failing(path, *, meta):
        seen.append(path)
        if "video_0002" in str(path):
            raise OSError(f"{path}: disk full (simulated)")
        return real(path, meta=meta)

    monkeypatch.setattr(schema, "adding_flow", failing)
    res = run_flow(cfg(tmp_path))
    assert not res.ok and res.clips_done == 2 and res.failures[0][0] == "video_0002"
    assert "disk full" in res.failures[0][1]
    monkeypatch.setattr(schema, "adding_flow", real)
    res = run_flow(cfg(tmp_path))
    assert res.ok and (res.clips_skipped, res.clips_done, res.pairs_computed) == (2, 1, 2)


def test_killed_mid_write_leaves_shards_as_they_were(tmp_path, monkeypatch):
    a = write_track(tmp_path, "video_0001", "a", 0, 5)
    b = write_track(tmp_path, "video_0001", "b", 1, 5)
    before = {p: file_sha(p) for p in (a, b)}
    real_encode, n = schema.encode_flow, []

    def dying(flow):
        n.append(1)
        if len(n) == 3:
            raise KeyboardInterrupt  # the run is killed while both shards' rebuilds are open
        return real_encode(flow)

    monkeypatch.setattr(schema, "encode_flow", dying)
    with pytest.raises(KeyboardInterrupt):
        run_flow(cfg(tmp_path, batch_size=2))
    assert {p: file_sha(p) for p in (a, b)} == before
    assert not [p for p in tmp_path.rglob("*.tmp")], "no temporary copies left behind"
    monkeypatch.setattr(schema, "encode_flow", real_encode)
    res = run_flow(cfg(tmp_path))
    assert res.ok and res.clips_done == 1 and res.shards_written == 2


def test_the_index_names_two_shards_whose_flow_disagrees(tmp_path):
    a = write_track(tmp_path / "x", "video_0001", "a", 0, 3)
    b = write_track(tmp_path / "y", "video_0001", "b", 0, 3)
    c = write_track(tmp_path / "z", "video_0001", "c", 0, 3)
    assert index_shards([a, b]).flow_signature() is None
    run_flow(cfg(tmp_path / "x"))
    run_flow(cfg(tmp_path / "y"))
    run_flow(cfg(tmp_path / "z", method="dis"))
    assert index_shards([a, b]).flow_signature() == read_header(a).flow_signature
    with pytest.raises(FlowMismatch) as e:
        index_shards([a, b, c]).flow_signature()
    assert str(a) in str(e.value) and str(c) in str(e.value) and "dis" in str(e.value)


def _save_random_raft(path, model):
    torch.manual_seed(0)
    builder = optical_flow.raft_small if model == "raft_small" else optical_flow.raft_large
    torch.save(builder(weights=None).state_dict(), path)
    return path


@pytest.mark.parametrize("model", ["raft_small", pytest.param("raft_large", marks=pytest.mark.slow)])
def test_raft_end_to_end_with_random_weights(tmp_path, model):
    """Plumbing only: the real torchvision RAFT with RANDOMLY initialised weights, loaded from a saved state
    dict, runs through the stage and writes finite flow of the right shape; its values mean nothing."""
    weights = _save_random_raft(tmp_path / f"{model}.pth", model)
    p = write_track(tmp_path / "shards", "video_0001", "a", 0, 3)
    res = run_flow(cfg(tmp_path / "shards", method="raft", model=model, weights=weights, num_flow_updates=2,
                       batch_size=2))
    assert res.ok and res.pairs_computed == 2
    with schema.open_shard(p) as f:
        fl = schema.read_flow(f)
        meta = json.loads(f.attrs["flow_meta"])
    assert fl.shape == (3, 2, H, W) and np.isfinite(fl).all() and not fl[0].any() and fl[1:].any()
    assert meta["model"] == model and meta["params"] == {"num_flow_updates": 2}
    assert meta["weights_sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()


def test_missing_weights_stop_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    write_track(tmp_path / "shards", "video_0001", "a", 0, 3)
    with pytest.raises(MissingWeights) as e:
        run_flow(cfg(tmp_path / "shards", method="raft", model="raft_small"))
    msg = str(e.value)
    assert "--weights" in msg and str(tmp_path / "torch_home" / "hub" / "checkpoints") in msg
    assert not (tmp_path / "shards" / ".ptinet").exists(), "nothing was started"


def test_cli_flow(tmp_path, monkeypatch):
    from cli import prep

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    write_track(tmp_path / "s", "video_0001", "a", 0, 3)
    write_track(tmp_path / "s", "video_0002", "b", 0, 3, frames=False)
    runner = CliRunner()
    r = runner.invoke(prep, ["flow", str(tmp_path / "s"), "--method", "farneback", "--threads", "1", "--no-progress"])
    assert r.exit_code == 0, r.output
    assert "1 clips computed" in r.output and "1 shards have no frames" in r.output
    r = runner.invoke(prep, ["flow", str(tmp_path / "s"), "--method", "raft", "--model", "raft_small"])
    assert r.exit_code == 2 and "--weights" in r.output
    assert "--num-flow-updates" in runner.invoke(prep, ["flow", "--help"]).output
    r = runner.invoke(prep, ["flow", str(tmp_path / "s"), "--method", "farneback", "--part", "2/2", "--no-progress"])
    assert r.exit_code == 0 and "0 clips computed" in r.output, r.output  # the one clip with frames is part 1's
    r = runner.invoke(prep, ["flow", str(tmp_path / "s"), "--method", "farneback", "--part", "3/2"])
    assert r.exit_code == 2 and "1 <= K <= N" in r.output


def test_non_finite_flow_fails_the_clip_naming_the_shard(tmp_path, monkeypatch):
    p = write_track(tmp_path, "video_0001", "a", 0, 3)
    before = file_sha(p)
    monkeypatch.setattr(flowmod.FarnebackFlow, "__call__", lambda self, x, y: np.full((len(x), 2, H, W), np.nan))
    res = run_flow(cfg(tmp_path))
    assert not res.ok and str(p) in res.failures[0][1] and "non-finite" in res.failures[0][1]
    assert file_sha(p) == before


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    from pipeline.resume import StageBusy, stage_lock

    write_track(tmp_path, "video_0001", "a", 0, 3)
    with stage_lock(tmp_path, "flow"), pytest.raises(StageBusy, match="another `flow` run"):
        run_flow(cfg(tmp_path))


def test_on_the_built_in_sample_flow_follows_the_boxes(tmp_path):
    """Sample (rendered JAAD clip) -> extract -> flow (DIS): inside each moving pedestrian's box the median
    flow has the box's direction and roughly its speed; inside a standing one's it is near zero."""
    from pipeline.extract import ExtractConfig, run_extract
    from pipeline.sample import SampleConfig, write_sample

    root = write_sample(SampleConfig(out=tmp_path / "JAAD", clips=1, frames=48, width=320, height=180))
    run_extract(ExtractConfig(dataset="jaad", root=root, out=tmp_path / "shards", verbose=False))
    res = run_flow(cfg(tmp_path / "shards", method="dis"))
    assert res.ok and res.clips_done == 1 and res.pairs_computed < res.pairs_used  # tracks share frames
    moving = 0
    for p in schema.list_shards(tmp_path / "shards"):
        schema.verify_shard(p)
        with schema.open_shard(p) as f:
            fl, boxes = schema.read_flow(f), f["boxes"][()]
            scale = np.array([W / f.attrs["image_width"], H / f.attrs["image_height"]] * 2, np.float32)
        b = boxes * scale
        box_dx = np.diff((b[:, 0] + b[:, 2]) / 2).mean()
        flow_dx = np.mean([np.median(fl[t, 0, int(y1):int(y2), int(x1):int(x2)])
                           for t, (x1, y1, x2, y2) in enumerate(b) if t])
        if abs(box_dx) > 1:
            moving += 1
            assert np.sign(flow_dx) == np.sign(box_dx) and 0.4 < flow_dx / box_dx < 1.5, (p, box_dx, flow_dx)
        elif box_dx == 0:
            assert abs(flow_dx) < 0.5, (p, flow_dx)
    assert moving >= 2


KILLED_RUN = """
import sys, time
from pathlib import Path
from pipeline import flow
real = flow.FarnebackFlow.__call__
def slow(self, a, b):
    time.sleep(0.3)
    return real(self, a, b)
flow.FarnebackFlow.__call__ = slow
flow.run_flow(flow.FlowConfig(out=Path(sys.argv[1]), method="farneback", batch_size=1, threads=1, progress=False))
"""


@pytest.mark.slow
def test_sigkill_mid_run_leaves_each_shard_as_it_was_or_complete(tmp_path):
    import subprocess
    import sys
    import time

    paths = [write_track(tmp_path, f"video_000{i}", "a", 0, 5) for i in (1, 2, 3)]
    before = {p: file_sha(p) for p in paths}
    proc = subprocess.Popen([sys.executable, "-c", KILLED_RUN, str(tmp_path)])
    records = tmp_path / ".ptinet" / "flow"
    deadline = time.monotonic() + 120
    while not (records.exists() and any(records.glob("*.json"))) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # into the second clip
    proc.kill()
    proc.wait()
    states = []
    for p in paths:
        if file_sha(p) == before[p]:
            states.append("as it was")
        else:
            schema.verify_shard(p)
            assert read_header(p).flow_signature is not None
            states.append("complete")
    assert "complete" in states and "as it was" in states, states
    res = run_flow(cfg(tmp_path))
    assert res.ok and res.clips_skipped == states.count("complete") and res.clips_done == states.count("as it was")


def test_annotation_only_shards_are_a_usage_error_with_the_fix(tmp_path):
    from cli import prep

    write_track(tmp_path / "s", "video_0002", "b", 0, 3, frames=False)
    with pytest.raises(ValueError, match="none of its 1 shards has frames"):
        run_flow(cfg(tmp_path / "s"))
    r = CliRunner().invoke(prep, ["flow", str(tmp_path / "s"), "--method", "farneback", "--no-progress"])
    assert r.exit_code == 2 and "extract them again with the videos present" in r.output


def _shard_checksums(out) -> dict[str, str]:
    result = {}
    for p in schema.list_shards(out):
        with schema.open_shard(p) as f:
            result[p.relative_to(out).as_posix()] = str(f.attrs["checksum"])
    return result


def _check_parts_equal_one_run(full, parts, n_clips):
    """Flow once on ``full`` and as parts 1/2 then 2/2 on ``parts`` (a copy of the same shards): same shards."""
    from pipeline.resume import ResumeLog

    extracted = _shard_checksums(full)
    whole = run_flow(cfg(full))
    assert whole.ok and whole.clips_done == n_clips
    one = run_flow(cfg(parts, part=(1, 2)))
    assert one.ok and one.clips_done == (n_clips + 1) // 2
    between = _shard_checksums(parts)
    assert 0 < sum(between[k] != extracted[k] for k in extracted) < len(extracted), "part 1 did some clips only"
    two = run_flow(cfg(parts, part=(2, 2)))
    assert two.ok and two.clips_done == n_clips // 2
    assert len({r.unit for r in ResumeLog(parts, "flow").records() if r.status == "done"}) == n_clips
    assert _shard_checksums(parts) == _shard_checksums(full)
    assert all(v != extracted[k] for k, v in _shard_checksums(full).items()), "every shard got its flow"
    assert run_flow(cfg(parts, part=(1, 2))).clips_skipped == (n_clips + 1) // 2  # a part's rerun skips its clips


def test_parts_together_write_exactly_the_shards_of_one_run(tmp_path):
    for root in (tmp_path / "full", tmp_path / "parts"):
        for k, clip in enumerate(("video_0001", "video_0002", "video_0003")):
            write_track(root, clip, "a", k, 3, seed=k)
            write_track(root, clip, "b", k + 1, 4, seed=k)
    _check_parts_equal_one_run(tmp_path / "full", tmp_path / "parts", 3)


@pytest.mark.slow
def test_on_the_built_in_sample_parts_write_exactly_the_shards_of_one_run(tmp_path):
    """Built-in sample (3 rendered clips) -> extract -> Farneback flow, whole and in two parts (~60 s)."""
    import shutil

    from pipeline.extract import ExtractConfig, run_extract
    from pipeline.sample import SampleConfig, write_sample

    root = write_sample(SampleConfig(out=tmp_path / "JAAD", clips=3, frames=48, width=320, height=180))
    run_extract(ExtractConfig(dataset="jaad", root=root, out=tmp_path / "full", verbose=False))
    shutil.copytree(tmp_path / "full", tmp_path / "parts")
    _check_parts_equal_one_run(tmp_path / "full", tmp_path / "parts", 3)


def test_parts_run_side_by_side_but_not_beside_a_whole_run(tmp_path):
    from pipeline.resume import StageBusy, stage_lock

    write_track(tmp_path, "video_0001", "a", 0, 3)
    write_track(tmp_path, "video_0002", "b", 0, 3)
    with stage_lock(tmp_path, "flow", part=(1, 2)):
        res = run_flow(cfg(tmp_path, part=(2, 2)))
        assert res.ok and res.clips_done == 1
        with pytest.raises(StageBusy, match="another `flow.part1of2` run"):
            run_flow(cfg(tmp_path))
    with pytest.raises(ValueError, match="1 <= K <= N, got 3/2"):
        cfg(tmp_path, part=(3, 2))


def test_flow_on_a_folder_without_shards_says_so_before_asking_for_weights(tmp_path):
    from click.testing import CliRunner

    from cli import prep

    res = CliRunner().invoke(prep, ["flow", str(tmp_path), "--method", "raft", "--weights", str(tmp_path / "none.pth")])
    assert res.exit_code == 2 and "no shards (*.h5)" in res.output and "weights" not in res.output
