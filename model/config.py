"""Configuration of the model, its loss and the trainer: frozen dataclasses, stored in every checkpoint as plain data.

This module imports no torch, so that the command line (``cli.py``) takes its
defaults and choice lists from here without loading the network; every
``ptinet train`` option is one field of these classes (``tests/test_cli.py``
checks that names and defaults do not drift).

The classes' defaults are the paper's (Adam, lr 1e-4, eps 1e-9, weight decay
1e-4, polynomial decay with power 0.9, 200 epochs, batch size 4, 512 hidden
units, LSTM-VAEs) and the ``ptinet`` protocol's windows (16 observed frames,
longest horizon 1.5 s, stride 16, windows whose observation contains crossing
dropped): ``ptinet train --preset paper``. ``ptinet train``'s own default is
the ``lean`` preset (:func:`preset_values`), the set-up measured best so far.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

from .pcpa import TIME_TO_EVENT as PCPA_TIME_TO_EVENT
from .protocols import get_protocol

TRAIN_PROTOCOLS = ("ptinet", "pie", "pcpa")  # whose windows a run can train on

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
    ``"sample"`` is one logit per window (:class:`model.network.SampleCrossingHead`, from F and, with
    ``crossing_reads_trajectory``, the trajectory decoder's last state), the same at every step: a
    benchmark with one label per sample (PCPA) then scores that logit, not the highest of 60.
    """

    behaviour_columns: tuple[int, ...] = ()
    scene_columns: tuple[int, ...] = ()
    ego_columns: tuple[int, ...] = ()
    attributes_columns: tuple[int, ...] = ()
    appearance_columns: tuple[int, ...] = ()
    hidden: int = 512
    latent: int = 64
    layers: int = 2
    attributes_hidden: int = 64
    decoder_hidden: int = 512
    use_vae: bool = True
    use_behaviour: bool = True
    use_scene: bool = True
    use_attributes: bool = True
    use_ego: bool = True
    use_appearance: bool = False
    use_frames: bool = False
    use_flow: bool = False
    use_crop: bool = False
    use_flow_stats: bool = False
    conv_filters: int = 32
    conv_kernel: int = 5
    frame_feature: int = 256
    frame_downsample: int = 1
    flow_backbone: str = "resnet50"
    flow_feature: int = 256
    flow_temporal: str = "mean"
    flow_downsample: int = 1
    flow_scale: float = 10.0
    crop_feature: int = 64
    flow_stats_feature: int = 64
    media_bf16: bool = False
    channels_last: bool = False
    trajectory_output: str = "velocity"
    dropout: float = 0.0
    box_input: str = "image"
    decoder_feature: str = "start"
    # The joint claim made explicit: the intention decoder also reads, at each step, the box and velocity the
    # trajectory decoder has just predicted (where the pedestrian is going says whether they cross)
    crossing_reads_trajectory: bool = False
    crossing_head: str = "steps"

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

    lambda_traj: float = 1.0
    lambda_int: float = 1.0
    beta: float = 1.0
    lambda_recon: float = 1.0
    trajectory: str = "rmse"
    pos_weight: float = 1.0
    onset_only: bool = False
    horizons_s: tuple[float, ...] = ()
    crossing_target: str = "steps"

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

# ``ptinet train --preset``: named sets of field values that stand in for the options not given.
# paper: the classes' defaults (the paper's sizes: about 10 h a JAAD run on a 2-core CPU, 44-120 days with
# frames and flow). lean: what validation chose on JAAD for each protocol's windows, as experiments/jaad/run.sh
# trains it (MAIN, PIE_RUN with PIE_TRIED_20, PCPA_RUN with PCPA_ALL_TRIED_20; experiments/jaad/ablation.md and
# tries.md give the path there, one change at a time):
# 128 units, no VAE, a correction to constant velocity, the displacement loss, mirrored windows, 10 epochs
# (a JAAD run in 9-17 min on one core; pie and pcpa: 20, 30-40 min). It reads no full frames or flow (the paper's ConvLSTM and ResNet-50:
# about a minute a window on a CPU, issue 16) but the lean crop and flow-statistics encoders wherever
# `ptinet-prep visual` wrote their inputs (crop and flow_stats stay None: on when every shard has them).
PRESETS = ("lean", "realtime", "paper")
_LEAN = {"hidden": 128, "decoder_hidden": 128, "batch_size": 32, "lr": 1e-3, "epochs": 10, "use_vae": False,
         "trajectory_output": "residual_cv", "trajectory": "displacement", "mirror": True, "lambda_traj": 10.0,
         "best_by": "val_ade", "frames": False, "flow": False}
_LEAN_FOR_PROTOCOL = {
    # 4x the windows (stride 2), windows already crossing kept for the trajectory but left out of the
    # BCE, crossing weighted 4 (ablation.md's p3, p5 and the chosen `default` run)
    "ptinet": {"train_stride": 2, "drop_crossing_in_obs": False, "onset_only": True, "pos_weight": 4.0},
    # F joins every decoder step (45 of them) and 20 epochs over the protocol's 16923 windows: val MSE@45
    # 1273 -> 1137 -> 911 and 1256 -> 1088 -> 940 at two seeds for 3 -> 10 -> 20 epochs (experiments/jaad/tries.md;
    # benchmarks.md's pie-e20es); about 40 min a run on one core
    "pie": {"epochs": 20, "decoder_feature": "every_step"},
    # scored by crossing alone: the trajectory weighs as the paper's; F joins every decoder step, else the
    # 60-step intention decoder forgets it (run.sh, PCPA_RUN); class weights are the protocol's; 20 epochs
    # rather than PCPA_RUN's 3 (val F1 on JAAD_all 0.61 -> 0.68 -> 0.74 and 0.61 -> 0.65 -> 0.67 at two seeds
    # for 3 -> 10 -> 20 epochs: pcpa-all-e10, pcpa-all-e20); about 30 min a JAAD_all run on one core
    "pcpa": {"epochs": 20, "best_by": "val_bce", "decoder_feature": "every_step", "lambda_traj": 1.0},
}


# realtime: lean, narrower and with one layer per encoder LSTM, for online prediction of many pedestrians
# on one CPU thread (issue 29: 100 tracks within one 30 fps frame). Of the sizes tried on val
# (experiments/jaad/tries_ptinet.md, annotated, two seeds; lean: ADE at 1.5 s 32.80 px, AUC 0.886), 64 units and
# one layer was the most accurate whose 100-track update fits a frame (ADE 32.63, AUC 0.836; p99 26 ms eager,
# 26 ms TorchScript on one AMD EPYC thread); 32 units and one layer: 32.95, 0.829, 19 ms; 64 units and two
# layers: 32.81, 0.857, 33 ms; lean: 59 ms (bench/bench_online.py). None kept the AUC within 0.02 of lean's.
_REALTIME = {"hidden": 64, "decoder_hidden": 64, "layers": 1}


def preset_values(preset: str, protocol: str) -> dict:
    """The field values (names as :class:`TrainConfig`, :class:`LossConfig` and :class:`ModelConfig` fields)
    that ``preset`` gives a run on ``protocol``'s windows; ``paper`` gives none (the classes' defaults)."""
    if preset not in PRESETS:
        raise ValueError(f"preset: expected one of {PRESETS}, got {preset!r}")
    if protocol not in TRAIN_PROTOCOLS:
        raise ValueError(f"protocol: expected one of {TRAIN_PROTOCOLS}, got {protocol!r}")
    if preset == "paper":
        return {}
    lean = {**_LEAN, **_LEAN_FOR_PROTOCOL[protocol]}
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
    ``protocol`` (:data:`model.protocols.PROTOCOLS`) is the benchmark the run
    trains for: its windows cut the validation set (at the training horizon),
    and ``obs_len`` 0, ``train_stride`` 0, ``drop_crossing_in_obs`` None and
    ``train_all_pedestrians`` None take its values (``ptinet``: 16, 16, True,
    False; ``pie``: 15, 7, False, True). ``horizon_s`` 0 is the protocol's
    horizon (``ptinet`` and ``pie`` 1.5 s, ``pcpa`` 2 s). Under ``pcpa`` the
    windows are the benchmark's own samples (:mod:`model.pcpa`: ``obs_len``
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
    encoders (:meth:`model.network.PTINet.encoders`) as they are and trains
    the decoders and heads alone, on the features the other run learnt.
    """

    shards: str
    out: str
    scheme: str = "default"
    train_split: str = "train"
    val_split: str = "val"
    protocol: str = "ptinet"
    obs_len: int = 0
    horizon_s: float = 0.0
    train_stride: int = 0
    train_min_horizon_s: float = 0.0
    train_max_time_to_event: int = 0
    val_stride: int = 0
    best_by: str = "val_loss"
    drop_crossing_in_obs: bool | None = None
    inputs: str = "annotated"
    train_all_pedestrians: bool | None = None
    class_weights: bool | None = None
    mirror: bool = False
    epochs: int = 200
    batch_size: int = 4
    lr: float = 1e-4
    eps: float = 1e-9
    weight_decay: float = 1e-4
    lr_power: float = 0.9
    seed: int = 0
    device: str = "auto"
    threads: int = 0
    workers: int = 0
    frames: bool | None = None
    flow: bool | None = None
    crop: bool | None = None
    flow_stats: bool | None = None
    max_batches: int = 0
    init_from: str | None = None
    freeze_encoders: bool = False
    resume: bool = False
    progress: bool = True
    loss: LossConfig = field(default_factory=LossConfig)
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self):
        if self.protocol not in TRAIN_PROTOCOLS:
            raise ValueError(f"TrainConfig.protocol: expected one of {TRAIN_PROTOCOLS}, got {self.protocol!r} "
                             "(train on ptinet windows and score with `ptinet evaluate --protocol pcpa`)")
        self._take_the_protocols_windows()
        for name in ("obs_len", "train_stride", "epochs", "batch_size"):
            least = 0 if name == "train_stride" and self.protocol == "pcpa" else 1  # pcpa: 0 is the benchmark's step
            if getattr(self, name) < least:
                raise ValueError(f"TrainConfig.{name} must be >= {least}, got {getattr(self, name)}")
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
        if self.horizon_s <= 0:
            raise ValueError(f"TrainConfig.horizon_s must be > 0, got {self.horizon_s}")
        if not 0 <= self.train_min_horizon_s <= self.horizon_s:
            raise ValueError(f"TrainConfig.train_min_horizon_s must be in [0, horizon_s={self.horizon_s}], "
                             f"got {self.train_min_horizon_s}")
        if any(h >= self.horizon_s for h in self.loss.horizons_s):
            raise ValueError(f"TrainConfig.loss.horizons_s must be shorter than horizon_s={self.horizon_s}, "
                             f"got {self.loss.horizons_s}")

    def _take_the_protocols_windows(self) -> None:
        """Fill the window fields left to the protocol (0 / None) with its values: the stored config is explicit."""
        p = get_protocol(self.protocol)
        for name, value in (("obs_len", p.obs_len), ("train_stride", p.stride), ("horizon_s", p.horizon_s)):
            if getattr(self, name) == 0:
                object.__setattr__(self, name, value)
        if self.class_weights is None:
            object.__setattr__(self, "class_weights", p.name == "pcpa")
        if p.name != "pcpa" and self.train_max_time_to_event:
            raise ValueError(f"TrainConfig.train_max_time_to_event applies to protocol pcpa's samples only, got "
                             f"{self.train_max_time_to_event} under {p.name!r}")
        if p.name == "pcpa":
            if self.train_max_time_to_event == 0:
                object.__setattr__(self, "train_max_time_to_event", PCPA_TIME_TO_EVENT[1])
            if self.train_max_time_to_event < PCPA_TIME_TO_EVENT[0]:
                raise ValueError(f"TrainConfig.train_max_time_to_event must be >= {PCPA_TIME_TO_EVENT[0]} (the "
                                 f"benchmark's samples end at least that many frames before the event), "
                                 f"got {self.train_max_time_to_event}")
            fixed = {"horizon_s": p.horizon_s, "train_min_horizon_s": 0.0}
            wrong = [f"{k} {getattr(self, k)!r} (its samples have {v!r})" for k, v in fixed.items() if getattr(self, k) != v]
            if wrong:
                raise ValueError("TrainConfig: protocol pcpa trains on the benchmark's own samples (model/pcpa.py); "
                                 "leave these unset: " + ", ".join(wrong))
        for name, value in (("drop_crossing_in_obs", p.drop_crossing_in_obs),
                            ("train_all_pedestrians", not p.behavioural_only)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)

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
        return cls(**d)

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


def config_from_fields(values: dict) -> TrainConfig:
    """A :class:`TrainConfig` from flat field values, each named as a :class:`TrainConfig`,
    :class:`LossConfig` or :class:`ModelConfig` field (as ``ptinet train``'s options are)."""
    known = {f.name for cls in (TrainConfig, LossConfig, ModelConfig) for f in fields(cls)} - {"loss", "model"}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"config_from_fields: no config field {unknown}")
    train, loss, model = ({k: v for k, v in values.items() if k in {f.name for f in fields(cls)}}
                          for cls in (TrainConfig, LossConfig, ModelConfig))
    return TrainConfig(**train, loss=LossConfig(**loss), model=ModelConfig(**model))


def preset_config(preset: str, *, protocol: str = "ptinet", **values) -> TrainConfig:
    """The run ``ptinet train --preset PRESET --protocol PROTOCOL`` trains, with ``values`` (flat field
    values, as :func:`config_from_fields`) in place of the preset's."""
    return config_from_fields({**preset_values(preset, protocol), "protocol": protocol, **values})

