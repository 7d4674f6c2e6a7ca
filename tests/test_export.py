"""model.export and `ptinet export`: TorchScript (and ONNX where installed) equal eager on real JAAD windows."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from model.checkpoint import load_checkpoint, model_from_checkpoint
from model.export import export_checkpoint, load_exported
from model.infer import array_batch
from model.predict import window_spec

REPO = Path(__file__).resolve().parents[1]
CHECKPOINTS = {"observable": REPO / "results" / "jaad" / "benchmarks" / "best_pie_observable_s0.pt",
               "annotated": REPO / "results" / "jaad" / "best_default.pt"}
HAS_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript", "onnxruntime"))


def real_windows(shards: Path, checkpoint: Path):
    from pipeline.shard_index import index_shards, read_tracks
    from model.windows import cut_windows

    model, config = model_from_checkpoint(load_checkpoint(checkpoint))
    spec = window_spec(config, 45, cut="training", stride=8)
    windows = cut_windows(read_tracks(index_shards(shards)), spec)
    assert len(windows) > 20
    return model, windows


def check(fmt: str, name: str, shards: Path, tmp_path: Path) -> None:
    torch.set_num_threads(1)
    checkpoint = CHECKPOINTS[name]
    out = tmp_path / ("m.onnx" if fmt == "onnx" else "m.pt")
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
    assert float(error.max()) <= 1e-4, f"{float(error.max()):.3g} px"  # the bound, for every format
    assert float((prob.double() - torch.sigmoid(eager["cross_logit"]).double()).abs().max()) <= 1e-6
    assert float((eager["boxes"][:, -1] - eager["boxes"][:, 0]).abs().max()) > 10


@pytest.mark.parametrize("name", list(CHECKPOINTS))
def test_torchscript_export_equals_eager_on_real_windows(jaad_test_clip, name, tmp_path):
    check("torchscript", name, jaad_test_clip[1], tmp_path)


@pytest.mark.skipif(not HAS_ONNX, reason="onnx, onnxscript and onnxruntime are not installed (pip install 'ptinet[onnx]')")
@pytest.mark.slow  # the dynamo export of 45 unrolled decoder steps takes minutes on a CPU
@pytest.mark.xfail(strict=True, raises=AssertionError, reason="ONNX Runtime's float32 kernels round otherwise than torch's: measured "
                   "1.7e-4 px from eager on these windows (2026-12-16), where eager run one window at a time differs "
                   "from eager batched by 5.7e-5 px; the issue asks 1e-4 px. Strict: a pass means it is fixed")
def test_onnx_export_equals_eager_on_real_windows(jaad_test_clip, tmp_path):
    check("onnx", "observable", jaad_test_clip[1], tmp_path)


def test_the_command_line_and_what_does_not_export(tmp_path):
    from click.testing import CliRunner

    from cli import main

    res = CliRunner().invoke(main, ["export", str(CHECKPOINTS["observable"]), "--format", "torchscript",
                                    "--out", str(tmp_path / "m.pt"), "--horizon-frames", "15"])
    assert res.exit_code == 0, res.output
    assert "inputs obs_boxes, image_size, ego; observe 15, predict 15 frames" in res.output
    forward, about = load_exported(tmp_path / "m.pt")
    assert about["horizon"] == 15 and about["input_set"] == "observable"
    from model.config import ModelConfig
    from model.export import TensorPTINet
    from model.network import PTINet

    with pytest.raises(ValueError, match="reads frames"):
        TensorPTINet(model=PTINet(config=ModelConfig(hidden=8, latent=4, decoder_hidden=8, use_frames=True,
                                                     conv_filters=2, frame_feature=4, frame_downsample=8)), horizon=3)


def test_the_torchscript_export_says_nothing_it_always_says(tmp_path):
    """The tracer's shape-check notes and torch's TorchScript deprecation notice are expected; silenced."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_checkpoint(CHECKPOINTS["observable"], tmp_path / "m.pt", fmt="torchscript")
        load_exported(tmp_path / "m.pt")
    assert [str(w.message) for w in caught] == []
