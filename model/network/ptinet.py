"""PTINet: encoders -> concatenated features F -> a trajectory decoder and a crossing head, built by
:func:`build_ptinet` from a :class:`model.network.config.ModelConfig`.

Inputs are the raw window arrays (see :mod:`model.windows.dataset`); the model does its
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

The decoders run fused LSTM steps (:meth:`StepDecoder.fused_step`: one matmul a step, where
``nn.LSTMCell`` launches more kernels); ``tests/test_network.py`` keeps the plain cell loop as their oracle.

The normalisation statistics are buffers, so they travel in the state dict.
"""
from __future__ import annotations

from contextlib import nullcontext
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from pipeline.schema import CROP_SIZE, FLOW_STATS_COLUMNS, FRAME_HEIGHT, FRAME_WIDTH

from .config import CONTEXT_GROUPS, SEQUENCE_GROUPS, LossConfig, ModelConfig
from .encoders import AttributeMLP, CropEncoder, FlowEncoder, FlowStatsEncoder, FrameEncoder, LSTMEncoder, LSTMVAE
from .future_latent import FutureCVAE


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


class ObservationEncoder(nn.Module):
    """Every input encoder, their features concatenated into F.

    ``forward(batch, *, trajectory (B, m, 8), sample, media=None) -> (F (B, feature_dim), kl (B,), recon (B,))``:
    ``trajectory`` is the observation's image-normalised boxes and standardised velocities (what
    :meth:`PTINet.encode` makes of the pixels), ``batch`` holds the raw codes and the media the parts read.
    ``kl`` and ``recon`` are sums over the VAE blocks (zeros without VAE).

    The ``trajectory`` encoder reads it (``box_input="last"``: its boxes minus the last observed one);
    ``coders`` turn each context group's raw codes into model inputs; ``context`` holds one sequence encoder a
    group, ``attributes`` (or None) the static attributes' MLP; ``frames``, ``flow``, ``crop`` and
    ``flow_stats`` (each or None) the media encoders. F is dropped out at ``dropout``.
    """

    def __init__(self, *, trajectory: nn.Module, coders: nn.ModuleDict, context: nn.ModuleDict,
                 attributes: nn.Module | None = None, frames: nn.Module | None = None, flow: nn.Module | None = None,
                 crop: nn.Module | None = None, flow_stats: nn.Module | None = None, box_input: str = "image",
                 dropout: float = 0.0, media_bf16: bool = False, flow_scale: float = 10.0):
        super().__init__()
        if trajectory.input_dim != 8:
            raise ValueError(f"ObservationEncoder: expected a trajectory encoder of 8 inputs ([box, vel]), "
                             f"got {trajectory.input_dim}")
        missing = sorted({*context, *(["attributes"] if attributes is not None else [])} - set(coders))
        if missing:
            raise ValueError(f"ObservationEncoder: expected a coder for every encoded group, got none for {missing}")
        for g, enc in [*context.items(), *([("attributes", attributes)] if attributes is not None else [])]:
            if enc.input_dim != coders[g].width:
                raise ValueError(f"ObservationEncoder: the {g} encoder expected {enc.input_dim} inputs, "
                                 f"its coder gives {coders[g].width}")
        if box_input not in ("image", "last"):
            raise ValueError(f"ObservationEncoder: box_input expected 'image' or 'last', got {box_input!r}")
        self.trajectory, self.coders, self.context, self.attributes = trajectory, coders, context, attributes
        self.frames, self.flow, self.crop, self.flow_stats = frames, flow, crop, flow_stats
        self.box_input, self.media_bf16, self.flow_scale = box_input, media_bf16, flow_scale
        self.dropout = nn.Dropout(dropout)  # on F, before both decoders: a regulariser beyond the paper
        media = (frames, flow, crop, flow_stats)
        self.feature_dim = (trajectory.latent + sum(enc.latent for enc in context.values())
                            + (attributes.out_dim if attributes is not None else 0)
                            + sum(enc.out_dim for enc in media if enc is not None))

    def media_features(self, batch: dict) -> list[torch.Tensor]:
        """Frame, flow, crop and flow-statistics features, (B, frame_feature), (B, flow_feature),
        (B, crop_feature) and (B, flow_stats_feature), for the encoders in use.

        They are deterministic, so a caller that decodes one batch several times (best-of-K
        sampling) computes them once and passes them to :meth:`forward` as ``media``.
        """
        parts = []
        # autocast only where it does something: even disabled, it is a node torch.export cannot carry
        bf16 = (torch.autocast(next(self.parameters()).device.type, dtype=torch.bfloat16) if self.media_bf16
                else nullcontext())
        with bf16:
            if self.frames is not None:
                frames = batch["frames"].permute(0, 1, 4, 2, 3).float() / 255.0
                parts.append(self.frames(frames).float())
            if self.flow is not None:
                parts.append(self.flow(batch["flow"].float() / self.flow_scale).float())
        if self.crop is not None:
            parts.append(self.crop(batch["crop"]))
        if self.flow_stats is not None:
            parts.append(self.flow_stats(batch["flow_stats"]))
        return parts

    def forward(self, batch: dict, *, trajectory: torch.Tensor, sample: bool,
                media: list[torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if trajectory.ndim != 3 or trajectory.shape[-1] != 8:
            raise ValueError(f"ObservationEncoder: expected a trajectory of shape (B, m, 8), got {tuple(trajectory.shape)}")
        boxes, vel = trajectory[..., :4], trajectory[..., 4:]
        seen = trajectory if self.box_input == "image" else torch.cat([boxes - boxes[:, -1:], vel], dim=-1)
        z, _, kl, recon = self.trajectory(seen, sample=sample)
        parts = [z]
        for g, enc in self.context.items():
            zg, _, klg, recg = enc(self.coders[g](batch[g].float()), sample=sample)
            parts.append(zg)
            kl, recon = kl + klg, recon + recg
        if self.attributes is not None:
            parts.append(self.attributes(self.coders["attributes"](batch["attributes"].float())))
        parts += self.media_features(batch) if media is None else media
        return self.dropout(torch.cat(parts, dim=-1)), kl, recon


class StepDecoder(nn.Module):
    """An LSTM decoder whose initial state comes from F, stepped by its owner one fused step at a time
    (``every_step``: F joins the input at every step too, so the context need not survive in the state
    alone over the horizon, as in Rasouli et al.'s PIE trajectory decoder).

    Parts: ``init_h`` and ``init_c`` (F (B, feature_dim) -> (B, hidden)), ``cell`` (an ``nn.LSTMCell`` of
    ``in_dim`` (+ ``feature_dim``) inputs, kept for its weights) and ``head`` ((B, hidden) -> (B, out_dim)).
    """

    def __init__(self, *, feature_dim: int, in_dim: int, out_dim: int, hidden: int = 512, every_step: bool = False):
        super().__init__()
        self.feature_dim, self.in_dim, self.every_step = feature_dim, in_dim, every_step
        self.init_h = nn.Linear(feature_dim, hidden)
        self.init_c = nn.Linear(feature_dim, hidden)
        self.cell = nn.LSTMCell(in_dim + (feature_dim if every_step else 0), hidden)
        self.head = nn.Linear(hidden, out_dim)

    def initial_state(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(h, c)``, each (B, hidden), from F (B, D)."""
        if feature.ndim != 2 or feature.shape[1] != self.feature_dim:
            raise ValueError(f"{type(self).__name__}: expected F of shape (B, {self.feature_dim}), "
                             f"got {tuple(feature.shape)}")
        return torch.tanh(self.init_h(feature)), self.init_c(feature)

    def fused_weights(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """What :meth:`fused_step` needs for one batch: the weights ``w`` (in_dim + hidden, 4 hidden) that map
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
    def fused_step(x: torch.Tensor, h: torch.Tensor, c: torch.Tensor, w: torch.Tensor, b: torch.Tensor):
        """One LSTMCell step in the fewest kernels: one matmul and six pointwise ops, the same arithmetic as
        ``self.cell`` up to float rounding. ``x`` (B, in_dim), ``h`` and ``c`` (B, hidden) -> ``(h, c)``."""
        n = h.shape[1]
        gates = torch.addmm(b, torch.cat([x, h], dim=1), w)
        i, f, o = gates[:, : 3 * n].sigmoid().chunk(3, dim=1)
        c = torch.addcmul(f * c, i, gates[:, 3 * n :].tanh())
        return o * c.tanh(), c


class TrajectoryState(NamedTuple):
    """The trajectory decoder between steps: its input ``x`` (B, 8) (the last ``[box, vel]``), ``h`` and ``c``
    (B, hidden), and the batch's fused weights and head (:meth:`StepDecoder.fused_weights`); with
    ``reads_crossing``, ``crossing_vel`` (B, 4), the velocity a crossing adds."""

    x: torch.Tensor
    h: torch.Tensor
    c: torch.Tensor
    w: torch.Tensor
    b: torch.Tensor
    head_w: torch.Tensor
    head_b: torch.Tensor
    crossing_vel: torch.Tensor | None = None


class TrajectoryDecoder(StepDecoder):
    """Velocities from F, fed its own ``[box, vel]`` back: ``start(feature (B, D), last (B, 8), base (B, 4))``
    then ``step(state, vel_std (4,)) -> (state, vel (B, 4))`` once a future step, ``vel`` in ``vel_std`` units.

    ``reads_crossing``: ``step`` also takes ``crossing`` (B, 1), the intention decoder's probability p for the
    step, as a ninth input, and adds p times the crossing velocity to the velocity: the expected velocity of a
    pedestrian who crosses with probability p, so that the path follows a crossing the intention decoder
    foresees. The crossing velocity is ``crossing_velocity([F, last])`` (an MLP of one hidden layer, (B, D + 8)
    -> (B, 4), whose output layer starts at zero; ``last`` is the last observed ``[box, vel]``: where the
    pedestrian stands says which way a crossing goes) in box heights a frame, turned into ``vel_std`` units
    with the last observed box's height: a walk's speed in the image scales with the walker's size, and in
    those units the head learns one speed for near and far pedestrians.

    ``output="velocity"``: the head's output is the velocity; ``"residual_cv"``: it is added to the
    observation's mean velocity (:meth:`base`), and the head starts at zero, so that an untrained decoder
    is the constant-velocity extrapolation exactly.
    """

    def __init__(self, *, feature_dim: int, hidden: int = 512, every_step: bool = False, output: str = "velocity",
                 reads_crossing: bool = False):
        super().__init__(feature_dim=feature_dim, in_dim=8 + (1 if reads_crossing else 0), out_dim=4, hidden=hidden,
                         every_step=every_step)
        self.reads_crossing = reads_crossing
        if reads_crossing:
            self.crossing_velocity = nn.Sequential(nn.Linear(feature_dim + 8, hidden), nn.ReLU(), nn.Linear(hidden, 4))
            nn.init.zeros_(self.crossing_velocity[-1].weight)
            nn.init.zeros_(self.crossing_velocity[-1].bias)
        if output not in ("velocity", "residual_cv"):
            raise ValueError(f"TrajectoryDecoder: output expected 'velocity' or 'residual_cv', got {output!r}")
        self.output = output
        if output == "residual_cv":
            nn.init.zeros_(self.head.weight)
            nn.init.zeros_(self.head.bias)

    def base(self, boxes: torch.Tensor, vel_std: torch.Tensor) -> torch.Tensor:
        """What the head's output is added to, (B, 4) in ``vel_std`` units, from the observed image-normalised
        ``boxes`` (B, m, 4): zeros, or for ``"residual_cv"`` the mean velocity (last minus first box over
        m - 1 frames, as the constant-velocity baseline)."""
        if self.output == "velocity" or boxes.shape[1] < 2:
            return boxes.new_zeros(boxes.shape[0], 4)
        return (boxes[:, -1] - boxes[:, 0]) / (boxes.shape[1] - 1) / vel_std

    def start(self, feature: torch.Tensor, *, last: torch.Tensor, base: torch.Tensor,
              vel_std: torch.Tensor | None = None) -> TrajectoryState:
        h, c = self.initial_state(feature)
        w, b = self.fused_weights(feature)
        # the head's bias and base are added once: the head's output plus base is the velocity
        crossing_vel = None
        if self.reads_crossing:
            if vel_std is None:
                raise ValueError("TrajectoryDecoder: reads_crossing expected vel_std (4,) to scale the crossing velocity")
            height = (last[:, 3] - last[:, 1]).unsqueeze(1)  # image-normalised, as the box heights it counts in
            crossing_vel = self.crossing_velocity(torch.cat([feature, last], dim=1)) * height / vel_std
        return TrajectoryState(last, h, c, w, b, self.head.weight.t(), self.head.bias + base, crossing_vel)

    def step(self, state: TrajectoryState, *, vel_std: torch.Tensor,
             crossing: torch.Tensor | None = None) -> tuple[TrajectoryState, torch.Tensor]:
        if self.reads_crossing != (crossing is not None):
            raise ValueError(f"TrajectoryDecoder: reads_crossing is {self.reads_crossing}, expected a crossing "
                             f"probability exactly then, got {'one' if crossing is not None else 'none'}")
        x = state.x if crossing is None else torch.cat([state.x, crossing], dim=1)
        h, c = self.fused_step(x, state.h, state.c, state.w, state.b)
        vel = torch.addmm(state.head_b, h, state.head_w)
        if crossing is not None:
            vel = torch.addcmul(vel, crossing, state.crossing_vel)
        box = torch.addcmul(state.x[:, :4], vel, vel_std)
        return state._replace(x=torch.cat([box, vel], dim=1), h=h, c=c), vel


class CrossingHead(nn.Module):
    """The interface :meth:`PTINet.decode` steps beside the trajectory decoder.

    * ``start(feature (B, D)) -> state``;
    * ``step(state, x (B, 8)) -> state``, once a future step, with the trajectory decoder's new ``[box, vel]``;
    * ``logits(state, *, feature (B, D), trajectory_hidden (B, H), horizon) -> (B, horizon)``, after the last step;
    * ``probability(state) -> (B, 1)``, the crossing probability of the step just taken (heads with one per step).

    ``reads_trajectory``: the head also reads what the trajectory decoder has decoded.
    """

    def __init__(self, *, feature_dim: int, reads_trajectory: bool):
        super().__init__()
        self.feature_dim, self.reads_trajectory = feature_dim, reads_trajectory

    def start(self, feature: torch.Tensor):
        raise NotImplementedError

    def step(self, state, x: torch.Tensor):
        raise NotImplementedError

    def logits(self, state, *, feature: torch.Tensor, trajectory_hidden: torch.Tensor, horizon: int) -> torch.Tensor:
        raise NotImplementedError

    def probability(self, state) -> torch.Tensor:
        raise NotImplementedError(f"{type(self).__name__} gives no crossing probability per step")


class StepCrossingHead(CrossingHead):
    """The paper's intention decoder: a logit per future step from a :class:`StepDecoder` (``decoder``,
    1 output) fed the sigmoid of its last logit (and, with ``reads_trajectory``, the trajectory decoder's new
    ``[box, vel]``). It starts from "not crossing", never from the observed crossing label: a vehicle is
    not told whether someone is crossing."""

    def __init__(self, *, decoder: StepDecoder, reads_trajectory: bool):
        super().__init__(feature_dim=decoder.feature_dim, reads_trajectory=reads_trajectory)
        expected = 1 + (8 if reads_trajectory else 0)
        if decoder.in_dim != expected or decoder.head.out_features != 1:
            raise ValueError(f"StepCrossingHead: expected a decoder of {expected} inputs and 1 output, "
                             f"got {decoder.in_dim} and {decoder.head.out_features}")
        self.decoder = decoder

    def start(self, feature: torch.Tensor):
        h, c = self.decoder.initial_state(feature)
        w, b = self.decoder.fused_weights(feature)
        return h, c, w, b, feature.new_zeros(feature.shape[0], 1), []

    def step(self, state, x: torch.Tensor):
        h, c, w, b, p, logits = state
        h, c = self.decoder.fused_step(torch.cat([p, x], dim=1) if self.reads_trajectory else p, h, c, w, b)
        logit = torch.addmm(self.decoder.head.bias, h, self.decoder.head.weight.t())
        return h, c, w, b, torch.sigmoid(logit), [*logits, logit]

    def logits(self, state, *, feature: torch.Tensor, trajectory_hidden: torch.Tensor, horizon: int) -> torch.Tensor:
        return torch.cat(state[-1], dim=1)

    def probability(self, state) -> torch.Tensor:
        return state[4]


class SampleCrossingHead(CrossingHead):
    """One crossing logit per window, the same at every step: an MLP with one hidden layer (``net``) read
    once after the last step, from F and, with ``reads_trajectory``, the trajectory decoder's last hidden
    state (what it has decoded of the whole horizon). A benchmark with one label per sample (PCPA) then
    trains on, and scores, the sample once, where the intention decoder gives it the highest of its steps."""

    def __init__(self, *, feature_dim: int, hidden: int, reads_trajectory: bool, trajectory_hidden: int = 0):
        super().__init__(feature_dim=feature_dim, reads_trajectory=reads_trajectory)
        if reads_trajectory and trajectory_hidden < 1:
            raise ValueError(f"SampleCrossingHead: reads_trajectory expected the trajectory decoder's hidden size, "
                             f"got {trajectory_hidden}")
        self.in_dim = feature_dim + (trajectory_hidden if reads_trajectory else 0)
        self.net = nn.Sequential(nn.Linear(self.in_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def start(self, feature: torch.Tensor):
        return None

    def step(self, state, x: torch.Tensor):
        return state

    def logits(self, state, *, feature: torch.Tensor, trajectory_hidden: torch.Tensor, horizon: int) -> torch.Tensor:
        x = torch.cat([feature, trajectory_hidden], dim=1) if self.reads_trajectory else feature
        if x.shape[1] != self.in_dim:
            raise ValueError(f"SampleCrossingHead: expected {self.in_dim} inputs, got shape {tuple(x.shape)}")
        return self.net(x).expand(-1, horizon)


# State-dict prefixes of checkpoints written before the network was composed of parts -> today's.
LEGACY_PREFIXES = {
    **{name: f"encoders.{name}" for name in ("trajectory", "coders", "context", "attributes", "frames", "flow",
                                             "crop", "flow_stats")},
    "intention_decoder": "crossing_head.decoder",
    "sample_head": "crossing_head",
}


def _rename_legacy_keys(module, state_dict, prefix, *args) -> None:
    for key in [k for k in state_dict if k.startswith(prefix)]:
        first, _, rest = key[len(prefix):].partition(".")
        if first in LEGACY_PREFIXES and rest:
            state_dict[f"{prefix}{LEGACY_PREFIXES[first]}.{rest}"] = state_dict.pop(key)


class PTINet(nn.Module):
    """The multi-task model: ``encoders`` (:class:`ObservationEncoder`) -> F -> ``trajectory_decoder``
    (:class:`TrajectoryDecoder`) and ``crossing_head`` (a :class:`CrossingHead`), stepped together. With a
    ``future_latent`` (:class:`model.network.future_latent.FutureCVAE`), the trajectory decoder reads
    ``[F, z]``: in training ``z`` comes from the posterior, which reads the batch's ``future_boxes``; out of
    training from the prior (its mean when not sampling), and the future is not read.
    Build it from a :class:`ModelConfig` with :func:`build_ptinet`; ``config`` is the one it was built from
    (what its callers read the input layout from).

    ``forward(batch, horizon=n)`` returns ``boxes`` (B, n, 4) float64 pixels, ``boxes_norm`` (B, n, 4)
    image-normalised, ``cross_logit`` (B, n), ``kl`` (B,) and ``recon`` (B,) (sums over the VAE
    blocks and the future latent's KL; zeros without either).

    ``batch`` holds ``obs_boxes`` (B, m, 4) pixels, ``image_size`` (B, 2)
    (width, height), the raw codes ``behaviour``
    / ``scene`` / ``ego`` / ``appearance`` (B, m, C_g) and ``attributes`` (B, C_a), and when
    used ``frames`` (B, m, 240, 420, 3) uint8, ``flow`` (B, m, 2, 240, 420), ``crop`` (B, m, 32, 32, 3)
    uint8 and ``flow_stats`` (B, m, 12) (see :mod:`pipeline.schema`). The crossing
    labels (``obs_crossing``, ``future_crossing``) are read by the loss alone, never by the model.
    """

    def __init__(self, *, encoders: ObservationEncoder, trajectory_decoder: TrajectoryDecoder,
                 crossing_head: CrossingHead, config: ModelConfig, future_latent: FutureCVAE | None = None):
        super().__init__()
        latent = future_latent.latent if future_latent is not None else 0
        for name, part, extra in (("trajectory_decoder", trajectory_decoder, latent), ("crossing_head", crossing_head, 0),
                                  ("future_latent", future_latent, 0)):
            if part is not None and part.feature_dim != encoders.feature_dim + extra:
                raise ValueError(f"PTINet: the {name} expected F of {part.feature_dim - extra} features, the encoders "
                                 f"give {encoders.feature_dim}" + (f" (and the future latent {extra})" if extra else ""))
        self.config = config
        self.register_buffer("vel_std", torch.ones(4))
        # (scale, shift) of the crossing logit (model.network.calibration): the identity while training; set from the
        # checkpoint's record, not its state dict, so that weights and calibration are loaded and fitted apart
        self.register_buffer("crossing_calibration", torch.tensor([1.0, 0.0]), persistent=False)
        self.encoders, self.trajectory_decoder, self.crossing_head = encoders, trajectory_decoder, crossing_head
        self.future_latent = future_latent
        self.register_load_state_dict_pre_hook(_rename_legacy_keys)

    @property
    def feature_dim(self) -> int:
        return self.encoders.feature_dim

    def fit_normalisation(self, windows) -> None:
        """Set ``vel_std`` and the numeric columns' statistics from training windows (a :class:`Windows`)."""
        if len(windows) == 0:
            raise ValueError("fit_normalisation: no windows to fit on")
        scale = np.tile(windows.image_size.astype(np.float64), 2)[:, None, :]
        boxes = np.concatenate([windows.obs_boxes, windows.future_boxes], axis=1) / scale
        vel = np.diff(boxes, axis=1).reshape(-1, 4)
        std = vel[np.isfinite(vel).all(axis=1)].std(axis=0)  # futures may end early (multi-horizon windows)
        self.vel_std.copy_(torch.as_tensor(np.where(std > 1e-8, std, 1.0), dtype=torch.float32))
        for g, coder in self.encoders.coders.items():
            coder.fit(windows.attributes if g == "attributes" else windows.groups[g])

    def _scale(self, batch) -> torch.Tensor:
        return batch["image_size"].to(self.vel_std.dtype).repeat(1, 2).unsqueeze(1)  # (B, 1, 4)

    def media_features(self, batch: dict) -> list[torch.Tensor]:
        """:meth:`ObservationEncoder.media_features`: computed once, passed to :meth:`forward` as ``media``."""
        return self.encoders.media_features(batch)

    def encode(self, batch: dict, *, sample: bool, media: list[torch.Tensor] | None = None):
        """Concatenated features ``F`` (B, D), the last observed input (B, 8), KL (B,) and recon NLL (B,)."""
        boxes = batch["obs_boxes"].float() / self._scale(batch)
        vel = torch.cat([torch.zeros_like(boxes[:, :1]), boxes.diff(dim=1)], dim=1) / self.vel_std
        traj = torch.cat([boxes, vel], dim=-1)
        feature, kl, recon = self.encoders(batch, trajectory=traj, sample=sample, media=media)
        return feature, traj[:, -1], kl, recon

    def base_velocity(self, batch: dict) -> torch.Tensor:
        """:meth:`TrajectoryDecoder.base` of the batch's observed boxes, (B, 4) in ``vel_std`` units."""
        return self.trajectory_decoder.base(batch["obs_boxes"].float() / self._scale(batch), self.vel_std)

    def forward(self, batch: dict, *, horizon: int, sample: bool | None = None,
                media: list[torch.Tensor] | None = None) -> dict:
        if horizon < 1:
            raise ValueError(f"PTINet: horizon must be >= 1, got {horizon}")
        sample = self.training if sample is None else sample
        feature, last, kl, recon = self.encode(batch, sample=sample, media=media)
        trajectory_feature = feature
        if self.future_latent is not None:
            future = batch["future_boxes"].float() / self._scale(batch) if self.training else None
            z, kl_z = self.future_latent(feature, sample=sample, future=future, last_box=last[:, :4], vel_std=self.vel_std)
            trajectory_feature, kl = torch.cat([feature, z], dim=1), kl + kl_z
        vel, logits = self.decode(feature, last, self.base_velocity(batch), horizon,
                                  trajectory_feature=trajectory_feature)
        steps = torch.cumsum(vel * self.vel_std, dim=1)
        boxes_norm = last[:, None, :4] + steps
        # Pixels in float64, from the last observed pixel box: a float32 coordinate near 1920 px is too coarse
        # to keep two batchings of the same window equal.
        scale = self._scale(batch).double()
        boxes = batch["obs_boxes"][:, -1:].double() + steps.double() * scale
        # calibrated after the decoder, whose next step reads the uncalibrated probability it was trained on
        logits = logits * self.crossing_calibration[0] + self.crossing_calibration[1]
        return {"boxes": boxes, "boxes_norm": boxes_norm, "cross_logit": logits, "kl": kl, "recon": recon}

    def set_calibration(self, scale: float, shift: float) -> None:
        """Output ``scale * logit + shift`` as ``cross_logit`` (:mod:`model.network.calibration`); (1, 0) is the raw logit."""
        self.crossing_calibration.copy_(torch.tensor([scale, shift], dtype=self.crossing_calibration.dtype))

    def decode(self, feature: torch.Tensor, last: torch.Tensor, base: torch.Tensor, horizon: int, *,
               trajectory_feature: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Both decoders, stepped together: F (B, D), the last observed ``[box, vel]`` (B, 8) and
        :meth:`base_velocity` (B, 4) -> velocities (B, horizon, 4) in ``vel_std`` units and crossing
        logits (B, horizon). ``trajectory_feature``: what the trajectory decoder reads instead of F
        (``[F, z]`` with a future latent)."""
        trajectory_feature = feature if trajectory_feature is None else trajectory_feature
        trajectory = self.trajectory_decoder.start(trajectory_feature, last=last, base=base, vel_std=self.vel_std)
        crossing = self.crossing_head.start(feature)
        vels = []
        for _ in range(horizon):
            if self.trajectory_decoder.reads_crossing:
                # the intention decoder steps first (reading the box before this step) and its probability is
                # detached, so that the trajectory loss cannot bend what the crossing head says
                crossing = self.crossing_head.step(crossing, trajectory.x)
                p = self.crossing_head.probability(crossing).detach()
                trajectory, vel = self.trajectory_decoder.step(trajectory, vel_std=self.vel_std, crossing=p)
            else:
                trajectory, vel = self.trajectory_decoder.step(trajectory, vel_std=self.vel_std)
                crossing = self.crossing_head.step(crossing, trajectory.x)
            vels.append(vel)
        logits = self.crossing_head.logits(crossing, feature=feature, trajectory_hidden=trajectory.h, horizon=horizon)
        return torch.stack(vels, dim=1), logits


def build_encoders(config: ModelConfig) -> ObservationEncoder:
    """The :class:`ObservationEncoder` of ``config``: the sequence encoders are LSTM-VAEs (``use_vae``) or plain
    LSTMs, one for the trajectory and one for each active sequence group; then the attributes' MLP and the
    media encoders in use."""
    cfg = config
    sequence = LSTMVAE if cfg.use_vae else LSTMEncoder
    size = dict(hidden=cfg.hidden, latent=cfg.latent, layers=cfg.layers)
    trajectory = sequence(input_dim=8, **size)
    coders = nn.ModuleDict({g: GroupCoder(columns=getattr(cfg, f"{g}_columns")) for g in CONTEXT_GROUPS if cfg.active(g)})
    context = nn.ModuleDict({g: sequence(input_dim=cfg.width(g), **size) for g in SEQUENCE_GROUPS if cfg.active(g)})
    attributes = (AttributeMLP(input_dim=cfg.width("attributes"), hidden=cfg.attributes_hidden)
                  if cfg.active("attributes") else None)
    frames = (FrameEncoder(height=FRAME_HEIGHT, width=FRAME_WIDTH, filters=cfg.conv_filters, kernel=cfg.conv_kernel,
                           out_dim=cfg.frame_feature, downsample=cfg.frame_downsample) if cfg.use_frames else None)
    flow = (FlowEncoder(backbone=cfg.flow_backbone, out_dim=cfg.flow_feature, temporal=cfg.flow_temporal,
                        downsample=cfg.flow_downsample) if cfg.use_flow else None)
    crop = CropEncoder(size=CROP_SIZE, out_dim=cfg.crop_feature) if cfg.use_crop else None
    flow_stats = (FlowStatsEncoder(input_dim=len(FLOW_STATS_COLUMNS), out_dim=cfg.flow_stats_feature,
                                   scale=cfg.flow_scale) if cfg.use_flow_stats else None)
    if cfg.channels_last:
        for enc in (frames, flow):
            if enc is not None:
                enc.to(memory_format=torch.channels_last)
    return ObservationEncoder(trajectory=trajectory, coders=coders, context=context, attributes=attributes,
                              frames=frames, flow=flow, crop=crop, flow_stats=flow_stats, box_input=cfg.box_input,
                              dropout=cfg.dropout, media_bf16=cfg.media_bf16, flow_scale=cfg.flow_scale)


def build_crossing_head(config: ModelConfig, *, feature_dim: int) -> CrossingHead:
    """``config.crossing_head``'s head: ``"steps"`` a :class:`StepCrossingHead`, ``"sample"`` a
    :class:`SampleCrossingHead`."""
    cfg, joint = config, config.crossing_reads_trajectory
    if cfg.crossing_head == "steps":
        decoder = StepDecoder(feature_dim=feature_dim, in_dim=1 + (8 if joint else 0), out_dim=1,
                              hidden=cfg.decoder_hidden, every_step=cfg.decoder_feature == "every_step")
        return StepCrossingHead(decoder=decoder, reads_trajectory=joint)
    if cfg.crossing_head == "sample":
        return SampleCrossingHead(feature_dim=feature_dim, hidden=cfg.decoder_hidden, reads_trajectory=joint,
                                  trajectory_hidden=cfg.decoder_hidden)
    raise ValueError(f"build_crossing_head: expected crossing_head 'steps' or 'sample', got {cfg.crossing_head!r}")


def build_ptinet(config: ModelConfig) -> PTINet:
    """The :class:`PTINet` that ``config`` describes. The parts are built in a fixed order (encoders, trajectory
    decoder, crossing head, future latent), so that one seed gives one set of initial weights, and a model
    without a future latent the weights it had before there was one."""
    encoders = build_encoders(config)
    trajectory_decoder = TrajectoryDecoder(feature_dim=encoders.feature_dim + config.future_latent,
                                           hidden=config.decoder_hidden,
                                           every_step=config.decoder_feature == "every_step",
                                           output=config.trajectory_output,
                                           reads_crossing=config.trajectory_reads_crossing)
    crossing_head = build_crossing_head(config, feature_dim=encoders.feature_dim)
    future_latent = (FutureCVAE(feature_dim=encoders.feature_dim, latent=config.future_latent, hidden=config.hidden)
                     if config.future_latent else None)
    return PTINet(encoders=encoders, trajectory_decoder=trajectory_decoder, crossing_head=crossing_head, config=config,
                  future_latent=future_latent)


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
    if config.crossing_target == "window":  # as model.evaluation.metrics.window_targets / window_scores, in torch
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
