"""The PCPA crossing-action benchmark: samples cut before a pedestrian's crossing event.

Kotseruba, Rasouli & Tsotsos, "Benchmark for Evaluating Pedestrian Action
Prediction", WACV 2021 (code: ykotseruba/PedestrianActionBenchmark; JAAD's
sequences from ``jaad_data.py``'s crossing sequences). As its code defines it:

* Pedestrians: JAAD_beh, the behavioural ones (track label ``pedestrian``), or
  JAAD_all, those and the bystanders (``ped``; groups, ``people``, never).
* Event: the behavioural pedestrian's ``crossing_point`` attribute; with none
  (-1, and for every bystander) the track is cut two frames before its last
  annotated frame (the code keeps ``frames[:-2]``). The track ends at the event.
* A track is every box of the pedestrian in track order, across gaps in its
  frame numbers (``jaad_data.py`` lists a track's boxes so); a track shorter
  than ``obs_len + 60`` frames up to and including its event gives no sample
  (``train_test.py`` 57-60 sets ``min_track_size`` to ``obs_length +
  time_to_event[1]``), so each kept track gives exactly 11 samples at 16 frames.
* Samples: ``obs_len`` observed frames (16 in the benchmark; its code takes
  the length as a parameter, ``obs_length``) ending 30 to 60 frames before the
  event, starts ``range(n - obs_len - 60, n - obs_len - 30 + 1, step)`` for a
  track of n frames up to the event, ``step = int((1 - overlap) * obs_len)``:
  overlap 0.8 on JAAD (step 3 at 16 frames; 2 at 15, as ``1 - 0.8`` is
  0.19999999999999996 in floating point) and 0.6 on PIE (step 6).
* Label, one per pedestrian: JAAD's ``crossing`` attribute (1 crosses; 0 and
  -1 do not; bystanders 0), given to every sample of the track.
* Metrics over all samples: accuracy, ROC-AUC, F1, precision, recall.

``published=False`` cuts the samples this project cut before (the
``pcpa_short`` protocol, not the benchmark's): a pedestrian's track is only
its segment (run of consecutive frames) that holds the event, tracks of
``obs_len`` frames or more are kept, and starts below 0 are left out, so a
track of 46-75 frames gives 1-10 samples.

A sample is a :class:`model.windows.cut.Windows` row whose ``future_crossing`` is
the label at every one of :data:`HORIZON` future steps: the per-window
intention metrics (crossing anywhere in the horizon, scored by the highest
step probability) are then the benchmark's per-sample metrics.
"""
from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np

from pipeline.record import TrackSegment
from pipeline.shard_index import ShardTrack
from pipeline.schema import ShardError

from .cut import TrackInOrder, WindowColumns, WindowSpec, Windows

OBS_LEN = 16
TIME_TO_EVENT = (30, 60)  # frames from the end of the observation to the event
OVERLAP = {"jaad": 0.8, "pie": 0.6}
# train_test.py 57-60: min_track_size = obs_length + time_to_event[1], frames up to and including the event
MIN_TRACK_LEN = OBS_LEN + TIME_TO_EVENT[1]
HORIZON = TIME_TO_EVENT[1]  # the model's crossing probability is read over 2 s: the event is within them
SUBSETS = {"JAAD_beh": True, "JAAD_all": False}  # name -> behavioural pedestrians only


def step(dataset: str, obs_len: int = OBS_LEN) -> int:
    """Frames between sample starts on ``dataset`` (ValueError for a dataset the benchmark does not define)."""
    if dataset not in OVERLAP:
        raise ValueError(f"the PCPA benchmark is defined for {sorted(OVERLAP)}, not {dataset!r}")
    return max(1, int((1 - OVERLAP[dataset]) * obs_len))


def spec(*, behavioural_only: bool, obs_len: int = OBS_LEN) -> WindowSpec:
    """The samples' window shape. Its stride 1 only matters where windows are cut at a stride (``ptinet
    predict`` without ``--windows``); the benchmark's own starts are :func:`sample_starts`."""
    return WindowSpec(obs_len=obs_len, horizon=HORIZON, stride=1, drop_crossing_in_obs=False,
                      behavioural_only=behavioural_only)


def _up_to_event(segments: list[ShardTrack], *, published: bool) -> tuple[ShardTrack | TrackInOrder, int] | None:
    """The pedestrian's track (``published``: every segment in track order; else the one segment that ends at
    the event) and its number of frames up to and including the event; None when the crossing point is not
    one of the pedestrian's annotated frames (the code fails there)."""
    first = segments[0].segment
    if first.crossing_point is None:
        raise ShardError(segments[0].header.path, "no crossing_point attribute (written before ptinet stored "
                         "it); rerun `ptinet-prep extract` to score the PCPA benchmark")
    candidates = [TrackInOrder.of(segments)] if published else segments
    if not first.behavioural or first.crossing_point == -1:
        return candidates[-1], len(candidates[-1].segment.frames) - 2
    for t in candidates:
        hit = np.flatnonzero(t.segment.frames == first.crossing_point)
        if len(hit):
            return t, int(hit[0]) + 1
    return None


def label(track: ShardTrack | TrackInOrder) -> int:
    """The pedestrian's label: 1 when JAAD's ``crossing`` attribute says they cross (intention 1)."""
    return int(track.segment.behavioural and track.segment.intention == 1.0)


def min_track_len(obs_len: int = OBS_LEN, *, published: bool = True) -> int:
    """The fewest frames up to the event that give a sample: the benchmark's ``obs_len + 60``, or
    (``published=False``) the observation alone."""
    return obs_len + TIME_TO_EVENT[1] if published else obs_len


def sample_starts(n: int, dataset: str, obs_len: int = OBS_LEN, max_time_to_event: int = TIME_TO_EVENT[1],
                  stride: int = 0, *, published: bool = True) -> range:
    """Starts of the ``obs_len``-frame observations of a track of ``n`` frames up to its event, each ending
    ``TIME_TO_EVENT[0]`` to ``max_time_to_event`` frames before it (the benchmark's: 60), ``stride`` frames
    apart (0: the benchmark's :func:`step`); none for a track shorter than :func:`min_track_len`. A start
    before the track's first frame (a training ``max_time_to_event`` above 60, or ``published=False``) is
    left out."""
    if n < min_track_len(obs_len, published=published):
        return range(0)
    first, last = n - obs_len - max_time_to_event, n - obs_len - TIME_TO_EVENT[0]
    return range(max(first, 0), last + 1, stride or step(dataset, obs_len))


def pedestrians(segments: list[TrackSegment], *, behavioural_only: bool, scheme: str) -> Counter:
    """Pedestrians per split of ``scheme``, before any is skipped: the counts the benchmark's code prints."""
    seen = {(s.clip, s.ped_id): s.splits[scheme] for s in segments if s.behavioural or not behavioural_only}
    return Counter(seen.values())


def cut_samples(tracks: list[ShardTrack], *, dataset: str, behavioural_only: bool, scheme: str,
                split: str, obs_len: int = OBS_LEN, max_time_to_event: int = TIME_TO_EVENT[1], stride: int = 0,
                published: bool = True) -> Windows:
    """The benchmark's samples of ``split`` observing ``obs_len`` frames, each labelled with its pedestrian's
    label at every future step. A ``max_time_to_event`` above the benchmark's 60 frames also cuts earlier
    samples of the same tracks, and ``stride`` > 0 cuts them that many frames apart in place of the benchmark's
    step (both for training only: the benchmark's own are scored). ``published=False``: the samples of the
    ``pcpa_short`` protocol (the module's docstring), not the benchmark's."""
    window_spec = spec(behavioural_only=behavioural_only, obs_len=obs_len)
    cols, labels, headers = WindowColumns(), [], {}
    by_ped = defaultdict(list)
    for t in tracks:
        if (t.segment.behavioural or not behavioural_only) and t.header.split(scheme) == split:
            by_ped[(t.segment.clip, t.segment.ped_id)].append(t)
    for key in sorted(by_ped):
        cut = _up_to_event(sorted(by_ped[key], key=lambda t: t.segment.segment), published=published)
        if cut is None:
            continue
        track, n = cut
        for s in sample_starts(n, dataset, obs_len, max_time_to_event, stride, published=published):
            header = cols.add(track, s, window_spec)
            labels.append(label(track))
            headers[str(header.path)] = header
    windows = cols.stack(window_spec, dropped=0, headers=headers)
    windows.future_crossing[:] = np.asarray(labels, np.int8)[:, None]
    return windows
