"""RAFT wrapper: input scaling and padding, weight lookup in torchvision's cache, bad weight files."""
import pytest
import torch
from torchvision.models import optical_flow

from pipeline import raft
from pipeline.raft import MissingWeights, RaftFlow, RaftInput


def test_input_scaling_and_padding():
    frames = torch.zeros(2, 240, 420, 3, dtype=torch.uint8)
    frames[:, :, -1] = 255  # last column white
    x = RaftInput()(frames)
    assert x.shape == (2, 3, 240, 424) and x.dtype == torch.float32
    assert x.min() == -1 and x.max() == 1
    assert RaftInput().padding(240, 420) == (2, 2, 0, 0)
    assert (x[..., -3:] == 1).all() and (x[..., :2] == -1).all(), "edge replicated on both sides"
    with pytest.raises(ValueError, match="expected uint8 frames"):
        RaftInput()(frames.float())


def test_flow_is_cropped_back_to_the_frame():
    torch.manual_seed(0)
    net = RaftFlow(model="raft_small", state_dict=None, num_flow_updates=1)
    a = torch.randint(0, 256, (1, 240, 420, 3), dtype=torch.uint8)
    with torch.inference_mode():
        out = net(a, a)
    assert out.shape == (1, 2, 240, 420) and out.dtype == torch.float32
    with pytest.raises(ValueError, match="differ in shape"):
        net(a, a[:, :, :400])


def test_cache_lookup_follows_torch_home(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    files = raft.cached_weight_files("raft_small")
    url_name = optical_flow.Raft_Small_Weights.DEFAULT.url.rsplit("/", 1)[1]
    assert files[0] == tmp_path / "hub" / "checkpoints" / url_name
    assert raft.find_weights("raft_small") is None
    files[-1].parent.mkdir(parents=True)
    files[-1].write_bytes(b"x")
    assert raft.find_weights("raft_small") == files[-1]
    with pytest.raises(MissingWeights, match="no such weights file"):
        raft.find_weights("raft_small", tmp_path / "absent.pth")
    with pytest.raises(ValueError, match="expected one of"):
        raft.cached_weight_files("raft_tiny")


def test_weights_load_from_a_saved_state_dict_and_wrong_files_are_named(tmp_path):
    torch.manual_seed(0)
    model = optical_flow.raft_small(weights=None)
    torch.save(model.state_dict(), tmp_path / "small.pth")
    net = RaftFlow.from_file(model="raft_small", weights=tmp_path / "small.pth", num_flow_updates=1)
    for k, v in model.state_dict().items():
        assert torch.equal(net.raft.state_dict()[k], v)
    with pytest.raises(MissingWeights, match="not a torchvision raft_large state dict"):
        RaftFlow.from_file(model="raft_large", weights=tmp_path / "small.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(MissingWeights, match="junk.pth: cannot read"):
        RaftFlow.from_file(model="raft_small", weights=tmp_path / "junk.pth")
