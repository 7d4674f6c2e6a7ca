"""Configuration of the model, its loss and the trainer: frozen dataclasses, stored in every checkpoint as plain data.

This module imports no torch, so that the command line (``cli.py``) takes its
options from here without loading the network. Each field carries its help,
unit and choices (:func:`setting`): ``ptinet train --help``, ``--set
FIELD=VALUE`` and ``--config FILE`` are generated from them and checked
against them (:func:`parse_value`, :func:`ignored_fields`, docs/config.md).

The classes' defaults are the paper's (Adam, lr 1e-4, eps 1e-9, weight decay
1e-4, polynomial decay with power 0.9, 200 epochs, batch size 4, 512 hidden
units, LSTM-VAEs) and the ``ptinet`` protocol's windows (16 observed frames,
longest horizon 1.5 s, stride 16, windows whose observation contains crossing
dropped): ``ptinet train --preset paper``. ``ptinet train``'s own default is
the ``lean`` preset (:func:`preset_values`).
"""
from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field, fields, replace

from model.windows.protocols import TRAINABLE, get_protocol

TRAIN_PROTOCOLS = ("ptinet", "pie", "pcpa")  # the shipped protocols whose windows a run can train on

SEQUENCE_GROUPS = ("behaviour", "scene", "ego", "appearance")
CONTEXT_GROUPS = ("attributes", *SEQUENCE_GROUPS)
TRAJECTORY_OUTPUTS = ("velocity", "residual_cv")
BOX_INPUTS = ("image", "last")
DECODER_FEATURES = ("start", "every_step")
CROSSING_HEADS = ("steps", "sample")
FLOW_BACKBONES = ("resnet50", "resnet18")
FLOW_TEMPORALS = ("mean", "lstm")
TRAJECTORY_LOSSES = ("rmse", "displacement")
CROSSING_TARGETS = ("steps", "window")
# Which inputs a model may read. Every set reads the tracked boxes (and their velocities) and, where the
# shards have them, frames and flow. `observable` adds only what a vehicle has online: its own motion
# (JAAD's vehicle actions, PIE's OBD). `annotated` adds the annotated behaviour, scene, attributes and
# appearance groups. A label, or anything derived from one (crossing, crossing point, intention), is in
# neither: the data manifests keep them out of every group (tests/test_config.py checks it).
INPUT_SETS = {"observable": ("ego",), "annotated": ("ego", "behaviour", "scene", "attributes", "appearance")}
ANNOTATED_GROUPS = tuple(g for g in INPUT_SETS["annotated"] if g not in INPUT_SETS["observable"])


def setting(default=MISSING, *, help: str, unit: str = "", choices: tuple = (), derived: str = "",
            factory=MISSING):
    """A config field that carries what the command line shows and checks: ``help``, its ``unit``
    (seconds, frames...), its ``choices``; ``derived`` names where a field no option sets comes from."""
    meta = {"help": help, "unit": unit, "choices": tuple(choices), "derived": derived}
    if factory is not MISSING:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input layout. Defaults are the paper's sizes.

    ``<group>_columns`` give each column's one-hot width (its vocabulary size)
    or 0 for a numeric column; an empty tuple means the dataset lacks the group.
    Build them from a manifest with :meth:`for_manifest`. ``use_appearance``
    (JAAD's per-frame pose and clothing flags: facing left/right/front/back,
    bags, phone...) is off by default: the paper does not read the group.
    ``crossing_reads_trajectory`` feeds the intention decoder, besides its last
    probability, the trajectory decoder's new ``[box, velocity]`` at each step.
    ``crossing_head`` ``"steps"`` is the paper's intention decoder, a logit per future step;
    ``"sample"`` is one logit per window (:class:`model.network.ptinet.SampleCrossingHead`, from F and, with
    ``crossing_reads_trajectory``, the trajectory decoder's last state), the same at every step: a
    benchmark with one label per sample (PCPA) then scores that logit, not the highest of 60.
    ``trajectory_reads_crossing`` steps the intention decoder first and feeds its probability p for the step
    to the trajectory decoder, which adds p times a crossing velocity it learns
    (:class:`model.network.ptinet.TrajectoryDecoder`), so that a crossing the head foresees moves the predicted path;
    with ``crossing_reads_trajectory`` too, the intention decoder then reads the box of the step before.
    """

    behaviour_columns: tuple[int, ...] = setting((), help="One-hot width of each behaviour column (0: numeric).",
                                                 derived="the data manifest")
    scene_columns: tuple[int, ...] = setting((), help="One-hot width of each scene column.", derived="the data manifest")
    ego_columns: tuple[int, ...] = setting((), help="One-hot width of each ego column.", derived="the data manifest")
    attributes_columns: tuple[int, ...] = setting((), help="One-hot width of each attribute.",
                                                  derived="the data manifest")
    appearance_columns: tuple[int, ...] = setting((), help="One-hot width of each appearance column.",
                                                  derived="the data manifest")
    hidden: int = setting(512, help="Encoder LSTM units.")
    latent: int = setting(64, help="VAE latent size.")
    layers: int = setting(2, help="Layers of each encoder LSTM.")
    attributes_hidden: int = setting(64, help="Units of the static attributes' encoder.")
    decoder_hidden: int = setting(512, help="Decoder LSTM units.")
    use_vae: bool = setting(True, help="LSTM-VAE encoders, or plain LSTMs (ablation).")
    use_behaviour: bool = setting(True, help="Read the per-frame behaviour context (annotated inputs).")
    use_scene: bool = setting(True, help="Read the per-frame scene context (annotated inputs).")
    use_attributes: bool = setting(True, help="Read the static pedestrian attributes (annotated inputs).")
    use_ego: bool = setting(True, help="Read the per-frame ego-vehicle state (beyond the paper).")
    use_appearance: bool = setting(False, help="Read JAAD's per-frame appearance flags: facing left/right/front/back, "
                                               "clothes, bags, phone (beyond the paper; mirror swaps left and right).")
    use_frames: bool = setting(False, help="The frame ConvLSTM is built.", derived="frames and what the shards hold")
    use_flow: bool = setting(False, help="The flow ResNet is built.", derived="flow and what the shards hold")
    use_crop: bool = setting(False, help="The crop encoder is built.", derived="crop and what the shards hold")
    use_flow_stats: bool = setting(False, help="The flow-statistics encoder is built.",
                                   derived="flow_stats and what the shards hold")
    conv_filters: int = setting(32, help="Filters of the frame ConvLSTM.")
    conv_kernel: int = setting(5, help="Kernel size of the frame ConvLSTM.")
    frame_feature: int = setting(256, help="Width of the frame encoder's feature.")
    frame_downsample: int = setting(1, help="Average-pool frames by this factor before the ConvLSTM (1: full 240x420).")
    flow_backbone: str = setting("resnet50", help="ResNet that encodes each flow frame (2 input channels, no "
                                                  "pretrained weights).", choices=FLOW_BACKBONES)
    flow_feature: int = setting(256, help="Width of the flow encoder's feature.")
    flow_temporal: str = setting("mean", help="How per-frame flow features are aggregated over time.",
                                 choices=FLOW_TEMPORALS)
    flow_downsample: int = setting(1, help="Average-pool flow by this factor before the ResNet.")
    flow_scale: float = setting(10.0, help="Flow is divided by this before the ResNet.", unit="px")
    crop_feature: int = setting(64, help="Width of the lean crop encoder's feature.")
    flow_stats_feature: int = setting(64, help="Width of the lean flow-statistics encoder's feature.")
    media_bf16: bool = setting(False, help="bf16 autocast for the frame and flow encoders only (CPUs with "
                                           "AVX512-BF16/AMX, GPUs).")
    channels_last: bool = setting(False, help="Channels-last convolutions in the frame and flow encoders.")
    trajectory_output: str = setting("velocity", help="The decoder predicts velocities, or a correction to constant "
                                                      "velocity (residual_cv).", choices=TRAJECTORY_OUTPUTS)
    dropout: float = setting(0.0, help="Dropout on the concatenated features before the decoders (training only), "
                                       "in [0, 1).")
    box_input: str = setting("image", help="The encoder sees boxes in image-normalised coordinates, or relative to the "
                                           "last observed box.", choices=BOX_INPUTS)
    decoder_feature: str = setting("start", help="The encoders' features set the decoders' initial state (the "
                                                 "paper's), or also join their input at every step.",
                                   choices=DECODER_FEATURES)
    crossing_reads_trajectory: bool = setting(False, help="The intention decoder also reads, at each step, the box and "
                                                          "velocity the trajectory decoder has just predicted (the "
                                                          "joint model).")
    crossing_head: str = setting("steps", help="steps: a crossing logit at every future step (the paper's); sample: "
                                               "one logit per window, the same at every step (PCPA's one label a "
                                               "sample).", choices=CROSSING_HEADS)
    trajectory_reads_crossing: bool = setting(False, help="The trajectory decoder also reads, at each step, the "
                                                          "crossing probability p the intention decoder gives that "
                                                          "step (as PIEPredict feeds intention into trajectory) and "
                                                          "adds p times a learnt crossing velocity; needs "
                                                          "crossing_head steps.")
    future_latent: int = setting(0, help="Latent size of a conditional VAE over the future path (0: none): the "
                                         "trajectory decoder reads a z drawn, in training, from a posterior that "
                                         "sees the true future (beta weighs its KL to the prior); the "
                                         "deterministic prediction decodes the prior's mean, sampled passes "
                                         "draw from the prior (best-of-K).")

    def __post_init__(self):
        if self.trajectory_output not in TRAJECTORY_OUTPUTS:
            raise ValueError(f"ModelConfig.trajectory_output: expected one of {TRAJECTORY_OUTPUTS}, "
                             f"got {self.trajectory_output!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_columns"):
                object.__setattr__(self, f.name, tuple(int(w) for w in v))  # lists from a checkpoint
        for name, choices in (("flow_backbone", FLOW_BACKBONES), ("flow_temporal", FLOW_TEMPORALS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"ModelConfig.{name}: expected one of {choices}, got {getattr(self, name)!r}")
        if self.box_input not in BOX_INPUTS:
            raise ValueError(f"ModelConfig.box_input: expected one of {BOX_INPUTS}, got {self.box_input!r}")
        if self.decoder_feature not in DECODER_FEATURES:
            raise ValueError(f"ModelConfig.decoder_feature: expected one of {DECODER_FEATURES}, "
                             f"got {self.decoder_feature!r}")
        if self.crossing_head not in CROSSING_HEADS:
            raise ValueError(f"ModelConfig.crossing_head: expected one of {CROSSING_HEADS}, got {self.crossing_head!r}")
        if self.trajectory_reads_crossing and self.crossing_head != "steps":
            raise ValueError("ModelConfig.trajectory_reads_crossing needs crossing_head 'steps' (a probability per "
                             f"step), got {self.crossing_head!r}")
        if self.future_latent < 0:
            raise ValueError(f"ModelConfig.future_latent must be >= 0 (0: none), got {self.future_latent}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"ModelConfig.dropout must be in [0, 1), got {self.dropout}")
        for name in ("hidden", "latent", "layers", "attributes_hidden", "decoder_hidden", "frame_downsample",
                     "flow_downsample", "crop_feature", "flow_stats_feature"):
            if getattr(self, name) < 1:
                raise ValueError(f"ModelConfig.{name} must be >= 1, got {getattr(self, name)}")

    @classmethod
    def for_manifest(cls, manifest, **overrides) -> "ModelConfig":
        """Column layouts of ``manifest`` (a :class:`data_manifest.Manifest`) plus ``overrides``."""
        cols = {
            f"{g}_columns": tuple(c.width if c.categorical else 0 for c in manifest.group(g)) for g in CONTEXT_GROUPS
        }
        return cls(**{**cols, **overrides})

    def width(self, group: str) -> int:
        """Input width of a context group after one-hot expansion (0 = absent)."""
        return sum(max(w, 1) for w in getattr(self, f"{group}_columns"))

    def active(self, group: str) -> bool:
        return getattr(self, f"use_{group}") and self.width(group) > 0

    @property
    def stochastic(self) -> bool:
        """Whether a sampled pass draws anything: VAE encoders or a future latent. Without either, every sampled
        pass would equal the deterministic one."""
        return self.use_vae or self.future_latent > 0

    @property
    def input_set(self) -> str:
        """The smallest of :data:`INPUT_SETS` holding every group this model reads: what it needs to run."""
        return "annotated" if any(self.active(g) for g in ANNOTATED_GROUPS) else "observable"

    @property
    def inputs_label(self) -> str:
        """:attr:`input_set` and every visual input the model reads: ``observable + crop + flow_stats``."""
        media = [m for m in ("frames", "flow", "crop", "flow_stats") if getattr(self, f"use_{m}")]
        return " + ".join([self.input_set, *media])

@dataclass(frozen=True)
class LossConfig:
    """``loss = lambda_traj * (beta * KL + traj + lambda_recon * recon) + lambda_int * BCE``.

    ``trajectory`` picks ``traj``: ``"rmse"`` (the paper's) is the root mean
    squared error of the image-normalised future boxes; ``"displacement"`` is
    the mean Euclidean distance between predicted and true box centres plus
    that between box sizes (w, h), in units of the image height: the ADE the
    protocols score, made independent of the image size.
    ``pos_weight`` multiplies the BCE of crossing targets (the class balance).
    ``onset_only`` leaves windows whose observation already contains crossing
    out of the BCE: the protocols drop those windows, so what the intention
    head is scored on is the onset of crossing, not its continuation.
    ``horizons_s`` (seconds, each shorter than the training horizon): ``traj``
    becomes the mean of the trajectory loss over the first steps up to each
    of these horizons and up to the whole one, the way the results table
    weighs ADE at 0.5, 1.0 and 1.5 s equally; () scores the whole horizon only.
    ``crossing_target`` ``"steps"`` is the paper's BCE of every future step's logit against that step's
    state; ``"window"`` is one BCE a window, of its highest step logit against "crossing anywhere in the
    horizon" (unknown when no step crosses and some are unknown): the score and target that the per-window
    crossing metrics use (docs/PROTOCOLS.md), so the head is trained on what it is judged by.
    """

    lambda_traj: float = setting(1.0, help="Weight of beta * KL + trajectory loss + lambda_recon * recon.")
    lambda_int: float = setting(1.0, help="Weight of the intention BCE.")
    beta: float = setting(1.0, help="Weight of the KL terms: the VAE encoders' and the future latent's.")
    lambda_recon: float = setting(1.0, help="Weight of the VAE reconstruction NLL.")
    trajectory: str = setting("rmse", help="Trajectory loss: RMSE of image-normalised boxes (the paper's), or mean "
                                           "centre + size displacement in image heights (what ADE scores).",
                              choices=TRAJECTORY_LOSSES)
    pos_weight: float = setting(1.0, help="BCE weight of crossing targets, > 0 (e.g. negatives / positives of the "
                                          "training steps).")
    onset_only: bool = setting(False, help="Leave windows already crossing during observation out of the intention "
                                           "BCE (the protocols score crossing onset only).")
    horizons_s: tuple[float, ...] = setting((), help="Each < horizon_s: the trajectory loss becomes the mean of its "
                                                     "values up to each of these and up to horizon_s (comma-separated: "
                                                     "0.5,1.0).", unit="s")
    crossing_target: str = setting("steps", help="steps: the BCE of every future step against its state (the "
                                                 "paper's); window: one BCE a window, of its highest step logit "
                                                 "against crossing anywhere in the horizon.",
                                   choices=CROSSING_TARGETS)

    def __post_init__(self):
        object.__setattr__(self, "horizons_s", tuple(float(h) for h in self.horizons_s))  # lists from JSON
        if any(not h > 0 for h in self.horizons_s):
            raise ValueError(f"LossConfig.horizons_s must all be > 0 s, got {self.horizons_s}")
        if self.trajectory not in TRAJECTORY_LOSSES:
            raise ValueError(f"LossConfig.trajectory: expected one of {TRAJECTORY_LOSSES}, got {self.trajectory!r}")
        if not self.pos_weight > 0:
            raise ValueError(f"LossConfig.pos_weight must be > 0, got {self.pos_weight}")
        if self.crossing_target not in CROSSING_TARGETS:
            raise ValueError(f"LossConfig.crossing_target: expected one of {CROSSING_TARGETS}, got {self.crossing_target!r}")


BEST_BY = ("val_loss", "val_traj", "val_bce", "val_ade", "val_fde")

# ``ptinet train --preset``: named sets of field values that stand in for the fields not given. paper: the
# classes' defaults. lean: the CPU set-up validation chose on JAAD for each protocol's windows (the figures
# behind each value are not restated here, so that they cannot drift). realtime: lean, narrower, for online
# prediction of many pedestrians on one CPU thread.
PRESETS = ("lean", "realtime", "paper")
_LEAN = {"hidden": 128, "decoder_hidden": 128, "batch_size": 32, "lr": 1e-3, "epochs": 10, "use_vae": False,
         "trajectory_output": "residual_cv", "trajectory": "displacement", "mirror": True, "lambda_traj": 10.0,
         "best_by": "val_ade", "frames": False, "flow": False}
_LEAN_FOR_PROTOCOL = {
    "ptinet": {"train_stride": 2, "drop_crossing_in_obs": False, "onset_only": True, "pos_weight": 4.0},
    "pie": {"epochs": 20, "decoder_feature": "every_step"},
    "pcpa": {"epochs": 20, "best_by": "val_bce", "decoder_feature": "every_step", "lambda_traj": 1.0},
}
_REALTIME = {"hidden": 64, "decoder_hidden": 64, "layers": 1}


def preset_values(preset: str, protocol: str) -> dict:
    """The field values (names as :class:`TrainConfig`, :class:`LossConfig` and :class:`ModelConfig` fields)
    that ``preset`` gives a run on ``protocol``'s windows; ``paper`` gives none (the classes' defaults)."""
    if preset not in PRESETS:
        raise ValueError(f"preset: expected one of {PRESETS}, got {preset!r}")
    if protocol not in TRAINABLE:
        raise ValueError(f"protocol: expected one of {tuple(TRAINABLE)}, got {protocol!r}")
    if preset == "paper":
        return {}
    lean = {**_LEAN, **_LEAN_FOR_PROTOCOL.get(protocol, {})}
    return {**lean, **_REALTIME} if preset == "realtime" else lean

# Fields that may differ between a run and its --resume (where and how fast, not what is learnt).
RESUMABLE_CHANGES = frozenset({"epochs", "device", "threads", "workers", "resume", "progress"})


@dataclass(frozen=True)
class TrainConfig:
    """What ``ptinet train`` does.

    ``frames`` / ``flow`` / ``crop`` / ``flow_stats`` (the last two written by
    ``ptinet-prep visual``): None = use them when every shard has them, True =
    required (a shard without them is an error naming it), False = never.
    ``max_batches`` > 0 cuts each epoch short (smoke runs and benchmarks).
    ``best_by`` is the validation metric (lower is better) that picks ``best.pt``.
    ``protocol`` (:data:`model.windows.protocols.PROTOCOLS`) is the benchmark the run
    trains for: its windows cut the validation set (at the training horizon),
    and ``obs_len`` 0, ``train_stride`` 0, ``drop_crossing_in_obs`` None and
    ``train_all_pedestrians`` None take its values (``ptinet``: 16, 16, True,
    False; ``pie``: 15, 7, False, True). ``horizon_s`` 0 is the protocol's
    horizon (``ptinet`` and ``pie`` 1.5 s, ``pcpa`` 2 s). Under ``pcpa`` the
    windows are the benchmark's own samples (:mod:`model.windows.pcpa`: ``obs_len``
    frames, 16 by default, ending 30-60 frames before the event, each labelled
    with its pedestrian's ``crossing`` attribute at every step), training and
    validation alike;
    ``drop_crossing_in_obs`` does not apply,
    ``train_all_pedestrians`` picks the subset (True: JAAD_all, False:
    JAAD_beh) and ``train_stride`` is the frames between training samples (0:
    the benchmark's step, 3 on JAAD at 16 frames; stored as 0).
    ``train_max_time_to_event`` (pcpa only; 0: the benchmark's 60)
    is how many frames before the event the earliest training sample's
    observation may end: above 60 it also trains on earlier samples of the
    same tracks. Validation keeps the benchmark's samples either way.
    ``val_stride`` 0 means the protocol's stride.
    ``class_weights`` (None: the protocol's, on under ``pcpa`` only) sets
    ``loss.pos_weight`` to the training windows' negatives / positives before
    the first step, as the benchmark's code weighs its classes; the stored
    config then holds the weight used.
    ``train_min_horizon_s`` > 0 (multi-horizon training) also trains on windows
    whose future has only that many seconds left, scored on the steps they have;
    0 means ``horizon_s``. Validation windows always have the whole horizon.
    ``inputs`` names the input set (:data:`INPUT_SETS`): ``observable``
    turns every annotated group off whatever ``model.use_*`` say;
    ``annotated`` leaves them to ``model.use_*``.
    ``train_all_pedestrians`` also trains on the shards' bystanders (JAAD
    ``ped``, written by ``ptinet-prep extract --all-pedestrians``): their
    trajectories, with unknown context and no crossing labels. Validation
    windows are always the pedestrians the protocol scores.
    ``init_from`` (a checkpoint) starts a fresh run from that run's weights and
    normalisation statistics instead of a random draw (fine-tuning, e.g. a
    JAAD_beh model from a JAAD_all one); its model configuration must equal
    this run's. The optimiser and the learning-rate schedule start anew.
    ``freeze_encoders`` (with ``init_from`` only) keeps that run's input
    encoders (:meth:`model.network.ptinet.PTINet.encoders`) as they are and trains
    the decoders and heads alone, on the features the other run learnt.
    """

    shards: str = setting(help="Folder of shards (`ptinet-prep extract`).", derived="the SHARDS argument")
    out: str = setting(help="Run folder: config.json, last.pt, best.pt, metrics.jsonl.")
    scheme: str = setting("default", help="Split scheme of the data manifest (data_manifest/<dataset>.json).")
    train_split: str = setting("train", help="Split to train on.", choices=("train", "val", "test"))
    val_split: str = setting("val", help="Split for the validation loss, best.pt and the calibration.",
                             choices=("train", "val", "test"))
    protocol: str = setting("ptinet", help="The benchmark to train for (docs/PROTOCOLS.md): its windows cut the "
                                           "validation set, and horizon_s, obs_len, train_stride, "
                                           "drop_crossing_in_obs, train_all_pedestrians and class_weights default "
                                           "to its values; pcpa trains on the benchmark's own samples.",
                            choices=TRAIN_PROTOCOLS)
    obs_len: int = setting(0, help="Observed frames per window; 0: the protocol's.", unit="frames")
    horizon_s: float = setting(0.0, help="Prediction horizon, turned into frames by the dataset's fps; 0: the "
                                         "protocol's.", unit="s")
    train_stride: int = setting(0, help="Frames between training window starts; 0: the protocol's (pcpa: the "
                                        "benchmark's step between samples).", unit="frames")
    train_min_horizon_s: float = setting(0.0, help="Multi-horizon training: also train on windows with only this much "
                                                   "future left, scored on the steps they have; 0: horizon_s.",
                                         unit="s")
    train_max_time_to_event: int = setting(0, help="pcpa only: the earliest training sample's observation ends up to "
                                                   "this many frames before the event (above 60 it also trains on "
                                                   "earlier samples); 0: the benchmark's 60.", unit="frames")
    val_stride: int = setting(0, help="Frames between validation window starts; 0: the protocol's.", unit="frames")
    best_by: str = setting("val_loss", help="Validation metric (lower is better) that picks best.pt.", choices=BEST_BY)
    drop_crossing_in_obs: bool | None = setting(None, help="Drop training windows whose observation already contains "
                                                           "crossing; unset: the protocol's.")
    inputs: str = setting("annotated", help="Input set. observable: boxes, the ego vehicle's motion, visual inputs "
                                            "(what a car has online); annotated: also the annotated behaviour, "
                                            "scene, attributes and appearance groups (use_* select them). Labels "
                                            "are in neither.", choices=tuple(INPUT_SETS))
    train_all_pedestrians: bool | None = setting(None, help="Also train on bystanders (`ptinet-prep extract "
                                                            "--all-pedestrians`): their trajectories, unknown context, "
                                                            "no crossing labels; unset: as the protocol scores.")
    class_weights: bool | None = setting(None, help="Weigh crossing targets by the training windows' negatives / "
                                                    "positives (replaces pos_weight); unset: the protocol's (pcpa "
                                                    "only).")
    mirror: bool = setting(False, help="Mirror half of the training windows left to right (each batch drawn anew).")
    epochs: int = setting(200, help="Passes over the training windows.")
    batch_size: int = setting(4, help="Training windows per optimiser step.")
    lr: float = setting(1e-4, help="Adam learning rate, decayed lr * (1 - epoch / epochs) ^ lr_power.")
    eps: float = setting(1e-9, help="Adam epsilon.")
    weight_decay: float = setting(1e-4, help="Adam's L2 weight decay.")
    lr_power: float = setting(0.9, help="Power of the polynomial decay.")
    seed: int = setting(0, help="Same seed, same parameters.")
    device: str = setting("auto", help="Where the network runs: auto (CUDA when present), cpu, cuda or cuda:N.")
    threads: int = setting(0, help="Torch CPU threads; 0: one thread everywhere (README, Threads, says why).")
    workers: int = setting(0, help="DataLoader worker processes.")
    frames: bool | None = setting(None, help="Read the shards' full frames with the paper's ConvLSTM; unset: when "
                                             "every shard has them.")
    flow: bool | None = setting(None, help="Read the shards' full flow with the paper's ResNet; unset: when every "
                                           "shard has it.")
    crop: bool | None = setting(None, help="Read `ptinet-prep visual`'s pedestrian crops with the lean crop encoder; "
                                           "unset: when every shard has them.")
    flow_stats: bool | None = setting(None, help="Read `ptinet-prep visual`'s pooled flow statistics with the lean "
                                                 "encoder; unset: when every shard has them.")
    max_batches: int = setting(0, help="Stop each epoch after this many batches (smoke runs); 0: all.")
    init_from: str | None = setting(None, help="Start from this checkpoint's weights and normalisation instead of a "
                                               "random draw (fine-tuning); its model configuration must be this "
                                               "run's. The optimiser and schedule start anew.")
    freeze_encoders: bool = setting(False, help="With init_from: keep its input encoders as they are and train the "
                                                "decoders and heads alone.")
    resume: bool = setting(False, help="Continue the run in --out from its last.pt (same configuration).")
    progress: bool = setting(True, help="Progress bars and plans as the work goes (--no-progress: the results alone).")
    loss: LossConfig = setting(help="The loss.", factory=LossConfig, derived="its own fields")
    model: ModelConfig = setting(help="The network.", factory=ModelConfig, derived="its own fields")

    def __post_init__(self):
        if self.protocol not in TRAINABLE:
            raise ValueError(f"TrainConfig.protocol: expected one of {tuple(TRAINABLE)}, got {self.protocol!r} "
                             "(train on ptinet windows and score with `ptinet evaluate --protocol pcpa`)")
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("obs_len", "train_stride"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0 (0: the protocol's), got {getattr(self, name)}")
        for name in ("val_stride", "threads", "workers", "max_batches"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.inputs not in INPUT_SETS:
            raise ValueError(f"TrainConfig.inputs: expected one of {tuple(INPUT_SETS)}, got {self.inputs!r}")
        if self.best_by not in BEST_BY:
            raise ValueError(f"TrainConfig.best_by: expected one of {BEST_BY}, got {self.best_by!r}")
        if self.freeze_encoders and not self.init_from:
            raise ValueError("TrainConfig.freeze_encoders needs init_from: frozen encoders would keep their random draw")
        if not self.lr > 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if self.horizon_s < 0:
            raise ValueError(f"TrainConfig.horizon_s must be 0 (the protocol's) or > 0, got {self.horizon_s}")
        if self.train_min_horizon_s < 0 or (self.horizon_s and self.train_min_horizon_s > self.horizon_s):
            raise ValueError(f"TrainConfig.train_min_horizon_s must be in [0, horizon_s={self.horizon_s}], "
                             f"got {self.train_min_horizon_s}")
        if self.horizon_s and any(h >= self.horizon_s for h in self.loss.horizons_s):
            raise ValueError(f"TrainConfig.loss.horizons_s must be shorter than horizon_s={self.horizon_s}, "
                             f"got {self.loss.horizons_s}")

    def lr_at(self, epoch: int) -> float:
        """Polynomial decay: ``lr * (1 - epoch / epochs) ** lr_power``."""
        return self.lr * max(0.0, 1.0 - epoch / self.epochs) ** self.lr_power

    def to_dict(self) -> dict:
        """Plain dicts, lists, str, float, int, bool and None (safe for ``torch.load(weights_only=True)``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"TrainConfig: unknown fields {unknown}")
        d = dict(d)
        d["loss"] = LossConfig(**d.get("loss", {}))
        d["model"] = ModelConfig(**d.get("model", {}))
        return resolve(cls(**d))

    def differences(self, other: "TrainConfig") -> list[str]:
        """Fields (other than :data:`RESUMABLE_CHANGES`) whose values differ, as ``name: a != b``."""
        a, b = self.to_dict(), other.to_dict()
        out = []
        for k in a:
            if k in RESUMABLE_CHANGES:
                continue
            if isinstance(a[k], dict):
                out += [f"{k}.{j}: {a[k][j]!r} != {b[k].get(j)!r}" for j in a[k] if a[k][j] != b[k].get(j)]
            elif a[k] != b[k]:
                out.append(f"{k}: {a[k]!r} != {b[k]!r}")
        return out

    def with_model(self, **changes) -> "TrainConfig":
        return replace(self, model=replace(self.model, **changes))


def resolve(config: TrainConfig) -> TrainConfig:
    """``config`` with the fields it leaves to its protocol (0 / None) set as the protocol says
    (:meth:`model.windows.protocols.Protocol.resolve`): what a run trains and stores. A ValueError for a setting the
    protocol does not take."""
    return get_protocol(config.protocol).resolve(config)


def config_from_fields(values: dict) -> TrainConfig:
    """A :class:`TrainConfig` from flat field values, each named as a :class:`TrainConfig`,
    :class:`LossConfig` or :class:`ModelConfig` field (as ``ptinet train``'s options are)."""
    known = {f.name for cls in (TrainConfig, LossConfig, ModelConfig) for f in fields(cls)} - {"loss", "model"}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"config_from_fields: no config field {unknown}")
    train, loss, model = ({k: v for k, v in values.items() if k in {f.name for f in fields(cls)}}
                          for cls in (TrainConfig, LossConfig, ModelConfig))
    return resolve(TrainConfig(**train, loss=LossConfig(**loss), model=ModelConfig(**model)))


def preset_config(preset: str, *, protocol: str = "ptinet", **values) -> TrainConfig:
    """The run ``ptinet train --preset PRESET --protocol PROTOCOL`` trains, with ``values`` (flat field
    values, as :func:`config_from_fields`) in place of the preset's."""
    return config_from_fields({**preset_values(preset, protocol), "protocol": protocol, **values})



FIELD_CLASSES = (TrainConfig, LossConfig, ModelConfig)


def config_fields() -> dict:
    """Every field of :data:`FIELD_CLASSES` by its flat name (``hidden``, ``beta``, ``epochs``), in class order."""
    return {f.name: f for cls in FIELD_CLASSES for f in fields(cls) if f.name not in ("loss", "model")}


def field_default(name: str):
    f = config_fields()[name]
    if f.default is MISSING:
        return None if f.default_factory is MISSING else f.default_factory()
    return f.default


def closest_fields(name: str, n: int = 3) -> list[str]:
    import difflib

    names = [k for k, f in config_fields().items() if not f.metadata["derived"]]
    return difflib.get_close_matches(name, names, n=n, cutoff=0.5) or sorted(
        k for k in names if name.split("_")[0] in k)[:n]


def settable(name: str) -> None:
    """A ValueError unless ``name`` is a field a person sets: naming the closest fields, or where it comes from."""
    known = config_fields()
    if name not in known:
        close = closest_fields(name)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise ValueError(f"no config field {name!r}{hint} (`ptinet fields` lists them)")
    if known[name].metadata["derived"]:
        raise ValueError(f"{name} is not set by hand: it comes from {known[name].metadata['derived']}")


_TRUE, _FALSE, _UNSET = ("true", "yes", "on", "1"), ("false", "no", "off", "0"), ("none", "null", "auto", "")


def parse_value(name: str, value):
    """``value`` (a command-line string, or a JSON/TOML value) as field ``name``'s type; a ValueError that
    names the field, its type and the value otherwise. Choices are checked here, ranges by the classes."""
    settable(name)
    f = config_fields()[name]
    kind, choices = str(f.type), f.metadata["choices"]
    text = value.strip() if isinstance(value, str) else None
    try:
        if kind.startswith("tuple"):
            items = ([x for x in text.split(",") if x.strip()] if text is not None else list(value))
            item = float if "float" in kind else int
            return tuple(item(x) for x in items)
        if value is None or (text is not None and text.lower() in _UNSET and "None" in kind):
            if "None" not in kind:
                raise ValueError
            return None
        if kind.startswith("bool"):
            if isinstance(value, bool):
                return value
            if text is not None and text.lower() in _TRUE + _FALSE:
                return text.lower() in _TRUE
            raise ValueError
        if kind.startswith("int"):
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(text if text is not None else value)
        if kind.startswith("float"):
            if isinstance(value, bool):
                raise ValueError
            return float(text if text is not None else value)
        got = text if text is not None else value
        if not isinstance(got, str):
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {kind.replace(' | None', ' or none')}, got {value!r}") from None
    if choices and got not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(choices)}, got {got!r}")
    return got


def ignored_fields(config: TrainConfig) -> dict[str, str]:
    """The fields whose value ``config``'s run never reads, each with the reason: setting one is a mistake
    (a try that changes nothing), so the command line refuses it."""
    m, why = config.model, {}
    if not m.use_vae:
        why.update(dict.fromkeys(("latent", "lambda_recon"), "use_vae is off: no VAE"))
        if not m.stochastic:
            why["beta"] = "use_vae is off and future_latent is 0: no KL term"
    if config.frames is False:
        why.update(dict.fromkeys(("frame_downsample", "frame_feature", "conv_filters", "conv_kernel"), "frames is off"))
    if config.flow is False:
        why.update(dict.fromkeys(("flow_backbone", "flow_temporal", "flow_downsample", "flow_feature", "flow_scale"),
                                 "flow is off"))
    if config.frames is False and config.flow is False:
        why.update(dict.fromkeys(("media_bf16", "channels_last"), "frames and flow are off"))
    if config.crop is False:
        why["crop_feature"] = "crop is off"
    if config.flow_stats is False:
        why["flow_stats_feature"] = "flow_stats is off"
    if config.inputs == "observable":
        why.update({f"use_{g}": "inputs observable reads no annotated group" for g in ANNOTATED_GROUPS})
    why.update(get_protocol(config.protocol).ignored_train_fields())
    if config.class_weights:
        why["pos_weight"] = "class_weights sets it from the training windows"
    if not config.init_from:
        why["freeze_encoders"] = "it needs init_from"
    return why


def fields_from_file(path) -> dict:
    """The flat field values a ``--config`` file gives: TOML (``.toml``) or JSON, flat (``hidden = 64``) or
    nested as a run's ``config.json`` (``{"config": {..., "loss": {...}, "model": {...}}}``). Where the run
    reads and writes (``shards``, ``out``), ``resume`` and the fields a run derives (column layouts, built
    encoders) are left to the command line and the run; any other unknown key is a ValueError naming it,
    as is a file :func:`pipeline.userinput.read_config_file` refuses."""
    from pipeline.userinput import read_config_file

    data = read_config_file(path)
    data = data.get("config", data)
    groups = [data] + [data.get(group, {}) for group in ("loss", "model")]
    if not all(isinstance(g, dict) for g in groups):
        raise ValueError(f"{path}: expected tables of fields (config, loss, model), got another value")
    flat = {k: v for k, v in data.items() if k not in ("loss", "model")}
    for group in groups[1:]:
        flat.update(group)
    known, values = config_fields(), {}
    for name, value in flat.items():
        if name in ("shards", "out", "resume") or (name in known and known[name].metadata["derived"]):
            continue
        try:
            values[name] = parse_value(name, value)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    return values
