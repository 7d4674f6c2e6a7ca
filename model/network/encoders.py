"""PTINet's encoders: each turns one kind of observed input into a feature vector.

Shapes use B = batch, m = observed steps, C = input width, Z = latent size.

* :class:`LSTMVAE` (position-velocity, behaviour, scene, ego): sequence ->
  latent ``z`` (B, Z) with its KL term and the decoder's reconstruction NLL.
* :class:`LSTMEncoder`: the ``--no-vae`` ablation, a plain two-layer LSTM
  whose last hidden state is projected to (B, Z).
* :class:`AttributeMLP`: static pedestrian attributes (B, C) -> (B, hidden).
* :class:`FrameEncoder`: RGB frames (B, m, 3, H, W) -> (B, F) through three
  ConvLSTM cells.
* :class:`FlowEncoder`: flow (B, m, 2, H, W) -> (B, F) through a ResNet whose
  per-frame features are averaged over time (or run through an LSTM).
* :class:`CropEncoder` and :class:`FlowStatsEncoder`: the lean encoders of the
  compact visual inputs ``ptinet-prep visual`` writes (pedestrian crops
  (B, m, 32, 32, 3), pooled flow statistics (B, m, 12)) -> (B, F).
"""
from __future__ import annotations

import math

import torch
import torchvision
from torch import nn
from torch.nn import functional as F

LOGVAR_RANGE = (-10.0, 10.0)  # clamp of predicted log-variances, keeps exp() finite


def _check_seq(x: torch.Tensor, width: int, who: str) -> None:
    if x.ndim != 3 or x.shape[-1] != width:
        raise ValueError(f"{who}: expected input of shape (B, m, {width}), got {tuple(x.shape)}")


def gaussian_kl(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)) summed over the latent axis: (B, Z) -> (B,)."""
    return 0.5 * torch.sum(mu.pow(2) + logvar.exp() - 1.0 - logvar, dim=-1)


def gaussian_nll(x: torch.Tensor, mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """Per-element Gaussian negative log-likelihood, averaged over steps and features: (B, m, C) -> (B,)."""
    nll = 0.5 * (logvar + (x - mean).pow(2) * torch.exp(-logvar) + math.log(2 * math.pi))
    return nll.flatten(1).mean(dim=1)


class LSTMVAE(nn.Module):
    """LSTM variational auto-encoder of a sequence.

    Encoder: ``layers``-layer LSTM (``hidden`` units) whose last top-layer state
    goes through a Gaussian layer to the mean and log-variance of a ``latent``-d
    code; ``z = mu + eps * sigma`` when sampling, ``z = mu`` otherwise; prior
    N(0, I). Decoder: an LSTM of the same size fed ``z`` at every step, with a
    Gaussian parameter layer per step reconstructing the input.

    ``forward(x (B, m, C), sample) -> (z (B, Z), mu (B, Z), kl (B,), nll (B,))``.
    """

    def __init__(self, *, input_dim: int, hidden: int = 512, latent: int = 64, layers: int = 2):
        super().__init__()
        if input_dim < 1:
            raise ValueError(f"LSTMVAE: input_dim must be >= 1, got {input_dim}")
        self.input_dim, self.latent = input_dim, latent
        self.encoder = nn.LSTM(input_dim, hidden, num_layers=layers, batch_first=True)
        self.to_gaussian = nn.Linear(hidden, 2 * latent)
        self.decoder = nn.LSTM(latent, hidden, num_layers=layers, batch_first=True)
        self.to_recon = nn.Linear(hidden, 2 * input_dim)

    def forward(self, x: torch.Tensor, *, sample: bool):
        _check_seq(x, self.input_dim, type(self).__name__)
        _, (h, _) = self.encoder(x)
        mu, logvar = self.to_gaussian(h[-1]).chunk(2, dim=-1)
        logvar = logvar.clamp(*LOGVAR_RANGE)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        out, _ = self.decoder(z.unsqueeze(1).expand(-1, x.shape[1], -1))
        r_mean, r_logvar = self.to_recon(out).chunk(2, dim=-1)
        nll = gaussian_nll(x, r_mean, r_logvar.clamp(*LOGVAR_RANGE))
        return z, mu, gaussian_kl(mu, logvar), nll


class LSTMEncoder(nn.Module):
    """Plain LSTM encoder (the no-VAE ablation) with the same output as :class:`LSTMVAE`.

    ``forward(x (B, m, C), sample) -> (z (B, Z), z, zeros (B,), zeros (B,))``.
    """

    def __init__(self, *, input_dim: int, hidden: int = 512, latent: int = 64, layers: int = 2):
        super().__init__()
        if input_dim < 1:
            raise ValueError(f"LSTMEncoder: input_dim must be >= 1, got {input_dim}")
        self.input_dim, self.latent = input_dim, latent
        self.encoder = nn.LSTM(input_dim, hidden, num_layers=layers, batch_first=True)
        self.project = nn.Linear(hidden, latent)

    def forward(self, x: torch.Tensor, *, sample: bool):
        _check_seq(x, self.input_dim, type(self).__name__)
        _, (h, _) = self.encoder(x)
        z = self.project(h[-1])
        zero = z.new_zeros(z.shape[0])
        return z, z, zero, zero


class AttributeMLP(nn.Module):
    """Static attributes (B, C) -> (B, hidden): Linear-ReLU-Linear-ReLU."""

    def __init__(self, *, input_dim: int, hidden: int = 64):
        super().__init__()
        self.input_dim, self.out_dim = input_dim, hidden
        self.net = nn.Sequential(nn.Linear(input_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 2 or x.shape[-1] != self.input_dim:
            raise ValueError(f"AttributeMLP: expected input of shape (B, {self.input_dim}), got {tuple(x.shape)}")
        return self.net(x)


class ConvLSTMCell(nn.Module):
    """ConvLSTM cell: gates from conv(input, stride) + conv(state, stride 1).

    ``forward(x (B, C_in, H, W), state) -> (h, c)`` each (B, filters, H', W')
    with ``H' = ceil(H / stride)`` (``same`` padding).
    """

    def __init__(self, *, in_channels: int, filters: int = 32, kernel: int = 5, stride: int = 2):
        super().__init__()
        self.filters = filters
        self.in_conv = nn.Conv2d(in_channels, 4 * filters, kernel, stride=stride, padding=kernel // 2)
        self.state_conv = nn.Conv2d(filters, 4 * filters, kernel, padding=kernel // 2, bias=False)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None):
        gx = self.in_conv(x)
        if state is None:
            h = c = gx.new_zeros(gx.shape[0], self.filters, *gx.shape[2:])
        else:
            h, c = state
        i, f, o, g = (gx + self.state_conv(h)).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


class FrameEncoder(nn.Module):
    """Frame sequence (B, m, 3, H, W) in [0, 1] -> (B, out_dim).

    Three ConvLSTM cells (``kernel`` x ``kernel``, stride 2, ``filters``
    filters), 2x2 max-pooling after the first two, a fully connected layer on
    the third cell's last hidden state. ``downsample`` > 1 average-pools the
    frames first (a CPU economy; 1 = the paper's full 240x420).
    """

    def __init__(self, *, height: int, width: int, filters: int = 32, kernel: int = 5, out_dim: int = 256, downsample: int = 1):
        super().__init__()
        self.height, self.width, self.downsample = height, width, downsample
        self.cells = nn.ModuleList(
            [ConvLSTMCell(in_channels=3 if i == 0 else filters, filters=filters, kernel=kernel) for i in range(3)]
        )
        h, w = height // downsample, width // downsample
        for i in range(3):
            h, w = math.ceil(h / 2), math.ceil(w / 2)
            if i < 2:
                h, w = h // 2, w // 2
        self.out_dim = out_dim
        self.fc = nn.Linear(filters * h * w, out_dim)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if frames.ndim != 5 or tuple(frames.shape[2:]) != (3, self.height, self.width):
            raise ValueError(f"FrameEncoder: expected frames of shape (B, m, 3, {self.height}, {self.width}), got {tuple(frames.shape)}")
        states: list = [None, None, None]
        for t in range(frames.shape[1]):
            x = frames[:, t]
            if self.downsample > 1:
                x = F.avg_pool2d(x, self.downsample)
            for i, cell in enumerate(self.cells):
                states[i] = cell(x, states[i])
                x = F.max_pool2d(states[i][0], 2) if i < 2 else states[i][0]
        return F.relu(self.fc(x.flatten(1)))


def _resnet(name: str, in_channels: int) -> tuple[nn.Module, int]:
    """A torchvision ResNet (weights=None) with its first conv taking ``in_channels`` and no classifier."""
    builders = {"resnet18": torchvision.models.resnet18, "resnet50": torchvision.models.resnet50}
    if name not in builders:
        raise ValueError(f"flow backbone {name!r}: expected one of {sorted(builders)}")
    net = builders[name](weights=None)
    old = net.conv1
    net.conv1 = nn.Conv2d(in_channels, old.out_channels, old.kernel_size, old.stride, old.padding, bias=False)
    width = net.fc.in_features
    net.fc = nn.Identity()
    return net, width


class FlowEncoder(nn.Module):
    """Flow sequence (B, m, 2, H, W) -> (B, out_dim).

    Every frame's flow goes through a ResNet (``backbone``, weights=None, first
    conv for 2 channels) to its pooled feature; ``temporal="mean"`` averages
    them over time (the default), ``"lstm"`` runs a one-layer LSTM and keeps its
    last state; a fully connected layer maps to ``out_dim``.
    """

    def __init__(self, *, backbone: str = "resnet50", out_dim: int = 256, temporal: str = "mean", downsample: int = 1):
        super().__init__()
        if temporal not in ("mean", "lstm"):
            raise ValueError(f"FlowEncoder: temporal must be 'mean' or 'lstm', got {temporal!r}")
        self.temporal, self.downsample = temporal, downsample
        self.backbone, width = _resnet(backbone, 2)
        self.lstm = nn.LSTM(width, width, batch_first=True) if temporal == "lstm" else None
        self.out_dim = out_dim
        self.fc = nn.Linear(width, out_dim)

    def forward(self, flow: torch.Tensor) -> torch.Tensor:
        if flow.ndim != 5 or flow.shape[2] != 2:
            raise ValueError(f"FlowEncoder: expected flow of shape (B, m, 2, H, W), got {tuple(flow.shape)}")
        b, m = flow.shape[:2]
        x = flow.flatten(0, 1)
        if self.downsample > 1:
            x = F.avg_pool2d(x, self.downsample)
        feats = self.backbone(x).view(b, m, -1)
        if self.lstm is not None:
            _, (h, _) = self.lstm(feats)
            pooled = h[-1]
        else:
            pooled = feats.mean(dim=1)
        return F.relu(self.fc(pooled))


class CropEncoder(nn.Module):
    """Pedestrian-centred crops (B, m, S, S, 3) uint8 (``ptinet-prep visual``'s ``crop``) -> (B, out_dim).

    The lean stand-in for :class:`FrameEncoder`: per step a three-layer CNN (3x3, stride 2, ``filters``
    channels, ReLU) max-pooled over the crop and layer-normalised, then a one-layer LSTM over the steps whose last state goes
    through a fully connected layer. At S = 32 a window of 16 steps is ~4 MFLOP, not the paper's ~60 GFLOP.
    """

    def __init__(self, *, size: int = 32, filters: int = 32, hidden: int = 64, out_dim: int = 64):
        super().__init__()
        self.size = size
        layers, channels = [], 3
        for _ in range(3):
            layers += [nn.Conv2d(channels, filters, 3, stride=2, padding=1), nn.ReLU()]
            channels = filters
        # Max-pooled: a cue can be a few pixels of the crop (a raised hand, a sign), which a mean dilutes.
        # LayerNorm: at initialisation the pooled features vary by ~1 % between crops, too little for the
        # LSTM after them to tell crops apart and learn from.
        self.cnn = nn.Sequential(*layers, nn.AdaptiveMaxPool2d(1), nn.Flatten(), nn.LayerNorm(filters))
        self.lstm = nn.LSTM(filters, hidden, batch_first=True)
        self.out_dim = out_dim
        self.fc = nn.Linear(hidden, out_dim)

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        if crops.ndim != 5 or tuple(crops.shape[2:]) != (self.size, self.size, 3):
            raise ValueError(f"CropEncoder: expected crops of shape (B, m, {self.size}, {self.size}, 3), "
                             f"got {tuple(crops.shape)}")
        b, m = crops.shape[:2]
        x = crops.flatten(0, 1).permute(0, 3, 1, 2).float() / 127.5 - 1.0  # [-1, 1]
        _, (h, _) = self.lstm(self.cnn(x).view(b, m, -1))
        return F.relu(self.fc(h[-1]))


class FlowStatsEncoder(nn.Module):
    """Pooled flow statistics (B, m, C) pixels (``ptinet-prep visual``'s ``flow_stats``) -> (B, out_dim).

    The lean stand-in for :class:`FlowEncoder`: the statistics divided by ``scale`` go through a
    one-layer LSTM whose last state goes through a fully connected layer.
    """

    def __init__(self, *, input_dim: int = 12, hidden: int = 64, out_dim: int = 64, scale: float = 10.0):
        super().__init__()
        self.input_dim, self.scale = input_dim, scale
        self.lstm = nn.LSTM(input_dim, hidden, batch_first=True)
        self.out_dim = out_dim
        self.fc = nn.Linear(hidden, out_dim)

    def forward(self, stats: torch.Tensor) -> torch.Tensor:
        _check_seq(stats, self.input_dim, type(self).__name__)
        _, (h, _) = self.lstm(stats.float() / self.scale)
        return F.relu(self.fc(h[-1]))
