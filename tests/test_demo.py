"""The demo end to end, cut down (3 short clips, 1 epoch, tiny network), through the command line."""
import json

import cv2
import pytest
import torch
from click.testing import CliRunner

from cli import main
from model.demo import DemoConfig
from model.render import FIGURE_WIDTH


def test_demo_end_to_end(tmp_path):
    torch.set_num_threads(1)
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--epochs", "1", "--clips", "3", "--frames", "72", "--samples", "0",
            "--tiny", "--threads", "1", "--no-progress"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "Farneback" in res.output or "RAFT" in res.output  # which flow method, said plainly
    assert res.output.startswith("disk: the demo writes about ")  # said before anything is written
    assert "(best baseline)" in res.output  # the model's ADE beside the best baseline's on the same windows
    for name in ("evaluation.json", "evaluation.md", "figure.png", "figure.mp4", "curves.png", "run/best.pt"):
        assert (out / name).is_file(), name
        assert str(out / name.split("/")[0]) in res.output
    ev = json.loads((out / "evaluation.json").read_text())
    methods = {r["method"] for r in ev["results"]}
    assert "ptinet[best]" in methods and "constant_velocity" in methods
    assert ev["data"]["audit"]["clips"]["test"] >= 1 and ev["checkpoint"]["sha256"]
    report = (out / "evaluation.md").read_text()
    assert report.startswith("# Evaluation (synthetic sample)") and "published:" not in report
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
