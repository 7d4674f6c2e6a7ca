"""pipeline/device.py: one parser of device names, with one message, for every command."""
from __future__ import annotations

import pytest
import torch

from pipeline.device import DEFAULT_THREADS, model_device, resolve_device, set_threads
from pipeline.flow import FlowConfig


def test_names():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")


@pytest.mark.parametrize("bad", ["tpu", "gpu", "mps"])
def test_bad_names_say_what_is_expected(bad):
    with pytest.raises(ValueError, match=f"device must be auto, cpu, cuda or cuda:N, got '{bad}'"):
        resolve_device(bad)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a machine without CUDA")
def test_cuda_without_a_gpu_is_refused_by_every_stage():
    with pytest.raises(ValueError, match="'cuda' asked for but CUDA is not available"):
        resolve_device("cuda")
    with pytest.raises(ValueError, match="'cuda:1' asked for but CUDA is not available"):
        FlowConfig(device="cuda:1")


def test_model_device_flushes_subnormals():
    torch.set_flush_denormal(False)
    try:
        assert model_device("cpu") == torch.device("cpu")
        tiny = torch.tensor([1e-40], dtype=torch.float32)  # subnormal in float32
        assert (tiny * 1.0).item() == 0.0
    finally:
        torch.set_flush_denormal(False)


def test_set_threads_takes_a_count_and_0_means_the_default():
    before = torch.get_num_threads()
    try:
        assert set_threads(0) == DEFAULT_THREADS == torch.get_num_threads()
        assert set_threads(2) == 2 == torch.get_num_threads()
        with pytest.raises(ValueError, match="threads must be >= 0"):
            set_threads(-1)
    finally:
        torch.set_num_threads(before)


def test_train_evaluate_and_predict_apply_threads_through_set_threads():
    import inspect

    import model.evaluation.evaluate
    import model.serving.predict
    import model.evaluation.render
    import model.training.train
    for module in (model.training.train, model.evaluation.evaluate, model.serving.predict, model.evaluation.render):
        source = inspect.getsource(module)
        assert "set_threads(config.threads)" in source, module.__name__
        assert "torch.set_num_threads" not in source, f"{module.__name__} sets threads itself"
