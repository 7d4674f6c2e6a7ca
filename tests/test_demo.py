"""The demo end to end, cut down (3 short clips, 1 epoch, tiny network), through the command line."""
import json
import re

import cv2
import pytest
import torch
from click.testing import CliRunner

from cli import main
from model.demo import DemoConfig
from model.evaluation.render import FIGURE_WIDTH


def test_demo_end_to_end(tmp_path):
    torch.set_num_threads(1)
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--epochs", "1", "--clips", "3", "--frames", "72", "--samples", "0",
            "--tiny", "--threads", "1", "--no-progress"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "Farneback" in res.output or "RAFT" in res.output  # which flow method, said plainly
    assert res.output.startswith("disk: the demo writes about ")  # said before anything is written
    estimate = float(re.search(r"(\d+) MB for best.pt and last.pt", res.output).group(1)) * 1e6
    written = sum((out / "run" / name).stat().st_size for name in ("best.pt", "last.pt"))
    assert abs(estimate - written) <= 0.15 * written + 1e6, (estimate, written)  # what it says is what it writes
    # the model beside the best baseline on the same windows, each with what it read
    assert "crossing F1 (1.5s, per window" in res.output and "[reads observable + crop + flow_stats]" in res.output
    assert "best baseline constant_velocity" in res.output or "best baseline linear_regression" in res.output
    for name in ("evaluation.json", "evaluation.md", "figure.png", "figure.mp4", "curves.png", "run/best.pt"):
        assert (out / name).is_file(), name
        assert str(out / name.split("/")[0]) in res.output
    ev = json.loads((out / "evaluation.json").read_text())
    methods = {r["method"] for r in ev["results"]}
    assert "ptinet[best]" in methods and "constant_velocity" in methods
    assert ev["data"]["audit"]["clips"]["test"] >= 1 and ev["checkpoint"]["sha256"]
    report = (out / "evaluation.md").read_text()
    assert report.startswith("# Evaluation (synthetic sample)") and "published:" not in report
    assert "| ptinet[best] | observable + crop + flow_stats |" in report  # the inputs column names every input
    assert "(the onset test window that moves most)" in res.output
    assert re.search(r"ADE on the (\d+ )?onset windows \(1.5s, the first step in the future\): (model [\d.]+ px; "
                     r"constant velocity [\d.]+ px|no test window has one)", res.output)
    assert ev["data"]["source"] and "synthetic" in ev["data"]["source"][0]
    figure = cv2.imread(str(out / "figure.png"))
    assert figure.shape[1] == FIGURE_WIDTH and figure.shape[0] > FIGURE_WIDTH * 240 / 420  # upscaled, titled
    assert "on the stored frame" in res.output
    rerun = CliRunner().invoke(main, args)  # every stage resumes; training is already done
    assert rerun.exit_code == 0, rerun.output
    assert "0 clips computed" in rerun.output or "already done" in rerun.output


def test_demo_config_refuses_too_few_clips(tmp_path):
    with pytest.raises(ValueError, match="one each for train, val and test"):
        DemoConfig(out=tmp_path, clips=2)


@pytest.mark.slow  # about 4 min on an idle 2-core CPU (6 clips of 150 frames, 10 epochs)
def test_the_default_demo_model_beats_its_best_baseline_on_crossing(tmp_path):
    """Only the camera shows the raised sign: the lean model with the crop must beat every baseline, and
    "always crossing", on the sample's crossing (the demo's first impression, issue 30), and constant
    velocity on the onset windows' ADE by 30 %."""
    from model.demo import run_demo

    torch.set_num_threads(1)
    result = run_demo(DemoConfig(out=tmp_path / "demo", threads=1, progress=False), say=lambda line: None)
    c = result.crossing
    assert c["model"] > max(c["baseline"], c["always"]) + 0.1, c
    # and its path follows the crossing it foresees: at least 30 % below constant velocity where the first
    # step is in the future (the trajectory decoder reads the crossing head's probability)
    o = result.onset
    assert o["windows"] > 0 and o["model"] <= 0.7 * o["cv"], o


def test_the_summary_prints_the_digits_that_order_two_figures_or_says_they_tie():
    from model.demo import ordered

    assert ordered(13.03, 13.0, digits=1) == ("13.03", "13.00", "")  # 13.0 and 13.0 would hide the order
    assert ordered(13.4, 12.1, digits=1) == ("13.4", "12.1", "")
    assert ordered(0.5, 0.5, digits=2) == ("0.50", "0.50", " (ties)")
