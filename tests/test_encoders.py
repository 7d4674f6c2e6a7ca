"""Encoders: output shapes, the KL term against its closed form, input checks."""
from __future__ import annotations

import math

import pytest
import torch
from torch.distributions import Normal, kl_divergence

from model.network.encoders import (
    AttributeMLP, ConvLSTMCell, FlowEncoder, FrameEncoder, LSTMEncoder, LSTMVAE, gaussian_kl, gaussian_nll,
)



def test_kl_closed_form_known_cases():
    z = 64
    assert gaussian_kl(torch.zeros(3, z), torch.zeros(3, z)).tolist() == [0.0, 0.0, 0.0]
    # N(1, 1) against N(0, 1): 0.5 per dimension.
    assert gaussian_kl(torch.ones(1, z), torch.zeros(1, z)).item() == pytest.approx(0.5 * z)
    # N(0, e^2) against N(0, 1): 0.5 * (e^2 - 1 - 2) per dimension.
    assert gaussian_kl(torch.zeros(1, 1), torch.full((1, 1), 2.0)).item() == pytest.approx(0.5 * (math.e**2 - 3))


def test_kl_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mu, logvar = torch.randn(5, 64, generator=g), torch.randn(5, 64, generator=g)
    ref = kl_divergence(Normal(mu, torch.exp(0.5 * logvar)), Normal(0.0, 1.0)).sum(-1)
    torch.testing.assert_close(gaussian_kl(mu, logvar), ref)


def test_gaussian_nll_matches_torch():
    g = torch.Generator().manual_seed(1)
    x, mean, logvar = (torch.randn(2, 16, 8, generator=g) for _ in range(3))
    ref = -Normal(mean, torch.exp(0.5 * logvar)).log_prob(x).flatten(1).mean(1)
    torch.testing.assert_close(gaussian_nll(x, mean, logvar), ref)


@pytest.mark.parametrize("cls", [LSTMVAE, LSTMEncoder])
def test_sequence_encoder_shapes(cls):
    enc = cls(input_dim=8, hidden=16, latent=64, layers=2)
    z, mu, kl, nll = enc(torch.randn(3, 16, 8), sample=True)
    assert z.shape == mu.shape == (3, 64) and kl.shape == nll.shape == (3,)


def test_vae_deterministic_mode_uses_the_mean_and_sampling_does_not():
    enc = LSTMVAE(input_dim=4, hidden=16, latent=8)
    x = torch.randn(2, 10, 4)
    z, mu, _, _ = enc(x, sample=False)
    torch.testing.assert_close(z, mu)
    z2, mu2, _, _ = enc(x, sample=True)
    torch.testing.assert_close(mu2, mu)
    assert not torch.allclose(z2, mu2)


def test_plain_encoder_has_no_kl_or_recon():
    _, _, kl, nll = LSTMEncoder(input_dim=5, hidden=8, latent=4)(torch.randn(2, 6, 5), sample=True)
    assert kl.abs().sum() == 0 and nll.abs().sum() == 0


def test_sequence_encoder_rejects_wrong_width():
    with pytest.raises(ValueError, match=r"expected input of shape \(B, m, 8\), got \(2, 16, 7\)"):
        LSTMVAE(input_dim=8, hidden=8, latent=4)(torch.randn(2, 16, 7), sample=False)


def test_attribute_mlp_shape_and_check():
    mlp = AttributeMLP(input_dim=34, hidden=64)
    assert mlp(torch.randn(4, 34)).shape == (4, 64)
    with pytest.raises(ValueError, match=r"\(B, 34\)"):
        mlp(torch.randn(4, 3))


def test_convlstm_cell_stride_two():
    h, c = ConvLSTMCell(in_channels=3, filters=4, kernel=5, stride=2)(torch.randn(2, 3, 15, 26), None)
    assert h.shape == c.shape == (2, 4, 8, 13)


def test_frame_encoder_full_size_shapes():
    enc = FrameEncoder(height=240, width=420, filters=2, kernel=5, out_dim=16, downsample=4)
    assert enc(torch.rand(1, 2, 3, 240, 420)).shape == (1, 16)
    with pytest.raises(ValueError, match=r"\(B, m, 3, 240, 420\)"):
        enc(torch.rand(1, 2, 240, 420, 3))


def test_frame_encoder_paper_geometry():
    # 240x420 -> cell 120x210 -> pool 60x105 -> cell 30x53 -> pool 15x26 -> cell 8x13, 32 filters.
    enc = FrameEncoder(height=240, width=420)
    assert enc.fc.in_features == 32 * 8 * 13 and enc.cells[0].in_conv.kernel_size == (5, 5)


@pytest.mark.parametrize("temporal", ["mean", "lstm"])
def test_flow_encoder_shapes(temporal):
    enc = FlowEncoder(backbone="resnet18", out_dim=32, temporal=temporal, downsample=8).eval()
    assert enc(torch.randn(2, 3, 2, 240, 420)).shape == (2, 32)


def test_flow_encoder_resnet50_takes_two_channels():
    enc = FlowEncoder(backbone="resnet50")
    assert enc.backbone.conv1.in_channels == 2 and enc.fc.in_features == 2048
    with pytest.raises(ValueError, match="flow backbone 'vgg'"):
        FlowEncoder(backbone="vgg")


def test_lean_visual_encoders_shapes_and_errors():
    from model.network.encoders import CropEncoder, FlowStatsEncoder

    crop = CropEncoder(size=32, out_dim=16)
    assert crop(torch.randint(0, 256, (3, 5, 32, 32, 3), dtype=torch.uint8)).shape == (3, 16)
    with pytest.raises(ValueError, match=r"expected crops of shape \(B, m, 32, 32, 3\), got \(3, 5, 3, 32, 32\)"):
        crop(torch.zeros(3, 5, 3, 32, 32))
    stats = FlowStatsEncoder(input_dim=12, out_dim=16)
    assert stats(torch.randn(3, 5, 12)).shape == (3, 16)
    with pytest.raises(ValueError, match=r"expected input of shape \(B, m, 12\), got \(3, 5, 10\)"):
        stats(torch.randn(3, 5, 10))
