"""The future path's conditional VAE: its KL, prior and posterior, and what PTINet reads of it in and out of training."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

import data_manifest
from model.network.config import LossConfig, ModelConfig, TrainConfig, ignored_fields
from model.network.future_latent import FutureCVAE, gaussian_kl_between
from model.network.ptinet import PTINet, build_ptinet, ptinet_loss
from tests.test_network import SMALL, fake_batch


def test_kl_between_two_gaussians_is_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mu_q, lv_q, mu_p, lv_p = (torch.randn(5, 3, generator=g) for _ in range(4))
    want = kl_divergence(Normal(mu_q, (0.5 * lv_q).exp()), Normal(mu_p, (0.5 * lv_p).exp())).sum(-1)
    assert torch.allclose(gaussian_kl_between(mu_q, lv_q, mu_p, lv_p), want, atol=1e-5)
    assert torch.allclose(gaussian_kl_between(mu_p, lv_p, mu_p, lv_p), torch.zeros(5), atol=1e-6)


def test_the_prior_reads_the_observation_and_the_posterior_the_future_too():
    torch.manual_seed(0)
    cvae = FutureCVAE(feature_dim=6, latent=3, hidden=8)
    feature, last = torch.randn(4, 6), torch.rand(4, 4)
    future = last[:, None] + torch.linspace(0, 0.1, 5)[None, :, None]
    z, kl = cvae(feature, sample=False)
    assert z.shape == (4, 3) and torch.equal(kl, torch.zeros(4))
    assert torch.equal(z, cvae(feature, sample=False)[0]) and not torch.equal(z, cvae(feature, sample=True)[0])
    zq, klq = cvae(feature, sample=False, future=future, last_box=last, vel_std=torch.ones(4))
    assert not torch.equal(zq, z) and (klq > 0).all()
    moved = cvae(feature, sample=False, future=future * 1.5, last_box=last, vel_std=torch.ones(4))[0]
    assert not torch.equal(moved, zq)


def test_a_future_that_ends_early_is_zeros_past_its_end_and_flagged():
    cvae = FutureCVAE(feature_dim=2, latent=2, hidden=4)
    last = torch.tensor([[0.1, 0.1, 0.2, 0.3]])
    future = torch.stack([last[0] + 0.01, last[0] + 0.03, torch.full((4,), float("nan"))])[None]
    x = cvae.future_input(future, last, torch.full((4,), 0.01))
    assert torch.allclose(x[0, :2, :4], torch.tensor([[1.0] * 4, [2.0] * 4]), atol=1e-4)
    assert torch.equal(x[0, 2], torch.zeros(5)) and x[0, :2, 4].tolist() == [1.0, 1.0]
    z, kl = cvae(torch.zeros(1, 2), sample=True, future=future, last_box=last, vel_std=torch.full((4,), 0.01))
    assert torch.isfinite(z).all() and torch.isfinite(kl).all()


def test_bad_shapes_are_refused_with_what_was_expected():
    cvae = FutureCVAE(feature_dim=6, latent=3, hidden=8)
    with pytest.raises(ValueError, match=r"expected F of shape \(B, 6\), got \(2, 5\)"):
        cvae(torch.zeros(2, 5), sample=False)
    with pytest.raises(ValueError, match=r"expected future \(B, n, 4\) and last_box \(B, 4\), got \(2, 3, 2\)"):
        cvae(torch.zeros(2, 6), sample=False, future=torch.zeros(2, 3, 2), last_box=torch.zeros(2, 4),
             vel_std=torch.ones(4))
    with pytest.raises(ValueError, match="latent and hidden >= 1"):
        FutureCVAE(feature_dim=6, latent=0, hidden=8)
    with pytest.raises(ValueError, match="future_latent must be >= 0"):
        ModelConfig(future_latent=-1)


def _net(**extra) -> tuple[PTINet, ModelConfig]:
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, use_vae=False, **extra)
    torch.manual_seed(0)
    return build_ptinet(cfg), cfg


def test_a_model_without_a_future_latent_has_no_part_for_it():
    """future_latent 0 builds what the builder built before the field existed (test_network's composition test
    holds that); with one, the encoders are still built first, from the same draws."""
    plain, _ = _net()
    with_latent, cfg = _net(future_latent=4)
    assert plain.future_latent is None and not any(k.startswith("future_latent") for k in plain.state_dict())
    assert with_latent.trajectory_decoder.feature_dim == with_latent.feature_dim + 4
    assert with_latent.crossing_head.feature_dim == with_latent.feature_dim
    a, b = plain.encoders.state_dict(), with_latent.encoders.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_out_of_training_the_future_is_not_read_and_only_sampled_passes_draw():
    net, cfg = _net(future_latent=4)
    net.eval()
    batch = fake_batch(cfg, n=15)
    det = net(batch, horizon=15, sample=False)
    hidden_future = dict(batch, future_boxes=torch.full_like(batch["future_boxes"], float("nan")))
    assert torch.equal(det["boxes"], net(hidden_future, horizon=15, sample=False)["boxes"])
    assert torch.equal(det["kl"], torch.zeros(3))
    drawn = net(batch, horizon=15, sample=True)
    assert not torch.equal(det["boxes"], drawn["boxes"])
    assert torch.equal(det["cross_logit"], drawn["cross_logit"])  # the crossing head never reads z


def test_in_training_the_posterior_reads_the_future_and_the_loss_pays_its_kl():
    net, cfg = _net(future_latent=4)
    net.train()
    batch = fake_batch(cfg, n=15)
    torch.manual_seed(1)
    out = net(batch, horizon=15)
    assert (out["kl"] > 0).all()
    torch.manual_seed(1)
    moved = net(dict(batch, future_boxes=batch["future_boxes"] + 40.0), horizon=15)
    assert not torch.equal(out["boxes"], moved["boxes"])
    loss = LossConfig(beta=0.5)
    terms = ptinet_loss(out, batch, loss)
    assert torch.isclose(terms["kl"], out["kl"].mean())
    assert torch.isclose(terms["loss"] - ptinet_loss(out, batch, replace(loss, beta=0.0))["loss"], 0.5 * terms["kl"])
    terms["loss"].backward()
    assert net.future_latent.posterior[0].weight.grad.abs().sum() > 0
    assert net.future_latent.prior[0].weight.grad.abs().sum() > 0


def test_beta_is_a_setting_of_a_run_with_a_future_latent():
    plain = TrainConfig.from_dict({"shards": "s", "out": "o", "model": {"use_vae": False}})
    assert "beta" in ignored_fields(plain)
    sampled = TrainConfig.from_dict({"shards": "s", "out": "o", "model": {"use_vae": False, "future_latent": 8}})
    assert "beta" not in ignored_fields(sampled) and "latent" in ignored_fields(sampled)


def test_a_model_with_a_future_latent_gets_its_sampled_passes():
    from model.network.infer import sampled_passes

    net, _ = _net(future_latent=4)
    plain, _ = _net()
    assert sampled_passes(net, 20) == 20 and sampled_passes(plain, 20) == 0
