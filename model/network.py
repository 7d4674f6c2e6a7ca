"""PTINet: encoders -> concatenated features F -> trajectory and intention decoders.

Inputs are the raw window arrays (see :mod:`model.dataset`); the model does its
own normalisation so that a checkpoint alone turns windows into pixels:

* boxes ``[x1, y1, x2, y2]`` are divided by the clip's image size
  ``[w, h, w, h]`` (``box_input="last"``: the trajectory encoder sees them
  minus the last observed box, and so not where in the image they are);
  velocities are frame-to-frame differences of those
  normalised boxes (0 at the first observed step) divided by ``vel_std``, their
  per-coordinate standard deviation over the training windows. Predicted
  velocities are multiplied back by ``vel_std``, summed from the last observed
  box and multiplied by the image size: predictions come out in pixels.
  With ``trajectory_output="residual_cv"`` the decoder's output is added to the
  observation's mean velocity (the constant-velocity baseline's), so it learns
  a correction to constant velocity; its head starts at zero (exactly CV).
* categorical group columns are one-hot (width from ``data_manifest``,
  code -1 -> all zeros); numeric columns are standardised with the training
  windows' mean and standard deviation (NaN -> 0 after standardising).
* frames uint8 -> [0, 1]; flow (pixels of the 240x420 frames) / ``flow_scale``.

``media_bf16`` runs only the frame and flow encoders under bf16 autocast (where
the time goes); the sequence encoders, decoders and the box arithmetic stay
float32, because bf16's 8-bit mantissa on image-normalised boxes alone is a
few pixels. ``channels_last`` stores those encoders' convolutions channels-last.
See ``bench/bench_train.py`` for what each buys.

The normalisation statistics are buffers, so they travel in the state dict.
"""
from __future__ import annotations

from contextlib import nullcontext

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from pipeline.schema import CROP_SIZE, FLOW_STATS_COLUMNS, FRAME_HEIGHT, FRAME_WIDTH

from .config import CONTEXT_GROUPS, SEQUENCE_GROUPS, LossConfig, ModelConfig
from .encoders import AttributeMLP, CropEncoder, FlowEncoder, FlowStatsEncoder, FrameEncoder, LSTMEncoder, LSTMVAE

WIDE_MOTION = 7  # the motion cues and the last box :meth:`PTINet.wide_input` adds to the coded groups


class GroupCoder(nn.Module):
    """Raw codes (..., C) -> model inputs (..., width): one-hot categorical, standardised numeric."""

    def __init__(self, *, columns: tuple[int, ...]):
        super().__init__()
        self.columns = tuple(columns)
        self.width = sum(max(w, 1) for w in self.columns)
        self.register_buffer("mean", torch.zeros(len(self.columns)))
        self.register_buffer("std", torch.ones(len(self.columns)))

    def fit(self, codes: np.ndarray) -> None:
        """Mean and std of the numeric columns over ``codes`` (..., C), ignoring NaN."""
        flat = np.asarray(codes, np.float64).reshape(-1, len(self.columns))
        for j, w in enumerate(self.columns):
            col = flat[:, j][np.isfinite(flat[:, j])]
            if w == 0 and len(col):
                self.mean[j] = float(col.mean())
                self.std[j] = float(col.std()) if col.std() > 1e-6 else 1.0

    def forward(self, codes: torch.Tensor) -> torch.Tensor:
        if codes.shape[-1] != len(self.columns):
            raise ValueError(f"GroupCoder: expected {len(self.columns)} columns, got shape {tuple(codes.shape)}")
        parts = []
        for j, w in enumerate(self.columns):
            x = codes[..., j]
            if w == 0:
                parts.append(torch.nan_to_num((x - self.mean[j]) / self.std[j], nan=0.0).unsqueeze(-1))
            else:
                idx = torch.nan_to_num(x, nan=-1.0).long()
                valid = (idx >= 0) & (idx < w)
                parts.append(F.one_hot(idx.clamp(0, w - 1), w).to(codes.dtype) * valid.unsqueeze(-1))
        return torch.cat(parts, dim=-1)


class SampleHead(nn.Module):
    """One crossing logit per window: ``forward(x (B, in_dim)) -> (B, 1)``, an MLP with one hidden layer.

    ``x`` is F, and with ``crossing_reads_trajectory`` also the trajectory decoder's hidden state after
    the last step (what it has decoded of the whole horizon). The PCPA benchmark gives a sample one label;
    scored through the intention decoder, a sample's score is the highest of 60 step probabilities, each
    trained on the same label (:mod:`model.pcpa`); this head is trained on, and scores, the sample once.
    """

    def __init__(self, *, in_dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class WideCrossing(nn.Module):
    """A linear crossing logit from the last observed step, ``forward(x (B, in_dim)) -> (B, 1)``, added to the
    crossing head's logit at every step: a logistic regression inside the network, the "wide" part of a
    wide-and-deep model (Cheng et al., 2016). On the default split's CV folds a regularised logistic regression
    on such inputs ranked windows better than the network's crossing head, and an average of the two's logits
    better than either (experiments/jaad/cv_blend.md). Trained with the network, it closed most of that gap over
    the folds but did not pass the regression, and cost trajectory ADE (cv.md); so it is off by default.

    ``x`` is :meth:`PTINet.wide_input`. The layer starts at zero: untrained, it leaves the logits as they were.
    """

    def __init__(self, *, in_dim: int):
        super().__init__()
        self.linear = nn.Linear(in_dim, 1)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.linear.in_features:
            raise ValueError(f"WideCrossing: expected {self.linear.in_features} inputs, got shape {tuple(x.shape)}")
        return self.linear(x)


class StepDecoder(nn.Module):
    """LSTM decoder whose initial state comes from F, fed its own output back step by step
    (``every_step``: F joins that input at every step too, so the context need not survive in the
    state alone over the horizon, as in Rasouli et al.'s PIE trajectory decoder).

    ``forward(feature (B, D), first (B, in_dim), horizon, step) -> (B, horizon, out_dim)``
    where ``step(prev_input, output) -> next_input`` closes the loop.
    """

    def __init__(self, *, feature_dim: int, in_dim: int, out_dim: int, hidden: int = 512, every_step: bool = False):
        super().__init__()
        self.every_step = every_step
        self.init_h = nn.Linear(feature_dim, hidden)
        self.init_c = nn.Linear(feature_dim, hidden)
        self.cell = nn.LSTMCell(in_dim + (feature_dim if every_step else 0), hidden)
        self.head = nn.Linear(hidden, out_dim)

    def forward(self, feature: torch.Tensor, first: torch.Tensor, horizon: int, step) -> torch.Tensor:
        h, c = self.initial_state(feature)
        x, outs = first, []
        for _ in range(horizon):
            h, c = self.cell(torch.cat([x, feature], dim=-1) if self.every_step else x, (h, c))
            y = self.head(h)
            outs.append(y)
            x = step(x, y)
        return torch.stack(outs, dim=1)

    def initial_state(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(h, c)``, each (B, hidden), from F (B, D)."""
        return torch.tanh(self.init_h(feature)), self.init_c(feature)

    def lean(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """What :meth:`lean_step` needs for one batch: the weights ``w`` (in_dim + hidden, 4 hidden) that map
        ``[x, h]`` to the gates, and their bias ``b`` (4 hidden,) or, with ``every_step``, (B, 4 hidden),
        F's constant share of the gates folded in. The gate rows are reordered from LSTMCell's
        (i, f, g, o) to (i, f, o, g), so that one sigmoid covers three gates."""
        n = self.cell.hidden_size
        order = torch.cat([torch.arange(0, 2 * n), torch.arange(3 * n, 4 * n), torch.arange(2 * n, 3 * n)])
        order = order.to(feature.device)
        w_ih, w_hh = self.cell.weight_ih[order], self.cell.weight_hh[order]
        b = self.cell.bias_ih[order] + self.cell.bias_hh[order]
        k = w_ih.shape[1] - (feature.shape[1] if self.every_step else 0)
        if self.every_step:  # F is the same at every step: its product with the weights is done once
            b = torch.addmm(b, feature, w_ih[:, k:].t())
        return torch.cat([w_ih[:, :k], w_hh], dim=1).t(), b

    @staticmethod
    def lean_step(x: torch.Tensor, h: torch.Tensor, c: torch.Tensor, w: torch.Tensor, b: torch.Tensor):
        """One LSTMCell step in the fewest kernels: one matmul and six pointwise ops, the same arithmetic as
        ``self.cell`` up to float rounding. ``x`` (B, in_dim), ``h`` and ``c`` (B, hidden) -> ``(h, c)``."""
        n = h.shape[1]
        gates = torch.addmm(b, torch.cat([x, h], dim=1), w)
        i, f, o = gates[:, : 3 * n].sigmoid().chunk(3, dim=1)
        c = torch.addcmul(f * c, i, gates[:, 3 * n :].tanh())
        return o * c.tanh(), c


class PTINet(nn.Module):
    """The multi-task model. ``forward(batch, horizon=n)`` returns

    ``boxes`` (B, n, 4) float64 pixels, ``boxes_norm`` (B, n, 4) image-normalised,
    ``cross_logit`` (B, n), ``kl`` (B,) and ``recon`` (B,) (sums over the VAE
    blocks; zeros without VAE).

    ``batch`` holds ``obs_boxes`` (B, m, 4) pixels, ``image_size`` (B, 2)
    (width, height), the raw codes ``behaviour``
    / ``scene`` / ``ego`` / ``appearance`` (B, m, C_g) and ``attributes`` (B, C_a), and when
    used ``frames`` (B, m, 240, 420, 3) uint8, ``flow`` (B, m, 2, 240, 420), ``crop`` (B, m, 32, 32, 3)
    uint8 and ``flow_stats`` (B, m, 12) (see :mod:`pipeline.schema`). The crossing
    labels (``obs_crossing``, ``future_crossing``) are read by the loss alone, never by the model.
    """

    def __init__(self, *, config: ModelConfig):
        super().__init__()
        self.config = cfg = config
        self.register_buffer("vel_std", torch.ones(4))
        # (scale, shift) of the crossing logit (model.calibration): the identity while training; set from the
        # checkpoint's record, not its state dict, so that weights and calibration are loaded and fitted apart
        self.register_buffer("crossing_calibration", torch.tensor([1.0, 0.0]), persistent=False)
        encoder = LSTMVAE if cfg.use_vae else LSTMEncoder
        size = dict(hidden=cfg.hidden, latent=cfg.latent, layers=cfg.layers)
        self.trajectory = encoder(input_dim=8, **size)
        self.coders = nn.ModuleDict({g: GroupCoder(columns=getattr(cfg, f"{g}_columns")) for g in CONTEXT_GROUPS if cfg.active(g)})
        self.context = nn.ModuleDict({g: encoder(input_dim=cfg.width(g), **size) for g in SEQUENCE_GROUPS if cfg.active(g)})
        feature = cfg.latent * (1 + len(self.context))
        self.attributes = None
        if cfg.active("attributes"):
            self.attributes = AttributeMLP(input_dim=cfg.width("attributes"), hidden=cfg.attributes_hidden)
            feature += cfg.attributes_hidden
        self.frames = self.flow = None
        if cfg.use_frames:
            self.frames = FrameEncoder(height=FRAME_HEIGHT, width=FRAME_WIDTH, filters=cfg.conv_filters, kernel=cfg.conv_kernel,
                                       out_dim=cfg.frame_feature, downsample=cfg.frame_downsample)
            feature += cfg.frame_feature
        if cfg.use_flow:
            self.flow = FlowEncoder(backbone=cfg.flow_backbone, out_dim=cfg.flow_feature, temporal=cfg.flow_temporal,
                                    downsample=cfg.flow_downsample)
            feature += cfg.flow_feature
        self.crop = self.flow_stats = None  # the lean visual encoders (``ptinet-prep visual``'s inputs)
        if cfg.use_crop:
            self.crop = CropEncoder(size=CROP_SIZE, out_dim=cfg.crop_feature)
            feature += cfg.crop_feature
        if cfg.use_flow_stats:
            self.flow_stats = FlowStatsEncoder(input_dim=len(FLOW_STATS_COLUMNS), out_dim=cfg.flow_stats_feature,
                                               scale=cfg.flow_scale)
            feature += cfg.flow_stats_feature
        if cfg.channels_last:
            for enc in (self.frames, self.flow):
                if enc is not None:
                    enc.to(memory_format=torch.channels_last)
        self.feature_dim = feature
        self.dropout = nn.Dropout(cfg.dropout)  # on F, before both decoders: a regulariser beyond the paper
        decoder = dict(feature_dim=feature, hidden=cfg.decoder_hidden, every_step=cfg.decoder_feature == "every_step")
        self.trajectory_decoder = StepDecoder(in_dim=8, out_dim=4, **decoder)
        self.intention_decoder = self.sample_head = None
        if cfg.crossing_head == "steps":
            self.intention_decoder = StepDecoder(in_dim=1 + (8 if cfg.crossing_reads_trajectory else 0), out_dim=1,
                                                 **decoder)
        else:
            reads = feature + (cfg.decoder_hidden if cfg.crossing_reads_trajectory else 0)
            self.sample_head = SampleHead(in_dim=reads, hidden=cfg.decoder_hidden)
        self.wide = None  # built last, so that a seed gives every other module the same weights with it or without
        if cfg.crossing_wide:
            self.wide = WideCrossing(in_dim=WIDE_MOTION + sum(cfg.width(g) for g in self.coders))
        if cfg.trajectory_output == "residual_cv":  # starts as the constant-velocity extrapolation exactly
            nn.init.zeros_(self.trajectory_decoder.head.weight)
            nn.init.zeros_(self.trajectory_decoder.head.bias)

    def encoders(self) -> list[nn.Module]:
        """The modules that build F from the observation (every input encoder), not the decoders or heads."""
        return [m for m in (self.trajectory, self.coders, self.context, self.attributes, self.frames, self.flow,
                            self.crop, self.flow_stats) if m is not None]

    def fit_normalisation(self, windows) -> None:
        """Set ``vel_std`` and the numeric columns' statistics from training windows (a :class:`Windows`)."""
        if len(windows) == 0:
            raise ValueError("fit_normalisation: no windows to fit on")
        scale = np.tile(windows.image_size.astype(np.float64), 2)[:, None, :]
        boxes = np.concatenate([windows.obs_boxes, windows.future_boxes], axis=1) / scale
        vel = np.diff(boxes, axis=1).reshape(-1, 4)
        std = vel[np.isfinite(vel).all(axis=1)].std(axis=0)  # futures may end early (multi-horizon windows)
        self.vel_std.copy_(torch.as_tensor(np.where(std > 1e-8, std, 1.0), dtype=torch.float32))
        for g, coder in self.coders.items():
            coder.fit(windows.attributes if g == "attributes" else windows.groups[g])

    def _scale(self, batch) -> torch.Tensor:
        return batch["image_size"].to(self.vel_std.dtype).repeat(1, 2).unsqueeze(1)  # (B, 1, 4)

    def media_features(self, batch: dict) -> list[torch.Tensor]:
        """Frame, flow, crop and flow-statistics features, (B, frame_feature), (B, flow_feature),
        (B, crop_feature) and (B, flow_stats_feature), for the encoders in use.

        They are deterministic, so a caller that decodes one batch several times (best-of-K
        sampling) computes them once and passes them to :meth:`forward` as ``media``.
        """
        parts = []
        # autocast only where it does something: even disabled, it is a node torch.export cannot carry
        bf16 = torch.autocast(self.vel_std.device.type, dtype=torch.bfloat16) if self.config.media_bf16 else nullcontext()
        with bf16:
            if self.frames is not None:
                frames = batch["frames"].permute(0, 1, 4, 2, 3).float() / 255.0
                parts.append(self.frames(frames).float())
            if self.flow is not None:
                parts.append(self.flow(batch["flow"].float() / self.config.flow_scale).float())
        if self.crop is not None:
            parts.append(self.crop(batch["crop"]))
        if self.flow_stats is not None:
            parts.append(self.flow_stats(batch["flow_stats"]))
        return parts

    def encode(self, batch: dict, *, sample: bool, media: list[torch.Tensor] | None = None):
        """Concatenated features ``F`` (B, D), the last observed input (B, 8), KL (B,) and recon NLL (B,)."""
        boxes = batch["obs_boxes"].float() / self._scale(batch)
        vel = torch.cat([torch.zeros_like(boxes[:, :1]), boxes.diff(dim=1)], dim=1) / self.vel_std
        traj = torch.cat([boxes, vel], dim=-1)
        seen = traj if self.config.box_input == "image" else torch.cat([boxes - boxes[:, -1:], vel], dim=-1)
        z, _, kl, recon = self.trajectory(seen, sample=sample)
        parts = [z]
        for g, enc in self.context.items():
            zg, _, klg, recg = enc(self.coders[g](batch[g].float()), sample=sample)
            parts.append(zg)
            kl, recon = kl + klg, recon + recg
        if self.attributes is not None:
            parts.append(self.attributes(self.coders["attributes"](batch["attributes"].float())))
        parts += self.media_features(batch) if media is None else media
        return self.dropout(torch.cat(parts, dim=-1)), traj[:, -1], kl, recon

    def wide_input(self, batch: dict) -> torch.Tensor:
        """What :class:`WideCrossing` reads, (B, WIDE_MOTION + coded widths): every active context group's
        last observed step (attributes: the window's), coded as the encoders see it, then the motion cues of
        :class:`model.baselines.ContextEncoder` (the centre's mean velocity per frame in x and y over the
        observation and the log ratio of the last to the first box height, relative to the mean box height)
        and the last box in image-normalised coordinates (where the pedestrian is and how near)."""
        parts = [coder(batch[g].float() if g == "attributes" else batch[g][:, -1].float())
                 for g, coder in self.coders.items()]
        obs = batch["obs_boxes"].float()
        height = (obs[..., 3] - obs[..., 1]).clamp(min=1.0)
        centre = (obs[..., :2] + obs[..., 2:4]) / 2
        velocity = (centre[:, -1] - centre[:, 0]) / max(obs.shape[1] - 1, 1) / height.mean(dim=1, keepdim=True)
        growth = torch.log(height[:, -1] / height[:, 0]).unsqueeze(1)
        parts += [velocity, growth, obs[:, -1] / self._scale(batch)[:, 0]]
        return torch.cat(parts, dim=1)

    def base_velocity(self, batch: dict) -> torch.Tensor:
        """What the trajectory decoder's output is added to, (B, 4) in ``vel_std`` units: zeros for
        ``trajectory_output="velocity"``; for ``"residual_cv"`` the observation's mean velocity
        (last minus first box over m - 1 frames, as the constant-velocity baseline), so the decoder
        learns a correction to constant velocity."""
        boxes = batch["obs_boxes"].float() / self._scale(batch)
        if self.config.trajectory_output == "velocity" or boxes.shape[1] < 2:
            return boxes.new_zeros(boxes.shape[0], 4)
        return (boxes[:, -1] - boxes[:, 0]) / (boxes.shape[1] - 1) / self.vel_std

    def forward(self, batch: dict, *, horizon: int, sample: bool | None = None,
                media: list[torch.Tensor] | None = None) -> dict:
        if horizon < 1:
            raise ValueError(f"PTINet: horizon must be >= 1, got {horizon}")
        sample = self.training if sample is None else sample
        feature, last, kl, recon = self.encode(batch, sample=sample, media=media)
        vel, logits = self.decode(feature, last, self.base_velocity(batch), horizon)
        steps = torch.cumsum(vel * self.vel_std, dim=1)
        boxes_norm = last[:, None, :4] + steps
        # Pixels in float64, from the last observed pixel box: a float32 coordinate near 1920 px has a step of
        # 1.2e-4 px, more than the float noise between two batchings of the same window.
        scale = self._scale(batch).double()
        boxes = batch["obs_boxes"][:, -1:].double() + steps.double() * scale
        if self.wide is not None:  # after the decoder, whose next step reads its own probability alone
            logits = logits + self.wide(self.wide_input(batch))
        # calibrated after the decoder, whose next step reads the uncalibrated probability it was trained on
        logits = logits * self.crossing_calibration[0] + self.crossing_calibration[1]
        return {"boxes": boxes, "boxes_norm": boxes_norm, "cross_logit": logits, "kl": kl, "recon": recon}

    def set_calibration(self, scale: float, shift: float) -> None:
        """Output ``scale * logit + shift`` as ``cross_logit`` (:mod:`model.calibration`); (1, 0) is the raw logit."""
        self.crossing_calibration.copy_(torch.tensor([scale, shift], dtype=self.crossing_calibration.dtype))

    def decode(self, feature: torch.Tensor, last: torch.Tensor, base: torch.Tensor,
               horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Both decoders, stepped together: F (B, D), the last observed ``[box, vel]`` (B, 8) and
        :meth:`base_velocity` (B, 4) -> velocities (B, horizon, 4) in ``vel_std`` units and crossing
        logits (B, horizon).

        The trajectory decoder's output plus ``base`` is the velocity that moves its next input box
        (its input is ``[box + vel * vel_std, vel]``); the intention decoder is fed the sigmoid of its
        last logit (and, with ``crossing_reads_trajectory``, the trajectory decoder's new ``[box, vel]``)
        and starts from "not crossing", never from the observed crossing label: a vehicle is
        not told whether someone is crossing. (Earlier versions fed the last observed label: always 0 on
        the ptinet protocol's windows, which drop observations containing crossing, but not on the pie
        protocol's.) This is what :meth:`StepDecoder.forward` computes with those step functions, in
        fewer kernels a step (:meth:`StepDecoder.lean_step`; the head's bias and ``base`` are added once);
        ``tests/test_network.py`` compares the two. With ``crossing_head="sample"`` there is no intention
        decoder: :class:`SampleHead` reads F (and the trajectory decoder's last state) once.
        """
        traj, intent = self.trajectory_decoder, self.intention_decoder
        ht, ct = traj.initial_state(feature)
        wt, bt = traj.lean(feature)
        head_t, bias_t = traj.head.weight.t(), traj.head.bias + base  # the head's output plus base is the velocity
        if intent is not None:
            hi, ci = intent.initial_state(feature)
            wi, bi = intent.lean(feature)
            head_i, bias_i = intent.head.weight.t(), intent.head.bias
        x, box = last, last[:, :4]
        p = feature.new_zeros(feature.shape[0], 1)
        joint = self.config.crossing_reads_trajectory  # the step's new [box, vel] joins the intention input
        vels, logits = [], []
        for _ in range(horizon):
            ht, ct = traj.lean_step(x, ht, ct, wt, bt)
            vel = torch.addmm(bias_t, ht, head_t)
            box = torch.addcmul(box, vel, self.vel_std)
            x = torch.cat([box, vel], dim=1)
            vels.append(vel)
            if intent is None:
                continue
            hi, ci = intent.lean_step(torch.cat([p, x], dim=1) if joint else p, hi, ci, wi, bi)
            logit = torch.addmm(bias_i, hi, head_i)
            p = torch.sigmoid(logit)
            logits.append(logit)
        if intent is None:  # crossing_head "sample": one logit per window, the same at every step
            logit = self.sample_head(torch.cat([feature, ht], dim=1) if joint else feature)
            return torch.stack(vels, dim=1), logit.expand(-1, horizon)
        return torch.stack(vels, dim=1), torch.cat(logits, dim=1)


def trajectory_loss(boxes_norm: torch.Tensor, batch: dict, kind: str, *, prefixes: tuple[int, ...] = ()) -> torch.Tensor:
    """``kind`` (see :class:`LossConfig`) of predicted image-normalised boxes (B, n, 4) against the
    batch's, over the future steps it knows (NaN past a track's end is left out). With ``prefixes``
    (steps, each < n): the mean of that loss over the first k steps for each k and for all n."""
    n = boxes_norm.shape[1]
    if any(not 1 <= k < n for k in prefixes):
        raise ValueError(f"trajectory_loss: prefixes must be in [1, {n}) steps, got {prefixes}")
    scale = batch["image_size"].float().repeat(1, 2).unsqueeze(1).expand_as(boxes_norm)
    target = batch["future_boxes"].float() / scale
    return torch.stack([_trajectory_loss(boxes_norm[:, :k], target[:, :k], scale[:, :k], kind)
                        for k in sorted({*prefixes, n})]).mean()


def _trajectory_loss(pred: torch.Tensor, target: torch.Tensor, scale: torch.Tensor, kind: str) -> torch.Tensor:
    known = torch.isfinite(target).all(dim=-1)
    if not known.any():
        return pred.sum() * 0.0
    pred, target, scale = pred[known], target[known], scale[known]  # (K, 4): steps with a target
    if kind == "rmse":
        return torch.sqrt(F.mse_loss(pred, target) + 1e-12)
    error = (pred - target) * scale / scale[..., 3:]  # pixels / image height
    centre = (error[..., :2] + error[..., 2:]) / 2
    size = error[..., 2:] - error[..., :2]
    return (torch.sqrt((centre ** 2).sum(-1) + 1e-12) + torch.sqrt((size ** 2).sum(-1) + 1e-12)).mean()


def ptinet_loss(out: dict, batch: dict, config: LossConfig, *, prefixes: tuple[int, ...] = ()) -> dict[str, torch.Tensor]:
    """Loss terms of one batch (each a scalar tensor), ``loss`` their weighted sum.

    BCE is over future steps whose crossing code is 0 or 1 (code -1, unknown,
    is masked out; so are windows crossing during observation with
    ``onset_only``), positives weighted by ``pos_weight``; KL and the
    reconstruction NLL are averaged over the batch. With ``crossing_target="window"`` the BCE is over
    windows instead (see :class:`LossConfig`). ``prefixes``: ``config.horizons_s`` in steps
    (see :func:`trajectory_loss`).
    """
    traj = trajectory_loss(out["boxes_norm"], batch, config.trajectory, prefixes=prefixes)
    cross, logit = batch["future_crossing"], out["cross_logit"]
    if config.crossing_target == "window":  # as model.metrics.window_targets / window_scores, in torch
        known_negative = (cross == 0).all(dim=1, keepdim=True)
        cross = torch.where((cross == 1).any(dim=1, keepdim=True), 1, torch.where(known_negative, 0, -1))
        logit = logit.max(dim=1, keepdim=True).values
    mask = cross >= 0
    if config.onset_only:
        mask = mask & ~(batch["obs_crossing"] == 1).any(dim=1, keepdim=True)
    if mask.any():
        target = cross[mask].float()
        bce = F.binary_cross_entropy_with_logits(logit[mask], target, weight=1.0 + (config.pos_weight - 1.0) * target)
    else:
        bce = out["cross_logit"].sum() * 0.0
    kl, recon = out["kl"].mean(), out["recon"].mean()
    loss = config.lambda_traj * (config.beta * kl + traj + config.lambda_recon * recon) + config.lambda_int * bce
    return {"loss": loss, "traj": traj, "bce": bce, "kl": kl, "recon": recon}
