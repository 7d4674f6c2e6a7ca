"""A conditional VAE over the future path (``ModelConfig.future_latent``): what the trajectory decoder samples.

A pedestrian's next 1.5 s are not one path: the observation leaves open whether they stop, turn or
walk on. :class:`FutureCVAE` gives the trajectory decoder a latent ``z`` (B, Z) beside the encoders'
features F, as BiTraP and SGNet do:

* the prior ``p(z | F)`` reads the observation alone; the posterior ``q(z | F, future)`` also reads
  the true future path, and exists in training only, where ``z`` is drawn from it and the loss pays
  ``KL(q || p)`` (``beta`` weighs it);
* the deterministic prediction decodes the prior's mean, in one pass; a sampled pass draws ``z`` from
  the prior, so that best-of-K scores K futures the observation allows.

The crossing head never sees ``z``: a sampled future changes the path, not the crossing probability.
"""
from __future__ import annotations

import torch
from torch import nn

from .encoders import LOGVAR_RANGE


def gaussian_kl_between(mu_q: torch.Tensor, logvar_q: torch.Tensor, mu_p: torch.Tensor,
                        logvar_p: torch.Tensor) -> torch.Tensor:
    """KL(N(mu_q, exp(logvar_q)) || N(mu_p, exp(logvar_p))) summed over the latent axis: (B, Z) -> (B,)."""
    return 0.5 * torch.sum(logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).pow(2)) * torch.exp(-logvar_p) - 1.0,
                           dim=-1)


def _gaussian_mlp(in_dim: int, hidden: int, latent: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, 2 * latent))


class FutureCVAE(nn.Module):
    """Prior and posterior of the future path's latent.

    Parts: ``prior`` (F (B, D) -> mean and log-variance (B, 2Z)), ``future_encoder`` (a GRU of ``hidden``
    units over the future's velocities (B, n, 4), in ``vel_std`` units, and a known flag (B, n, 1): a
    future that ends early is zeros past its end) and ``posterior`` ([F, the GRU's last state] -> (B, 2Z)).

    ``forward(feature (B, D), *, sample, future=None, last_box=None, vel_std=None) -> (z (B, Z), kl (B,))``:
    with ``future`` (B, n, 4) image-normalised boxes, ``last_box`` (B, 4) the last observed one and
    ``vel_std`` (4,), the posterior's ``z`` and ``KL(q || p)``; without, the prior's ``z`` and zeros.
    ``sample`` draws ``z``; otherwise it is the mean.
    """

    def __init__(self, *, feature_dim: int, latent: int, hidden: int):
        super().__init__()
        if feature_dim < 1 or latent < 1 or hidden < 1:
            raise ValueError(f"FutureCVAE: expected feature_dim, latent and hidden >= 1, "
                             f"got {feature_dim}, {latent} and {hidden}")
        self.feature_dim, self.latent = feature_dim, latent
        self.prior = _gaussian_mlp(feature_dim, hidden, latent)
        self.future_encoder = nn.GRU(5, hidden, batch_first=True)
        self.posterior = _gaussian_mlp(feature_dim + hidden, hidden, latent)

    @staticmethod
    def _gaussian(net: nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = net(x).chunk(2, dim=-1)
        return mu, logvar.clamp(*LOGVAR_RANGE)

    def future_input(self, future: torch.Tensor, last_box: torch.Tensor, vel_std: torch.Tensor) -> torch.Tensor:
        """The GRU's input (B, n, 5): each future step's velocity in ``vel_std`` units and a known flag."""
        if future.ndim != 3 or future.shape[-1] != 4 or last_box.shape != (future.shape[0], 4):
            raise ValueError(f"FutureCVAE: expected future (B, n, 4) and last_box (B, 4), "
                             f"got {tuple(future.shape)} and {tuple(last_box.shape)}")
        vel = torch.cat([last_box.unsqueeze(1), future], dim=1).diff(dim=1) / vel_std
        known = torch.isfinite(vel).all(dim=-1, keepdim=True)
        return torch.cat([torch.where(known, vel, torch.zeros_like(vel)), known.to(vel.dtype)], dim=-1)

    def forward(self, feature: torch.Tensor, *, sample: bool, future: torch.Tensor | None = None,
                last_box: torch.Tensor | None = None,
                vel_std: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        if feature.ndim != 2 or feature.shape[1] != self.feature_dim:
            raise ValueError(f"FutureCVAE: expected F of shape (B, {self.feature_dim}), got {tuple(feature.shape)}")
        mu_p, logvar_p = self._gaussian(self.prior, feature)
        if future is None:
            mu, logvar, kl = mu_p, logvar_p, feature.new_zeros(feature.shape[0])
        else:
            if last_box is None or vel_std is None:
                raise ValueError("FutureCVAE: a future expected its last_box (B, 4) and vel_std (4,) too")
            _, h = self.future_encoder(self.future_input(future, last_box, vel_std))
            mu, logvar = self._gaussian(self.posterior, torch.cat([feature, h[-1]], dim=1))
            kl = gaussian_kl_between(mu, logvar, mu_p, logvar_p)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        return z, kl
