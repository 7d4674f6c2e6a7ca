"""predict_windows: the evaluator's API (shapes, dtypes, pixels, seeded samples, errors)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import data_manifest
from model.network.config import ModelConfig, TrainConfig
from model.windows.dataset import WindowDataset, window_loader
from model.network.infer import Prediction, predict_windows
from model.network.ptinet import build_ptinet
from model.windows.cut import WindowSpec, load_windows
from model_shards import make_shards
from pipeline.schema import ShardError

SMALL = dict(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("infer")
    make_shards(root, tracks=3, length=80, val=0)
    windows = load_windows(sorted(root.rglob("*.h5")), WindowSpec(obs_len=16, horizon=30, stride=8))
    torch.manual_seed(0)
    model = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL))
    model.fit_normalisation(windows)
    return model, TrainConfig(shards=str(root), out="unused", model=model.config), windows


def test_shapes_dtypes_and_forward_agreement(setup):
    model, config, windows = setup
    pred = predict_windows(model, config, windows, horizon=30, batch_size=4)
    n = len(windows)
    assert isinstance(pred, Prediction) and pred.sampled_boxes is None
    assert pred.boxes.shape == (n, 30, 4) and pred.crossing_prob.shape == (n, 30)
    assert pred.boxes.dtype == np.float64 and pred.crossing_prob.dtype == np.float64
    assert ((pred.crossing_prob > 0) & (pred.crossing_prob < 1)).all()
    batch = next(iter(window_loader(WindowDataset(windows), batch_size=n, shuffle=False)))
    with torch.no_grad():
        ref = model.eval()(batch, horizon=30, sample=False)["boxes"].double().numpy()
    np.testing.assert_allclose(pred.boxes, ref, rtol=1e-6, atol=1e-4)
    # pixels: predictions start next to the last observed box, not in [0, 1]
    assert np.abs(pred.boxes[:, 0] - windows.obs_boxes[:, -1]).max() < 200 and pred.boxes.max() > 10


def test_batch_size_does_not_change_results(setup):
    model, config, windows = setup
    a = predict_windows(model, config, windows, horizon=12, batch_size=1)
    b = predict_windows(model, config, windows, horizon=12, batch_size=256)
    np.testing.assert_allclose(a.boxes, b.boxes, rtol=1e-6, atol=1e-4)


def test_samples_are_seeded_and_spread(setup):
    model, config, windows = setup
    a = predict_windows(model, config, windows, horizon=30, samples=3, seed=5)
    b = predict_windows(model, config, windows, horizon=30, samples=3, seed=5)
    c = predict_windows(model, config, windows, horizon=30, samples=3, seed=6)
    assert a.sampled_boxes.shape == (3, len(windows), 30, 4)
    np.testing.assert_array_equal(a.sampled_boxes, b.sampled_boxes)
    assert not np.array_equal(a.sampled_boxes, c.sampled_boxes)
    assert not np.allclose(a.sampled_boxes[0], a.sampled_boxes[1])
    np.testing.assert_array_equal(a.boxes, c.boxes)  # the deterministic prediction ignores the seed


def test_does_not_touch_global_rng_or_training_mode(setup):
    model, config, windows = setup
    model.train()
    torch.manual_seed(1)
    expect = torch.rand(1)
    torch.manual_seed(1)
    predict_windows(model, config, windows, horizon=5, samples=2)
    assert torch.equal(torch.rand(1), expect) and model.training
    model.eval()


def test_empty_windows_and_bad_arguments(setup):
    model, config, windows = setup
    empty = windows.subset([])
    pred = predict_windows(model, config, empty, horizon=7, samples=2)
    assert pred.boxes.shape == (0, 7, 4) and pred.sampled_boxes.shape == (2, 0, 7, 4)
    with pytest.raises(ValueError, match="horizon must be >= 1, got 0"):
        predict_windows(model, config, windows, horizon=0)
    with pytest.raises(ValueError, match="samples must be >= 0, got -1"):
        predict_windows(model, config, windows, horizon=3, samples=-1)


def test_model_needing_frames_names_the_shard_without_them(setup):
    _, config, windows = setup
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, use_frames=True, conv_filters=2, frame_downsample=8)
    with pytest.raises(ShardError, match=r"\.h5: the model uses frames but this shard has none"):
        predict_windows(build_ptinet(cfg), config, windows, horizon=3)


def test_frame_and_flow_features_are_computed_once_per_batch(tmp_path):
    root = tmp_path / "media"
    make_shards(root, tracks=2, length=31, val=0, frames=True, flow=True)
    windows = load_windows(sorted(root.rglob("*.h5")), WindowSpec(obs_len=16, horizon=15, stride=16))
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, use_frames=True, use_flow=True, conv_filters=2,
                                   frame_feature=4, frame_downsample=8, flow_backbone="resnet18", flow_feature=4,
                                   flow_downsample=8)
    torch.manual_seed(0)
    model = build_ptinet(cfg)
    calls = []
    model.encoders.frames.register_forward_hook(lambda *a: calls.append("frames"))
    model.encoders.flow.register_forward_hook(lambda *a: calls.append("flow"))
    pred = predict_windows(model, TrainConfig(shards=str(root), out="unused", model=cfg), windows, horizon=15, samples=3)
    assert calls == ["frames", "flow"]  # one batch (2 windows), three samples: the encoders ran once
    assert pred.sampled_boxes.shape == (3, 2, 15, 4)
    batch = next(iter(window_loader(WindowDataset(windows, frames=True, flow=True), batch_size=2, shuffle=False)))
    with torch.no_grad():
        ref = model.eval()(batch, horizon=15, sample=False)["boxes"].double().numpy()
    np.testing.assert_allclose(pred.boxes, ref, rtol=1e-6, atol=1e-4)


def test_a_model_without_vae_gets_no_sampled_pass(setup):
    """Its passes would all equal the deterministic one: none is drawn, whatever ``samples`` says."""
    _, config, windows = setup
    torch.manual_seed(0)
    plain = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, use_vae=False))
    plain.fit_normalisation(windows)
    pred = predict_windows(plain, config, windows, horizon=12, samples=5)
    assert pred.sampled_boxes is None
    np.testing.assert_array_equal(pred.boxes, predict_windows(plain, config, windows, horizon=12).boxes)
