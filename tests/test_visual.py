"""Visual stage: crops and pooled flow statistics of known inputs, resume, parts, the CLI."""
import numpy as np
import pytest
from click.testing import CliRunner

from pipeline import schema
from pipeline.visual import VisualConfig, crop_frames, flow_statistics, run_visual
from tests.test_flow import H, W, write_track


def test_crop_is_centred_on_the_box_and_zero_outside_the_frame():
    frames = np.zeros((2, H, W, 3), np.uint8)
    frames[:, 100:140, 200:220] = 255  # a white 20x40 figure
    boxes = np.array([[200, 100, 220, 140], [0, 0, 20, 40]], np.float64)  # on it; at the corner
    crop = crop_frames(frames, boxes)
    assert crop.shape == (2, schema.CROP_SIZE, schema.CROP_SIZE, 3) and crop.dtype == np.uint8
    c = schema.CROP_SIZE // 2
    assert crop[0, c, c].min() == 255 and crop[0, 0, 0].max() == 0  # figure in the middle, street around
    assert crop[0, c, :].astype(int).sum() == crop[0, c, ::-1].astype(int).sum()  # symmetric about the centre
    assert crop[1].max() == 0  # nothing white near the top-left corner; the part outside the frame is zero


def test_flow_statistics_of_a_pan_and_a_moving_box():
    flow = np.zeros((2, 2, H, W), np.float32)
    flow[1, 0] = 3.0  # the camera pans: everything moves +3 px in x
    flow[1, 1, 100:140, 200:220] = -2.0  # the pedestrian also moves up inside the box
    boxes = np.array([[200, 100, 220, 140]] * 2, np.float64)
    stats = flow_statistics(flow, boxes)
    cols = list(schema.FLOW_STATS_COLUMNS)
    assert stats.shape == (2, 12) and not stats[0].any()
    for q in ("tl", "tr", "bl", "br"):
        assert stats[1, cols.index(f"quad_{q}_dx")] == pytest.approx(3.0)
    assert stats[1, cols.index("box_dy")] == pytest.approx(-2.0) and stats[1, cols.index("ring_dy")] == 0.0
    assert stats[1, cols.index("ring_dx")] == pytest.approx(3.0)


def test_stage_writes_once_skips_after_and_redoes_after_new_flow(tmp_path):
    from pipeline.flow import FlowConfig, run_flow

    p = write_track(tmp_path, "video_0001", "a", 0, 3)
    write_track(tmp_path, "video_0002", "b", 0, 3, frames=False)
    res = run_visual(VisualConfig(out=tmp_path, progress=False))
    assert res.ok and (res.written, res.without_frames, res.without_flow) == (1, 1, 1)
    with schema.open_shard(p) as f:
        assert f["crop"].shape == (3, 32, 32, 3) and "flow_stats" not in f
    assert run_visual(VisualConfig(out=tmp_path, progress=False)).skipped == 1
    run_flow(FlowConfig(out=tmp_path, method="farneback", progress=False, threads=1))
    res = run_visual(VisualConfig(out=tmp_path, progress=False))
    assert (res.written, res.without_flow) == (1, 0)
    schema.verify_shard(p)
    with schema.open_shard(p) as f:
        stats = f["flow_stats"][()]
    cols = list(schema.FLOW_STATS_COLUMNS)
    assert 2.0 < stats[1:, cols.index("quad_br_dx")].mean() < 4.0  # the test frames shift +3 px in x


def test_parts_and_cli(tmp_path):
    from cli import prep

    write_track(tmp_path, "video_0001", "a", 0, 3)
    write_track(tmp_path, "video_0002", "b", 0, 3)
    runner = CliRunner()
    r = runner.invoke(prep, ["visual", str(tmp_path), "--part", "1/2", "--no-progress"])
    assert r.exit_code == 0 and "1 shards written" in r.output, r.output
    r = runner.invoke(prep, ["visual", str(tmp_path), "--no-progress"])
    assert r.exit_code == 0 and "1 shards written, 1 already done" in r.output, r.output
    with pytest.raises(ValueError, match="1 <= K <= N"):
        VisualConfig(out=tmp_path, part=(0, 2))
