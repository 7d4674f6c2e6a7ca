"""Evaluation protocols, named and defined exactly as in ``docs/PROTOCOLS.md``.

A protocol fixes which pedestrians and windows are scored and which metrics
are reported. Each horizon of a protocol is its own window set (longer
horizons have fewer windows); :func:`window_sets` turns a protocol and a
dataset's frame rate into the :class:`~model.windows.cut.WindowSpec` of each set.

Each protocol also cuts its own windows: for training and validation
(:meth:`Protocol.training_windows`, :meth:`Protocol.validation_windows`), for
scoring (:meth:`Protocol.cut`) and for ``ptinet predict``
(:meth:`Protocol.predict_spec`), and resolves the run settings it leaves open
(:meth:`Protocol.train_defaults`). Grid protocols (:class:`Protocol`) start
windows every ``stride`` frames; sample protocols (:class:`SampleProtocol`)
cut the PCPA benchmark's samples before each pedestrian's event. Callers use
these methods and never ask which protocol they hold; a new protocol is its
definition plus :func:`register`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from . import pcpa
from .cut import WindowSpec, Windows, cut_windows, horizon_frames

DEFAULT_SPLIT_SCHEME = "default"


@dataclass(frozen=True)
class WindowSet:
    """One scored set of windows: its label (``"0.5s"``, ``"45f"``), spec and metrics.

    ``threshold_on`` is the level (``"per_step"`` or ``"per_window"``) whose F1 on val a method's crossing
    threshold maximises: the level the protocol's headline F1 is. The PTINet paper scores every future
    step; the PCPA benchmark scores each sample once, and a sample's score (the highest step probability)
    sits above most of its steps', so a threshold chosen on its steps is not the one its samples want."""

    label: str
    spec: WindowSpec
    trajectory_metrics: tuple[str, ...]
    intention: bool
    threshold_on: str = "per_step"

    def __post_init__(self):
        if self.threshold_on not in ("per_step", "per_window"):
            raise ValueError(f"threshold_on must be 'per_step' or 'per_window', got {self.threshold_on!r}")


# The crossing columns of a report's results table, (level, metric): per future step, then per window.
INTENTION_COLUMNS = (("per_step", "f1"), ("per_step", "accuracy"), ("per_step", "balanced_accuracy"),
                     ("per_step", "roc_auc"), ("per_step", "average_precision"), ("per_step", "positive_rate"),
                     ("per_window", "f1"), ("per_window", "accuracy"), ("per_window", "roc_auc"),
                     ("per_window", "f1_at_0.5"), ("per_window", "ece"), ("per_window", "brier"))


@dataclass(frozen=True)
class ReportRows:
    """How a protocol's results sit in a report (:mod:`model.evaluation.report`).

    ``intention_columns`` are the results table's crossing columns, (level, metric). The comparison with
    the published figures has ``columns`` (empty: every figure a row has, in order), each result row giving
    :meth:`figures`: its trajectory metrics, named ``"ADE 1.0s"`` where ``by_window_set`` and ``"MSE@15"``
    otherwise, and its ``crossing`` figures, (column, level, metric), taken at window set ``crossing_at``
    alone or, where that is empty, at every set and named ``"AUC JAAD_all"``. ``n_legend`` says what the
    results table's N counts; ``units`` and ``notes`` go under the comparison."""

    intention_columns: tuple[tuple[str, str], ...] = INTENTION_COLUMNS
    columns: tuple[str, ...] = ()
    by_window_set: bool = True
    crossing: tuple[tuple[str, str, str], ...] = ()
    crossing_at: str = ""
    n_legend: str = "N: windows scored"
    units: str = ""
    notes: tuple[str, ...] = ()

    def figures(self, row: dict) -> dict:
        """One result row's figures under the comparison's column names."""
        out = {}
        for metric, value in (row["trajectory"] or {}).items():
            out[f"{metric} {row['window_set']}" if self.by_window_set else metric] = value
        if row["intention"] and self.crossing_at in ("", row["window_set"]):
            for column, level, metric in self.crossing:
                out[column if self.crossing_at else f"{column} {row['window_set']}"] = row["intention"][level][metric]
        return out


@dataclass(frozen=True)
class Protocol:
    """An evaluation protocol.

    ``horizons_s`` are horizons in seconds, converted to frames by the
    dataset's fps (``ptinet``); ``horizon_frames`` is a single horizon fixed
    in frames (``pie``, defined at 30 fps). ``peers`` records, per published
    method, which pedestrians it was evaluated on, as far as it is known.
    ``join_gaps``: a pedestrian's segments are one track in track order, as
    the published code reads them. ``family`` is the benchmark whose metrics
    and samples a protocol has (empty: its own name); ``published`` False
    marks a cut that is not the one behind the published figures, which the
    reports then never show beside it.
    """

    name: str
    description: str
    obs_len: int
    stride: int
    min_track_len: int
    behavioural_only: bool
    drop_crossing_in_obs: bool
    trajectory_metrics: tuple[str, ...]
    intention: bool
    horizons_s: tuple[float, ...] = ()
    horizon_frames: int = 0
    defined_at_fps: float = 0.0
    peers: tuple[tuple[str, str], ...] = ()
    join_gaps: bool = False
    family: str = ""
    published: bool = True
    report: ReportRows = ReportRows()

    def __post_init__(self):
        if not self.family:
            object.__setattr__(self, "family", self.name)

    @property
    def horizon_s(self) -> float:
        """The horizon a run trains for by default, in seconds: the longest scored one."""
        return max(self.horizons_s) if self.horizons_s else self.horizon_frames / self.defined_at_fps

    def to_dict(self) -> dict:
        """What a report records of the protocol: its definition (how its rows are laid out is not)."""
        d = asdict(self)
        d["peers"] = dict(self.peers)
        del d["report"]
        return d

    # -- scoring -------------------------------------------------------------------------------------------
    def window_sets(self, fps: float, *, obs_len: int = 0) -> list[WindowSet]:
        """The scored window sets on a dataset at ``fps``, one per horizon; ``obs_len`` must be 0 or the
        protocol's, which fixes its observation."""
        if obs_len and obs_len != self.obs_len:
            raise ValueError(f"protocol {self.name!r} observes {self.obs_len} frames, not {obs_len}")
        if self.horizons_s:
            horizons = [(f"{s:.1f}s", horizon_frames(s, fps)) for s in self.horizons_s]
        else:
            _check_fps(self, fps)
            horizons = [(f"{self.horizon_frames}f", self.horizon_frames)]
        return [
            WindowSet(
                label=label,
                spec=WindowSpec(
                    obs_len=self.obs_len,
                    horizon=n,
                    stride=self.stride,
                    min_track_len=self.min_track_len,
                    drop_crossing_in_obs=self.drop_crossing_in_obs,
                    behavioural_only=self.behavioural_only,
                    join_gaps=self.join_gaps,
                ),
                trajectory_metrics=self.trajectory_metrics,
                intention=self.intention,
            )
            for label, n in horizons
        ]

    def scoring_obs_len(self, trained_obs_len: int) -> int:
        """The observation its scored windows take for a checkpoint trained on ``trained_obs_len`` frames
        (0: the protocol's own)."""
        return 0

    def observation_note(self, sets: list[WindowSet], trained_obs_len: int | None) -> str | None:
        """A note for the report when the checkpoint observes other than the protocol scores, else None."""
        if trained_obs_len is not None and int(trained_obs_len) != self.obs_len:
            return (f"the checkpoint was trained on {trained_obs_len} observed frames; the {self.name!r} "
                    f"protocol observes {self.obs_len}")
        return None

    def cut(self, tracks: list, ws: WindowSet, *, dataset: str, scheme: str, split: str) -> Windows:
        """The windows of window set ``ws`` in ``split`` of ``scheme``."""
        return cut_windows(tracks, ws.spec, scheme=scheme, split=split)

    # -- training ------------------------------------------------------------------------------------------
    def training_horizon(self, config, fps: float) -> int:
        """Future frames a run of ``config`` (a resolved :class:`~model.network.config.TrainConfig`) trains for."""
        return horizon_frames(config.horizon_s, fps)

    def _training_spec(self, config, fps: float) -> WindowSpec:
        shortest = horizon_frames(config.train_min_horizon_s, fps) if config.train_min_horizon_s else 0
        return WindowSpec(obs_len=config.obs_len, horizon=self.training_horizon(config, fps),
                          stride=config.train_stride, min_track_len=self.min_track_len,
                          drop_crossing_in_obs=config.drop_crossing_in_obs, min_horizon=shortest,
                          behavioural_only=not config.train_all_pedestrians, join_gaps=self.join_gaps)

    def training_windows(self, tracks: list, config, *, dataset: str, fps: float) -> Windows:
        """The windows a run of ``config`` trains on, from its ``train_split``."""
        return cut_windows(tracks, self._training_spec(config, fps), scheme=config.scheme, split=config.train_split)

    def validation_windows(self, tracks: list, config, *, dataset: str, fps: float) -> Windows:
        """The windows a run of ``config`` validates on, from its ``val_split``: cut as the protocol cuts test
        windows, whatever the training windows are, so that best.pt is chosen on the task it is scored on."""
        spec = replace(self._training_spec(config, fps), stride=config.val_stride or self.stride, min_horizon=0,
                       drop_crossing_in_obs=self.drop_crossing_in_obs, behavioural_only=self.behavioural_only)
        return cut_windows(tracks, spec, scheme=config.scheme, split=config.val_split)

    def resolve(self, config):
        """``config`` (a :class:`~model.network.config.TrainConfig`) with the fields it leaves to this protocol (0 /
        None) set to :meth:`train_defaults`; a new config, as configs are frozen."""
        return replace(config, **self.train_defaults(config))

    def train_defaults(self, config) -> dict:
        """The values of the window fields ``config`` leaves to the protocol (0 / None), by field name; a
        ValueError for a setting the protocol does not take."""
        values = {name: value for name, value in (("obs_len", self.obs_len), ("train_stride", self.stride),
                                                  ("horizon_s", self.horizon_s)) if getattr(config, name) == 0}
        if config.class_weights is None:
            values["class_weights"] = False
        if config.train_max_time_to_event:
            raise ValueError(f"TrainConfig.train_max_time_to_event applies to protocol pcpa's samples only, got "
                             f"{config.train_max_time_to_event} under {self.name!r}")
        return {**values, **self._fixed_defaults(config)}

    def _fixed_defaults(self, config) -> dict:
        return {name: value for name, value in (("drop_crossing_in_obs", self.drop_crossing_in_obs),
                                                ("train_all_pedestrians", not self.behavioural_only))
                if getattr(config, name) is None}

    def ignored_train_fields(self) -> dict[str, str]:
        """The run settings this protocol's windows do not read, each with why."""
        return {"train_max_time_to_event": "it applies to protocol pcpa's samples only"}

    # -- serving -------------------------------------------------------------------------------------------
    def predict_spec(self, train_config, horizon: int, *, cut: str, stride: int = 0) -> WindowSpec:
        """The windows ``ptinet predict`` cuts for a checkpoint of ``train_config``: the protocol's
        (``cut="protocol"``) or its training windows' (``"training"``); ``stride`` > 0 overrides the stride."""
        if cut == "protocol":
            return WindowSpec(obs_len=train_config.obs_len, horizon=horizon, stride=stride or self.stride,
                              min_track_len=self.min_track_len, drop_crossing_in_obs=self.drop_crossing_in_obs,
                              behavioural_only=self.behavioural_only, join_gaps=self.join_gaps)
        return WindowSpec(obs_len=train_config.obs_len, horizon=horizon, stride=stride or train_config.train_stride,
                          min_track_len=self.min_track_len, drop_crossing_in_obs=train_config.drop_crossing_in_obs,
                          behavioural_only=not train_config.train_all_pedestrians, join_gaps=self.join_gaps)


@dataclass(frozen=True)
class SampleProtocol(Protocol):
    """A protocol of the PCPA benchmark's samples (:mod:`model.windows.pcpa`): observations ending 30-60 frames before
    each pedestrian's event, one label per pedestrian, scored on its behavioural and all-pedestrian subsets;
    the observation length is a parameter of the benchmark's code, so its samples observe what the checkpoint
    was trained on."""

    def window_sets(self, fps: float, *, obs_len: int = 0) -> list[WindowSet]:
        _check_fps(self, fps)
        return [WindowSet(label=name, spec=pcpa.spec(behavioural_only=beh, obs_len=obs_len or self.obs_len),
                          trajectory_metrics=(), intention=True, threshold_on="per_window")
                for name, beh in pcpa.SUBSETS.items()]

    def scoring_obs_len(self, trained_obs_len: int) -> int:
        return trained_obs_len

    def observation_note(self, sets: list[WindowSet], trained_obs_len: int | None) -> str | None:
        if sets[0].spec.obs_len != self.obs_len:
            return (f"the samples observe {sets[0].spec.obs_len} frames, as the checkpoint was trained (the "
                    f"benchmark's code takes the length as a parameter; its published figures observe "
                    f"{self.obs_len})")
        return None

    def cut(self, tracks: list, ws: WindowSet, *, dataset: str, scheme: str, split: str) -> Windows:
        return pcpa.cut_samples(tracks, dataset=dataset, behavioural_only=ws.spec.behavioural_only, scheme=scheme,
                                split=split, obs_len=ws.spec.obs_len, published=self.published)

    def training_horizon(self, config, fps: float) -> int:
        return self.horizon_frames

    def training_windows(self, tracks: list, config, *, dataset: str, fps: float) -> Windows:
        return pcpa.cut_samples(tracks, dataset=dataset, behavioural_only=not config.train_all_pedestrians,
                                scheme=config.scheme, split=config.train_split, obs_len=config.obs_len,
                                max_time_to_event=config.train_max_time_to_event, stride=config.train_stride,
                                published=self.published)

    def validation_windows(self, tracks: list, config, *, dataset: str, fps: float) -> Windows:
        """Always the benchmark's own samples of ``val_split``."""
        return pcpa.cut_samples(tracks, dataset=dataset, behavioural_only=not config.train_all_pedestrians,
                                scheme=config.scheme, split=config.val_split, obs_len=config.obs_len,
                                published=self.published)

    def train_defaults(self, config) -> dict:
        values = {name: value for name, value in (("obs_len", self.obs_len), ("train_stride", self.stride),
                                                  ("horizon_s", self.horizon_s)) if getattr(config, name) == 0}
        if config.class_weights is None:
            values["class_weights"] = True
        most = config.train_max_time_to_event or pcpa.TIME_TO_EVENT[1]
        if config.train_max_time_to_event == 0:
            values["train_max_time_to_event"] = most
        if most < pcpa.TIME_TO_EVENT[0]:
            raise ValueError(f"TrainConfig.train_max_time_to_event must be >= {pcpa.TIME_TO_EVENT[0]} (the "
                             f"benchmark's samples end at least that many frames before the event), got {most}")
        fixed = {"horizon_s": self.horizon_s, "train_min_horizon_s": 0.0}
        wrong = [f"{k} {values.get(k, getattr(config, k))!r} (its samples have {v!r})" for k, v in fixed.items()
                 if values.get(k, getattr(config, k)) != v]
        if wrong:
            raise ValueError(f"TrainConfig: protocol {self.name} trains on the benchmark's own samples (model/windows/pcpa.py); "
                             "leave these unset: " + ", ".join(wrong))
        return {**values, **self._fixed_defaults(config)}

    def ignored_train_fields(self) -> dict[str, str]:
        return dict.fromkeys(("drop_crossing_in_obs", "val_stride"),
                             f"protocol {self.name}'s windows are the benchmark's own samples")

    def predict_spec(self, train_config, horizon: int, *, cut: str, stride: int = 0) -> WindowSpec:
        """Its samples end 30-60 frames before an event rather than lie on a grid: either cut is every start of
        its pedestrians (the training cut: every ``train_stride`` frames where the run set one)."""
        own = train_config.train_stride if cut == "training" else 0  # 0: the run kept the benchmark's step
        return replace(pcpa.spec(behavioural_only=not train_config.train_all_pedestrians,
                                 obs_len=train_config.obs_len), horizon=horizon, stride=stride or own or 1)


PTINET = Protocol(
    name="ptinet",
    description=(
        "PTINet paper (inherited from PV-LSTM): behavioural pedestrians; observation 16 frames; "
        "horizons 0.5/1.0/1.5 s, each its own window set; starts every 16 frames (observations do not "
        "overlap); windows whose observation already contains a crossing frame are dropped. ADE/FDE of "
        "box centres in original pixels, pooled over all windows of the split. Intention: crossing state "
        "of every future step, and per window crossing anywhere in the horizon; crossing is positive."
    ),
    obs_len=16,
    stride=16,
    min_track_len=0,
    behavioural_only=True,
    drop_crossing_in_obs=True,
    trajectory_metrics=("ADE", "FDE"),
    intention=True,
    horizons_s=(0.5, 1.0, 1.5),
    peers=(
        ("PTINet", "behavioural pedestrians (JAAD track label 'pedestrian'), split as in its own code (ptinet70 on JAAD)"),
    ),
    report=ReportRows(
        columns=("ADE 0.5s", "ADE 1.0s", "ADE 1.5s", "FDE 0.5s", "FDE 1.0s", "FDE 1.5s", "F1", "accuracy"),
        crossing=(("F1", "per_step", "f1"), ("accuracy", "per_step", "accuracy")), crossing_at="1.5s",
        units="Units: ADE and FDE in px (box centres, original image), F1 and accuracy in [0, 1]",
        notes=("Our F1 and accuracy are per future step at the 1.5 s horizon; the paper does not say which step "
               "or horizon its intention figures pool over.",)),
)

PIE = Protocol(
    name="pie",
    description=(
        "PIEPredict (also BiTraP, SGNet): all pedestrians; a track is its boxes in track order, across gaps "
        "in its frame numbers (SGNet's jaad_data_layer.py, BiTraP's datasets/JAAD.py over jaad_data.py); "
        "observation 15 frames, prediction 45; tracks shorter than 61 frames skipped; starts every 7 frames "
        "(range(0, len - 60 + 1, 7)); no window is dropped. MSE@15/30/45 over the 4 box coordinates and "
        "C_MSE / CF_MSE over the 2 centre coordinates, in pixels^2, pooled over all windows. Best-of-K (K = 20) for BiTraP and SGNet."
    ),
    obs_len=15,
    stride=7,
    min_track_len=61,
    behavioural_only=False,
    drop_crossing_in_obs=False,
    trajectory_metrics=("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"),
    intention=False,
    horizon_frames=45,
    defined_at_fps=30.0,
    join_gaps=True,
    peers=(
        ("PIEPredict", "PIE: all annotated pedestrians (every PIE pedestrian has intention annotations). "
         "JAAD: not stated in docs/PROTOCOLS.md; unknown here."),
        ("BiTraP", "PIE: all pedestrians with intention annotations, best-of-20 for BiTraP-NP/-D. "
         "JAAD: pedestrian selection not stated in docs/PROTOCOLS.md; unknown here."),
        ("SGNet", "PIE: all pedestrians with intention annotations, best-of-20. "
         "JAAD: pedestrian selection not stated in docs/PROTOCOLS.md; unknown here."),
        ("Linear", "as quoted by the PTINet paper from PIEPredict's table; selection as PIEPredict."),
        ("ours", "every pedestrian present in the shards (behavioural_only False): on JAAD this includes "
         "bystanders only when the shards were extracted with all pedestrians."),
    ),
    report=ReportRows(
        columns=("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"), by_window_set=False,
        units="Units: MSE@k (box corners over the first k frames), C_MSE and CF_MSE (box centres) in px²"),
)

PCPA = SampleProtocol(
    name="pcpa",
    description=(
        "PCPA crossing-action benchmark (Kotseruba et al., WACV 2021): 16 observed frames ending 30-60 frames "
        "before the pedestrian's crossing point (or, without one, 2 frames before the track's end), the track's "
        "boxes taken in order across gaps; tracks shorter than 76 frames up to the event skipped (train_test.py "
        "57-60), so each kept track gives 11 samples; starts every int((1 - overlap) * 16) frames, overlap 0.8 on "
        "JAAD; one label per pedestrian, JAAD's crossing "
        "attribute. Two sets: JAAD_beh (behavioural pedestrians) and JAAD_all (and the bystanders). Accuracy, "
        "ROC-AUC, F1, precision and recall over all samples; a sample's score is the model's highest crossing "
        "probability over the next 60 frames (see model/windows/pcpa.py)."
    ),
    obs_len=pcpa.OBS_LEN,
    stride=0,
    min_track_len=pcpa.MIN_TRACK_LEN,
    behavioural_only=False,
    drop_crossing_in_obs=False,
    trajectory_metrics=(),
    intention=True,
    horizon_frames=pcpa.HORIZON,
    defined_at_fps=30.0,
    join_gaps=True,
    peers=(("PCPA", "JAAD_beh and JAAD_all of the default split, as defined here"),),
    # per sample (the per-window metrics), then how far the probabilities mean what they say (model/network/calibration.py)
    report=ReportRows(
        intention_columns=tuple(("per_window", m) for m in ("accuracy", "roc_auc", "f1", "precision", "recall",
                                                             "f1_at_0.5", "ece", "brier")),
        columns=("AUC JAAD_beh", "F1 JAAD_beh", "AUC JAAD_all", "F1 JAAD_all"),
        crossing=(("AUC", "per_window", "roc_auc"), ("F1", "per_window", "f1")),
        n_legend="N: windows scored (samples: one per pedestrian and set)",
        units="Units: AUC and F1 in [0, 1], per sample"),
)

# The cuts this project used before it read the published code, kept as options; not the published protocols.
PIE_SEGMENTS = replace(
    PIE, name="pie_segments", join_gaps=False, published=False, peers=(),
    description="Not the published pie protocol: as pie, but each track cut at gaps in its frame numbers and "
                "every segment of at least 61 frames windowed on its own, so no window straddles a gap.")
PCPA_SHORT = replace(
    PCPA, name="pcpa_short", join_gaps=False, published=False, min_track_len=pcpa.min_track_len(published=False),
    peers=(), description="Not the published PCPA benchmark: as pcpa, but a track is its segment holding the event, "
                          "and a track of 46 to 75 frames up to the event gives its 1 to 10 samples whose start is "
                          "not below 0 rather than none.")

PROTOCOLS: dict[str, Protocol] = {}
TRAINABLE: dict[str, Protocol] = {}  # the protocols whose windows a run can train on, in registration order


def register(protocol: Protocol, *, trainable: bool = False) -> Protocol:
    """Make ``protocol`` known by its name (to ``evaluate --protocol``, and with ``trainable`` to ``train``)."""
    PROTOCOLS[protocol.name] = protocol
    if trainable:
        TRAINABLE[protocol.name] = protocol
    return protocol


def unregister(name: str) -> None:
    """Forget the protocol ``name`` (a test's own)."""
    PROTOCOLS.pop(name, None)
    TRAINABLE.pop(name, None)


for _p, _trainable in ((PTINET, True), (PIE, True), (PCPA, True), (PIE_SEGMENTS, False), (PCPA_SHORT, False)):
    register(_p, trainable=_trainable)


def get_protocol(name: str) -> Protocol:
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(f"unknown protocol {name!r}; expected one of {sorted(PROTOCOLS)}") from None


def _check_fps(protocol: Protocol, fps: float) -> None:
    if protocol.defined_at_fps and abs(fps - protocol.defined_at_fps) > 1e-6:
        raise ValueError(f"protocol {protocol.name!r} is defined in frames at {protocol.defined_at_fps:g} fps, "
                         f"the shards are at {fps:g} fps")


def window_sets(protocol: Protocol, fps: float, *, obs_len: int = 0) -> list[WindowSet]:
    """The window sets of ``protocol`` on a dataset recorded at ``fps``. ``obs_len`` > 0 sets the PCPA
    samples' observation (its code takes the length as a parameter); the other protocols fix theirs."""
    return protocol.window_sets(fps, obs_len=obs_len)
