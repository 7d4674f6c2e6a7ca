"""Figures: right size, pixels changed where the lines are drawn, on frames and on a canvas; curves."""
import json
import math

import cv2
import numpy as np
import pytest

from model.evaluation.render import (BAR, BAR_ON, CANVAS, FIGURE_WIDTH, PAST, PREDICTED, THRESHOLD, TRUTH, RenderConfig,
                          compose_figure, draw_window, plot_training_curves, probability_panel, run_render)

TITLE_H = 58  # the title strip above the scene
from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def write_track(root, *, t=70, frames=False, size=(1280, 720)):
    x = (100 + 4.0 * np.arange(t)).astype(np.float32)
    seg = TrackSegment(
        dataset="jaad", clip="video_0001", ped_id="1b", segment=0, label="pedestrian", behavioural=True, fps=30.0,
        image_size=size, frames=np.arange(t, dtype=np.int32),
        boxes=np.stack([x, x * 0 + 300, x + 40, x * 0 + 420], 1), occlusion=np.zeros(t, np.int8),
        crossing=np.zeros(t, np.int8), groups={g: np.zeros((t, 1), np.float32) for g in PER_FRAME_GROUPS},
        attributes=np.zeros(1, np.float32), intention=math.nan, splits={"default": "test"},
    )
    img = np.zeros((t, schema.FRAME_HEIGHT, schema.FRAME_WIDTH, 3), np.uint8) if frames else None
    schema.write_shard(root / schema.shard_relpath("jaad", seg.clip, seg.ped_id, 0), seg, columns={},
                       manifest_version=1, frames=img)
    return root


def _has(img, colour, tol: int = 0) -> bool:
    """Some pixel of ``img`` is ``colour`` (within ``tol`` summed over channels: antialiased edges)."""
    return bool((np.abs(img.astype(int) - np.array(colour)).sum(axis=-1) <= tol).any())


def test_draw_window_marks_the_past_the_lines_and_the_boxes():
    canvas = np.zeros((200, 300, 3), np.uint8)
    past = np.array([[10 + 2 * k, 160, 30 + 2 * k, 180] for k in range(10)], float)  # centre y = 170
    truth = np.array([[50 + 4 * k, 40, 70 + 4 * k, 80] for k in range(20)], float)  # centre y = 60
    pred = np.array([[50 + 4 * k, 100, 70 + 4 * k, 140] for k in range(20)], float)  # centre y = 120
    img = draw_window(canvas, current_box=np.array([30, 40, 50, 80.0]), true_future=truth, pred_future=pred,
                      past=past)
    assert img.shape == canvas.shape and not canvas.any()  # drawn on a copy
    assert _has(img[55:66, 60:150], TRUTH)
    assert _has(img[115:126, 60:150], PREDICTED) and not _has(img[115:126, 60:150], TRUTH)
    assert _has(img[165:176, 20:40], PAST)
    assert _has(img[98:103, 126:148], PREDICTED, tol=60)  # the last predicted box: its top edge at y = 100
    assert not img[150:195, 200:290].any()  # away from every line and box: untouched


def test_probability_panel_has_its_scale_and_threshold():
    prob = np.linspace(0, 1, 45)
    panel = probability_panel(600, prob, fps=30, threshold=0.7)
    rows_with_threshold = np.nonzero((panel == THRESHOLD).all(axis=-1).sum(axis=1) > 100)[0]
    assert len(rows_with_threshold)  # the dashed threshold line spans the panel
    left, right = panel[:, 60:200], panel[:, 450:590]
    assert _has(left, BAR) and not _has(left, BAR_ON)  # below the threshold: not crossing
    assert _has(right, BAR_ON)  # at or above it: predicted crossing
    lower = probability_panel(600, prob, fps=30, threshold=0.3)
    y_low = np.nonzero((lower == THRESHOLD).all(axis=-1).sum(axis=1) > 100)[0]
    assert y_low.min() > rows_with_threshold.max()  # a lower threshold is drawn lower: a 0-1 scale upwards


def test_compose_figure_stacks_title_scene_key_and_panel():
    scene = np.zeros((100, 400, 3), np.uint8)
    with_panel = compose_figure(scene, title="t", subtitle="s", prob=np.full(15, 0.2), fps=30, threshold=0.5,
                                with_past=True, with_truth=True)
    without = compose_figure(scene, title="t", subtitle="s", prob=None, fps=30, threshold=0.5, with_past=True,
                             with_truth=True)
    assert with_panel.shape[1] == without.shape[1] == 400
    assert with_panel.shape[0] > without.shape[0] > 100 + TITLE_H
    assert (without[TITLE_H:TITLE_H + 100] == 0).all()  # the scene, below the title


def test_draw_window_checks_the_canvas():
    with pytest.raises(ValueError, match=r"uint8 \(H, W, 3\)"):
        draw_window(np.zeros((10, 10)), current_box=np.zeros(4), true_future=None, pred_future=np.zeros((2, 4)))


def test_render_on_a_canvas_of_the_original_size(tmp_path):
    shards = write_track(tmp_path / "shards")
    res = run_render(RenderConfig(shards=shards, out=tmp_path / "fig.png", video=tmp_path / "fig.mp4"))
    img = cv2.imread(str(res.png))
    f = FIGURE_WIDTH / 1280  # the plain canvas keeps the original aspect ratio at the figure's width
    scene_h = round(720 * f)
    assert img.shape[1] == FIGURE_WIDTH and img.shape[0] > TITLE_H + scene_h and not res.on_frames
    scene = img[TITLE_H:TITLE_H + scene_h]
    changed = (scene != np.array(CANVAS[::-1])).any(axis=-1)
    # the future centres of the first window: x from 100 + 4*16 + 20 onwards at y = 360 (original pixels)
    y = round(360 * f)
    assert changed[y - 5:y + 6, round(190 * f):round(330 * f)].any() and not changed[round(600 * f):, :].any()
    assert img[:TITLE_H].mean() > 200  # the title strip: dark text on a light ground
    cap = cv2.VideoCapture(str(res.video))
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == 16 + 45
    assert not list(tmp_path.glob(".*"))


def test_render_on_stored_frames_scales_the_boxes(tmp_path):
    shards = write_track(tmp_path / "shards", frames=True)
    res = run_render(RenderConfig(shards=shards, out=tmp_path / "fig.png"))
    img = cv2.imread(str(res.png))
    up = FIGURE_WIDTH / schema.FRAME_WIDTH  # the stored frame, upscaled
    scene_h = round(schema.FRAME_HEIGHT * up)
    assert img.shape[1] == FIGURE_WIDTH and img.shape[0] > TITLE_H + scene_h and res.on_frames
    ys, xs = np.nonzero(img[TITLE_H:TITLE_H + scene_h].any(axis=-1))  # the frames are black: what is drawn
    cy = 360 * schema.FRAME_HEIGHT / 720 * up
    assert abs(np.median(ys) - cy) < 15 * up and xs.max() < FIGURE_WIDTH * 0.4  # scaled, not original pixels


def test_render_errors_name_the_problem(tmp_path):
    shards = write_track(tmp_path / "shards")
    with pytest.raises(ValueError, match="index 9 is out of range"):
        run_render(RenderConfig(shards=shards, out=tmp_path / "f.png", index=9))
    with pytest.raises(ValueError, match="predicts no trajectory"):
        run_render(RenderConfig(shards=shards, out=tmp_path / "f.png", baseline="majority_class"))
    with pytest.raises(ValueError, match="must end in .png"):
        RenderConfig(shards=shards, out=tmp_path / "f.jpg")


def test_a_one_epoch_log_gets_whole_epoch_ticks(tmp_path):
    from model.evaluation.render import epoch_ticks

    assert epoch_ticks([1]) == [1] and epoch_ticks([1, 2, 3]) == [1, 2, 3] and epoch_ticks(list(range(1, 50))) == []
    log = tmp_path / "metrics.jsonl"
    log.write_text(json.dumps({"epoch": 1, "train_loss": 1.0, "val_loss": 1.1, "lr": 1e-3}) + "\n")
    assert plot_training_curves(log, tmp_path / "one.png") == ["train_loss", "val_loss", "lr"]


def test_training_curves(tmp_path):
    log = tmp_path / "metrics.jsonl"
    rows = [{"epoch": e, "train_loss": 1 / e, "val_loss": 1.2 / e, "lr": 1e-4, "val_ade": 30 / e, "val_fde": 60 / e,
             "val_f1": None if e == 1 else 0.5} for e in range(1, 5)]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    keys = plot_training_curves(log, tmp_path / "curves.png")
    assert keys == ["train_loss", "val_loss", "val_ade", "val_fde", "val_f1", "lr"]
    img = cv2.imread(str(tmp_path / "curves.png"))
    assert img.shape == (320, 1600, 3) and img.std() > 10
    log.write_text("not json\n")
    with pytest.raises(ValueError, match="metrics.jsonl: not JSON lines"):
        plot_training_curves(log, tmp_path / "c.png")


def test_the_command_line(tmp_path):
    from click.testing import CliRunner

    from cli import main

    shards = write_track(tmp_path / "shards")
    res = CliRunner().invoke(main, ["render", "window", str(shards), "--out", str(tmp_path / "f.png"),
                                    "--baseline", "linear_regression", "--horizon", "0.5"])
    assert res.exit_code == 0, res.output
    assert "linear regression: video_0001 pedestrian 1b from frame 0, on the plain canvas" in res.output
    assert cv2.imread(str(tmp_path / "f.png")).shape[1] == FIGURE_WIDTH
    missing = CliRunner().invoke(main, ["render", "curves", str(tmp_path / "f.png"), "--out", str(tmp_path / "c.png")])
    assert missing.exit_code == 2 and "not JSON lines" in missing.output


def test_the_reliability_diagram_from_an_evaluation_report(tmp_path):
    from click.testing import CliRunner

    from cli import main
    from model.evaluation import metrics as M
    from model.evaluation.render import plot_calibration

    rng = np.random.default_rng(0)
    prob = rng.random((200, 5))
    fc = (rng.random((200, 5)) < prob).astype(np.int8)
    rows = [{"method": "ptinet[best]", "source": "checkpoint", "decoding": "deterministic", "window_set": s,
             "inputs": "observable", "intention": M.intention_metrics(fc, prob)} for s in ("0.5s", "1.5s")]
    rows.append({"method": "constant_velocity", "source": "baseline", "decoding": "deterministic", "window_set": "1.5s",
                 "intention": None})
    report = tmp_path / "e.json"
    report.write_text(json.dumps({"results": rows, "protocol": {"name": "ptinet"}, "data": {"split": "test"}}))
    rel = rows[0]["intention"]["per_window"]["reliability"]
    assert sum(rel["count"]) == 200 and len(rel["edges"]) == 16
    assert plot_calibration(report, tmp_path / "c.png") == ["0.5s", "1.5s"]
    assert (tmp_path / "c.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="no crossing scores of 'constant_velocity'"):
        plot_calibration(report, tmp_path / "d.png", method="constant_velocity")
    res = CliRunner().invoke(main, ["render", "calibration", str(report), "--out", str(tmp_path / "e.png")])
    assert res.exit_code == 0 and "0.5s, 1.5s ->" in res.output
    (tmp_path / "bad.json").write_text("{")
    bad = CliRunner().invoke(main, ["render", "calibration", str(tmp_path / "bad.json"), "--out", str(tmp_path / "f.png")])
    assert bad.exit_code == 2 and "not a `ptinet evaluate --json` report" in bad.output
