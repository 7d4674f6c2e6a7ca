"""model.serving.export and `ptinet export`: TorchScript (and ONNX where installed) equal eager on real JAAD windows."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.serving.export import SUFFIXES, export_checkpoint, load_exported
from model.network.infer import array_batch
from model.serving.predict import window_spec
from model.zoo import resolve


ZOO_NAMES = {"observable": "pie-observable", "annotated": "ptinet-annotated"}
CHECKPOINTS = {k: resolve(name) for k, name in ZOO_NAMES.items()}
HAS_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript", "onnxruntime"))


def real_windows(shards: Path, checkpoint: Path):
    from pipeline.shard_index import index_shards, read_tracks
    from model.windows.cut import cut_windows

    model, config = model_from_checkpoint(load_checkpoint(checkpoint))
    spec = window_spec(config, 45, cut="training", stride=8)
    windows = cut_windows(read_tracks(index_shards(shards)), spec)
    assert len(windows) > 20
    return model, windows


def check(fmt: str, name: str, shards: Path, tmp_path: Path, checkpoint: Path | None = None) -> None:
    torch.set_num_threads(1)
    checkpoint = checkpoint or CHECKPOINTS[name]
    out = tmp_path / ("m" + SUFFIXES[fmt])
    about = export_checkpoint(checkpoint, out, fmt=fmt)
    model, windows = real_windows(shards, checkpoint)
    assert about["inputs"][:2] == ["obs_boxes", "image_size"] and about["horizon"] == 45
    forward, _ = load_exported(out)
    batch = array_batch(windows, slice(0, len(windows)))  # another batch size than the example it was traced on
    with torch.no_grad():
        eager = model(batch, horizon=45, sample=False)
        boxes, prob = forward(batch)
    assert boxes.shape == eager["boxes"].shape
    error = (boxes.double() - eager["boxes"].double()).abs()
    # 1e-3 px for every format (issue 29): float32 torch differs from itself by 5.7e-5 px between batch sizes,
    # and other kernels (ONNX Runtime's) round otherwise again; the measured maximum is printed (pytest -s)
    print(f"{fmt} {name}: max |exported - eager| = {float(error.max()):.3g} px over {len(windows)} windows")
    assert float(error.max()) <= 1e-3, f"{float(error.max()):.3g} px"
    assert float((prob.double() - torch.sigmoid(eager["cross_logit"]).double()).abs().max()) <= 1e-6
    assert float((eager["boxes"][:, -1] - eager["boxes"][:, 0]).abs().max()) > 10


@pytest.mark.parametrize("name", list(CHECKPOINTS))
@pytest.mark.parametrize("fmt", ["torchscript", "export"])
def test_export_equals_eager_on_real_windows(jaad_test_clip, name, fmt, tmp_path):
    check(fmt, name, jaad_test_clip[1], tmp_path)


@pytest.mark.slow  # AOTInductor compiles the 45 unrolled decoder steps to C++ with gcc: minutes on a CPU
def test_aoti_package_equals_eager_on_real_windows(jaad_test_clip, tmp_path):
    check("aoti", "observable", jaad_test_clip[1], tmp_path)


def test_a_format_is_known_by_its_file_name(tmp_path):
    with pytest.raises(ValueError, match="a export file's name ends in .pt2"):
        export_checkpoint(CHECKPOINTS["observable"], tmp_path / "m.pt", fmt="export")
    with pytest.raises(ValueError, match="a torchscript file's name ends in .pt"):
        export_checkpoint(CHECKPOINTS["observable"], tmp_path / "m.onnx", fmt="torchscript")
    assert not list(tmp_path.iterdir())


def test_stream_runs_an_export_of_its_own_checkpoint_only(tmp_path):
    import json

    from click.testing import CliRunner

    from cli import main
    from pipeline.resume import sha256_file

    export_checkpoint(CHECKPOINTS["observable"], tmp_path / "m.pt2", fmt="export")
    lines = "".join(json.dumps({"frame": f, "tracks": {"7": [100.0 + 3 * f, 400.0, 150.0 + 3 * f, 520.0]},
                                "ego": [1]}) + "\n" for f in range(15))
    eager = CliRunner().invoke(main, ["stream", ZOO_NAMES["observable"]], input=lines)
    exported = CliRunner().invoke(main, ["stream", ZOO_NAMES["observable"], "--exported", str(tmp_path / "m.pt2")],
                                  input=lines)
    assert eager.exit_code == exported.exit_code == 0, exported.output
    a, b = (json.loads(r.stdout.splitlines()[-1])["predictions"]["7"] for r in (eager, exported))
    assert np.abs(np.asarray(a["boxes"]) - np.asarray(b["boxes"])).max() <= 1e-3
    assert sha256_file(CHECKPOINTS["observable"]) != sha256_file(CHECKPOINTS["annotated"])
    other = CliRunner().invoke(main, ["stream", ZOO_NAMES["annotated"], "--exported", str(tmp_path / "m.pt2")],
                               input=lines)
    assert other.exit_code == 2 and "exported from another checkpoint" in other.output


def test_an_exported_predictor_runs_the_ready_tracks_alone(tmp_path):
    """Not padded to MIN_ROWS as the eager model is (issue 29: padding made a 1-track update 8 times its
    arithmetic), and within 1e-3 px of the eager predictor."""
    from model.network.infer import MIN_ROWS
    from model.serving.online import Predictor

    export_checkpoint(CHECKPOINTS["observable"], tmp_path / "m.pt2", fmt="export")
    forward, _ = load_exported(tmp_path / "m.pt2")
    rows = []

    def counting(batch):
        rows.append(len(batch["obs_boxes"]))
        return forward(batch)

    eager, exported = Predictor.from_checkpoint(CHECKPOINTS["observable"]), Predictor.from_checkpoint(CHECKPOINTS["observable"])
    exported.run_exported(counting)
    for f in range(eager.obs_len + 2):
        tracks = {"a": [100.0 + 3 * f, 400.0, 150.0 + 3 * f, 520.0]}
        if f >= 2:
            tracks["b"] = [900.0 - 2 * f, 380.0, 950.0 - 2 * f, 500.0]
        want, got = (p.update(f, tracks, ego=[1]) for p in (eager, exported))
        assert set(want) == set(got)
        for t in want:
            assert np.abs(want[t].boxes - got[t].boxes).max() <= 1e-3
            assert np.abs(want[t].crossing_prob - got[t].crossing_prob).max() <= 1e-6
    assert rows == [1, 1, 2] and MIN_ROWS > 2  # "a" ready alone, then "a" again, then both


@pytest.mark.skipif(not HAS_ONNX, reason="onnx, onnxscript and onnxruntime are not installed (pip install 'ptinet[onnx]')")
@pytest.mark.slow  # the dynamo export of 45 unrolled decoder steps takes minutes on a CPU
def test_onnx_export_equals_eager_on_real_windows(jaad_test_clip, tmp_path):
    check("onnx", "observable", jaad_test_clip[1], tmp_path)


def test_the_command_line_and_what_does_not_export(tmp_path):
    from click.testing import CliRunner

    from cli import main

    res = CliRunner().invoke(main, ["export", ZOO_NAMES["observable"], "--format", "torchscript",
                                    "--out", str(tmp_path / "m.pt"), "--horizon-frames", "15"])
    assert res.exit_code == 0, res.output
    assert "inputs obs_boxes, image_size, ego; observe 15, predict 15 frames" in res.output
    forward, about = load_exported(tmp_path / "m.pt")
    assert about["horizon"] == 15 and about["input_set"] == "observable"
    from model.network.config import ModelConfig
    from model.serving.export import TensorPTINet
    from model.network.ptinet import build_ptinet

    with pytest.raises(ValueError, match="reads frames"):
        TensorPTINet(model=build_ptinet(ModelConfig(hidden=8, latent=4, decoder_hidden=8, use_frames=True,
                                                    conv_filters=2, frame_feature=4, frame_downsample=8)), horizon=3)


@pytest.mark.parametrize("fmt", ["torchscript", "export"])
def test_an_export_says_nothing_it_always_says(tmp_path, fmt):
    """The tracer's shape-check notes, torch.export's nn.LSTM note and torch's TorchScript deprecation notice
    are expected; silenced."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_checkpoint(CHECKPOINTS["observable"], tmp_path / f"m{SUFFIXES[fmt]}", fmt=fmt)
        load_exported(tmp_path / f"m{SUFFIXES[fmt]}")
    assert [str(w.message) for w in caught] == []


@pytest.mark.skipif(not HAS_ONNX, reason="onnx, onnxscript and onnxruntime are not installed (pip install 'ptinet[onnx]')")
@pytest.mark.slow  # the dynamo export takes about a minute on a CPU
def test_an_onnx_export_says_nothing_it_always_says(tmp_path, capfd):
    """The ONNX exporter's notes on this graph (its shape checks, the one batch dimension, its progress lines)
    are expected; silenced, while any other warning would still show."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_checkpoint(CHECKPOINTS["observable"], tmp_path / "m.onnx", fmt="onnx")
    assert [str(w.message) for w in caught] == []
    assert "[torch.onnx]" not in capfd.readouterr().out


@pytest.mark.parametrize("fmt", ["torchscript"])  # torch.export: tests/test_online.py, through the predictor
def test_a_trajectory_reading_the_crossing_probability_exports(fmt, tmp_path):
    """trajectory_reads_crossing on: the export equals the eager model within 1e-3 px on another batch size
    than it was traced with, and its boxes are not constant velocity's (the crossing path is in the graph)."""
    from inputkit import crossing_reading_checkpoint

    from model.serving.export import example_inputs

    torch.set_num_threads(1)
    path = crossing_reading_checkpoint(tmp_path / "ckpt.pt")
    export_checkpoint(path, tmp_path / ("m" + SUFFIXES[fmt]), fmt=fmt)
    model, config = model_from_checkpoint(load_checkpoint(path))
    forward, _ = load_exported(tmp_path / ("m" + SUFFIXES[fmt]))
    inputs = example_inputs(model, config.obs_len, rows=5)
    batch = dict(zip(["obs_boxes", "image_size", "ego"], inputs))
    batch["ego"] = torch.randn(batch["ego"].shape, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        eager = model(batch, horizon=8, sample=False)
        boxes, prob = forward(batch)
    assert float((boxes.double() - eager["boxes"].double()).abs().max()) <= 1e-3
    assert float((prob.double() - torch.sigmoid(eager["cross_logit"]).double()).abs().max()) <= 1e-6
    with torch.no_grad():
        model.trajectory_decoder.crossing_velocity[-1].weight.zero_()
        model.trajectory_decoder.crossing_velocity[-1].bias.zero_()
        without = model(batch, horizon=8, sample=False)["boxes"]
    assert float((eager["boxes"] - without).abs().max()) > 1  # pixels


def test_a_model_with_a_future_latent_exports_its_deterministic_path(tmp_path):
    """future_latent on: the export is the prior mean's one pass, equal to the eager deterministic model within
    1e-3 px; the future boxes are not among its inputs."""
    from inputkit import tiny_checkpoint

    from model.serving.export import example_inputs

    torch.set_num_threads(1)
    path = tiny_checkpoint(tmp_path / "ckpt.pt", future_latent=3)
    export_checkpoint(path, tmp_path / "m.pt", fmt="torchscript")
    model, config = model_from_checkpoint(load_checkpoint(path))
    assert model.future_latent is not None
    forward, _ = load_exported(tmp_path / "m.pt")
    batch = dict(zip(["obs_boxes", "image_size", "ego"], example_inputs(model, config.obs_len, rows=5)))
    with torch.no_grad():
        eager = model(batch, horizon=8, sample=False)
        boxes, _ = forward(batch)
    assert float((boxes.double() - eager["boxes"].double()).abs().max()) <= 1e-3
