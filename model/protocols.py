"""Evaluation protocols, named and defined exactly as in ``docs/PROTOCOLS.md``.

A protocol fixes which pedestrians and windows are scored and which metrics
are reported. Each horizon of a protocol is its own window set (longer
horizons have fewer windows); :func:`window_sets` turns a protocol and a
dataset's frame rate into the :class:`~model.windows.WindowSpec` of each set.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from . import pcpa
from .windows import WindowSpec, horizon_frames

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

    def __post_init__(self):
        if not self.family:
            object.__setattr__(self, "family", self.name)

    @property
    def horizon_s(self) -> float:
        """The horizon a run trains for by default, in seconds: the longest scored one."""
        return max(self.horizons_s) if self.horizons_s else self.horizon_frames / self.defined_at_fps

    def to_dict(self) -> dict:
        d = asdict(self)
        d["peers"] = dict(self.peers)
        return d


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
)

PCPA = Protocol(
    name="pcpa",
    description=(
        "PCPA crossing-action benchmark (Kotseruba et al., WACV 2021): 16 observed frames ending 30-60 frames "
        "before the pedestrian's crossing point (or, without one, 2 frames before the track's end), the track's "
        "boxes taken in order across gaps; tracks shorter than 76 frames up to the event skipped (train_test.py "
        "57-60), so each kept track gives 11 samples; starts every int((1 - overlap) * 16) frames, overlap 0.8 on "
        "JAAD; one label per pedestrian, JAAD's crossing "
        "attribute. Two sets: JAAD_beh (behavioural pedestrians) and JAAD_all (and the bystanders). Accuracy, "
        "ROC-AUC, F1, precision and recall over all samples; a sample's score is the model's highest crossing "
        "probability over the next 60 frames (see model/pcpa.py)."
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

PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (PTINET, PIE, PCPA, PIE_SEGMENTS, PCPA_SHORT)}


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
    if protocol.family == PCPA.family:
        _check_fps(protocol, fps)
        return [WindowSet(label=name, spec=pcpa.spec(behavioural_only=beh, obs_len=obs_len or protocol.obs_len),
                          trajectory_metrics=(), intention=True, threshold_on="per_window")
                for name, beh in pcpa.SUBSETS.items()]
    if obs_len and obs_len != protocol.obs_len:
        raise ValueError(f"protocol {protocol.name!r} observes {protocol.obs_len} frames, not {obs_len}")
    if protocol.horizons_s:
        horizons = [(f"{s:.1f}s", horizon_frames(s, fps)) for s in protocol.horizons_s]
    else:
        _check_fps(protocol, fps)
        horizons = [(f"{protocol.horizon_frames}f", protocol.horizon_frames)]
    return [
        WindowSet(
            label=label,
            spec=WindowSpec(
                obs_len=protocol.obs_len,
                horizon=n,
                stride=protocol.stride,
                min_track_len=protocol.min_track_len,
                drop_crossing_in_obs=protocol.drop_crossing_in_obs,
                behavioural_only=protocol.behavioural_only,
                join_gaps=protocol.join_gaps,
            ),
            trajectory_metrics=protocol.trajectory_metrics,
            intention=protocol.intention,
        )
        for label, n in horizons
    ]
