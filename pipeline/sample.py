"""The built-in sample: a tiny JAAD dataset, annotations and MP4 clips, written from code.

:func:`write_sample` writes ``config.out`` in JAAD's exact on-disk layout
(``docs/DATASETS.md``): the five annotation kinds per clip, the three
``split_ids`` schemes and ``JAAD_clips/<clip>.mp4``. Clip names are real JAAD
names picked so that the manifest's split lists place them in train, val and
test under both ``default`` and ``ptinet70``; the written split files are the
manifest's lists restricted to those clips.

Each clip shows a street seen from a stopped car: a road in perspective,
sidewalks, buildings. Every annotated box is drawn as a person figure that
fills it (head, torso, arms, legs; a distinct colour per track), frame by
frame, so the pixels are where the boxes say. Per clip: one pedestrian who
crosses the road laterally (``cross="crossing"`` exactly while the box centre
is on the road), one who stands on the far curb, one who walks along the
sidewalk (in the first clip and every third after it, this track has a gap of
missing frames, as some real JAAD tracks do), and one or two ``ped``
bystanders; the first clip also has a ``people`` group. Occlusion labels are
computed from the boxes drawn in front. Everything is a pure function of the
config: the same seed gives byte-identical annotation files.

``visual_cue="signal"`` writes another scenario, in which future motion is
visible only in the frames: per clip, six pedestrians wait on the curbs (three
each side, at three depths); each crosses with probability 1/2, and one who
will cross raises a yellow sign (the top quarter of the figure's box turns
yellow) ``SIGNAL_LEAD`` frames (1.5 s) before starting to walk, and lowers it at the first step.
Nothing in the boxes or the annotations (no ``looking``, a static ``standing``
action until the start) says who will go or when, so a model of boxes and
annotations alone cannot foresee a start that a model of the frames can.
"""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

import data_manifest
from data_manifest import SPLITS, Manifest

from .atomic import atomic_path, write_bytes_atomic
from .jaad import ANNOTATION_DIRS, BEHAVIOURAL_LABEL, BYSTANDER_LABEL, video_path

INFO_FILE = "ptinet_sample.json"
# What extract stores as the shards' ``source`` attribute when the dataset root holds INFO_FILE; reports
# read it to say their figures are synthetic and to leave the published ones out.
SOURCE = "synthetic: the built-in sample (pipeline/sample.py, `ptinet-prep sample`)"
GROUP_LABEL = "people"
MIN_FRAMES = 48
MIN_SIZE = (160, 90)
LIST_SCHEMES = ("default", "all_videos", "high_visibility")
PAIRED_SCHEME = "ptinet70"  # clips are picked so this scheme agrees with ``default``
# BGR torso colours, saturated so that no figure resembles the grey street.
PALETTE = ((40, 40, 220), (220, 90, 30), (40, 180, 40), (30, 210, 230), (200, 50, 200),
           (0, 140, 255), (210, 200, 20), (150, 40, 110))
SKIN, LEGS = (140, 170, 215), (45, 35, 60)
LABEL_SPECS = {  # meta/task/labels exactly as JAAD's CVAT dumps list them
    BEHAVIOURAL_LABEL: ("@text=id:", "@text=old_id:", "~select=action:standing,walking", "~select=nod:__undefined__,nodding",
                        "~select=look:not-looking,looking",
                        "~select=hand_gesture:__undefined__,greet,yield,rightofway,other",
                        "~select=reaction:__undefined__,clear_path,speed_up,slow_down",
                        "~select=cross:not-crossing,crossing", "~select=occlusion:none,part,full"),
    BYSTANDER_LABEL: ("@text=id:", "@text=old_id:", "~select=occlusion:none,part,full"),
    GROUP_LABEL: ("@text=id:", "@text=old_id:", "~select=occlusion:none,part,full"),
}
APPEARANCE_FLAGS = ("pose_front", "pose_back", "pose_left", "pose_right", "clothes_below_knee", "clothes_upper_light",
                    "clothes_upper_dark", "clothes_lower_light", "clothes_lower_dark", "backpack", "bag_hand",
                    "bag_elbow", "bag_shoulder", "bag_left_side", "bag_right_side", "cap", "hood", "sunglasses",
                    "umbrella", "phone", "baby", "object", "stroller_cart", "bicycle_motorcycle")
STAMP = "2019-02-18 20:02:59.930671+03:00"
VISUAL_CUES = ("", "signal")
SIGNAL_LEAD = 45  # frames (1.5 s at 30 fps, the longest horizon) from the raised sign to the first step
SIGNAL_COLOUR = (0, 230, 255)  # BGR yellow, unlike any figure or the street
# Where the six waiters stand: feet rows (fractions of the image height, near to far from the horizon: each
# row one waiter a curb) and how far back from the curb (in person widths), spaced so that no waiter's crop
# (pipeline/visual.py: CROP_CONTEXT box heights square) ever holds another waiter's sign, which would tell
# a model that someone, not who, is about to cross (tests/test_sample.py checks it).
WAITER_ROWS = (0.58, 0.75, 0.93)
WAITER_SETBACK = ((0.6, 0.8), (0.6, 0.8), (1.1, 1.3))
WAITER_PALETTE = tuple(c for c in PALETTE if c not in ((30, 210, 230), (0, 140, 255)))  # no yellow or orange torso


@dataclass(frozen=True)
class SampleConfig:
    """What to write: ``clips`` clips of ``frames`` frames at 30 fps, ``width`` x ``height`` pixels, into ``out``."""

    out: Path
    clips: int = 4
    frames: int = 150
    width: int = 1920
    height: int = 1080
    seed: int = 0
    visual_cue: str = ""

    def __post_init__(self):
        if self.visual_cue not in VISUAL_CUES:
            raise ValueError(f"SampleConfig.visual_cue must be one of {VISUAL_CUES}, got {self.visual_cue!r}")
        if self.clips < 1:
            raise ValueError(f"SampleConfig.clips must be >= 1, got {self.clips}")
        if self.frames < MIN_FRAMES:
            raise ValueError(f"SampleConfig.frames must be >= {MIN_FRAMES}, got {self.frames}")
        if self.width < MIN_SIZE[0] or self.height < MIN_SIZE[1] or self.width % 2 or self.height % 2:
            raise ValueError(f"SampleConfig size must be even and at least {MIN_SIZE[0]}x{MIN_SIZE[1]}, "
                             f"got {self.width}x{self.height}")


@dataclass
class PlannedTrack:
    """One annotated track. ``frames`` (T,) int; ``boxes`` (T, 4) int ``[x1, y1, x2, y2]``; per-frame labels (T,)."""

    ped_id: str
    old_id: str
    label: str
    colour: tuple[int, int, int]
    frames: np.ndarray
    boxes: np.ndarray
    walking: np.ndarray  # bool (T,): legs swing, action "walking"
    crossing: np.ndarray  # bool (T,)
    looking: np.ndarray  # bool (T,)
    pose: str = "front"  # appearance pose flag: front, back, left, right
    attributes: dict[str, str] = field(default_factory=dict)  # annotations_attributes row (behavioural only)
    occlusion: list[str] = field(default_factory=list)
    signal: np.ndarray | None = None  # bool (T,): the yellow sign is up (visual_cue="signal")


@dataclass
class ClipPlan:
    """Everything one clip shows and says: scene, tracks, per-frame occlusion."""

    clip: str
    index: int
    n_frames: int
    size: tuple[int, int]  # (width, height)
    seed: int
    zebra_y: float | None  # foot row of the zebra crossing, None when the road has none
    video_attributes: dict[str, str]
    tracks: list[PlannedTrack]


class Street:
    """Perspective geometry of the rendered street (all in pixels of a ``width`` x ``height`` frame)."""

    def __init__(self, width: int, height: int):
        self.w, self.h = width, height
        self.horizon = 0.42 * height

    def road_half_width(self, y: float) -> float:
        return 0.42 * self.w * max(y - self.horizon, 0.0) / (self.h - self.horizon)

    def road_edges(self, y: float) -> tuple[float, float]:
        hw = self.road_half_width(y)
        return self.w / 2 - hw, self.w / 2 + hw

    def person_size(self, y: float) -> tuple[float, float]:
        """(width, height) of a person whose feet are on row ``y``."""
        h = 0.62 * (y - self.horizon)
        return 0.38 * h, h

    def box(self, x: float, y: float) -> list[int]:
        """Integer box of a person centred on column ``x`` with feet on row ``y``, kept inside the frame."""
        pw, ph = self.person_size(y)
        x1 = int(round(min(max(x - pw / 2, 0), self.w - pw - 1)))
        return [x1, int(round(y - ph)), x1 + max(int(round(pw)), 2), int(round(y))]


def pick_clips(manifest: Manifest, n: int) -> list[str]:
    """``n`` real clip names: round robin over train/val/test among clips whose default and ptinet70 splits agree."""
    pools = {s: [c for c in sorted(manifest.clips) if manifest.split_of(c, "default") == s
                 and manifest.split_of(c, PAIRED_SCHEME) == s] for s in SPLITS}
    order = [pools[s][i] for i in range(max(len(p) for p in pools.values())) for s in SPLITS if i < len(pools[s])]
    if n > len(order):
        raise ValueError(f"at most {len(order)} sample clips are available, got clips={n}")
    return order[:n]


def _track(street, *, ped_id, old_id, label, colour, xs, ys, frames, walking, looking=None, pose="front",
           attributes=None, on_road=False) -> PlannedTrack:
    """A track whose feet are at (``xs``, ``ys``) in ``frames``; with ``on_road``, crossing while the centre is on the road."""
    boxes = np.array([street.box(x, y) for x, y in zip(xs, ys)], dtype=np.int32)
    crossing = np.zeros(len(frames), bool)
    if on_road:
        for i, (x, y) in enumerate(zip(xs, ys)):
            left, right = street.road_edges(y)
            crossing[i] = left <= x <= right
    looking = np.zeros(len(frames), bool) if looking is None else looking
    return PlannedTrack(ped_id, old_id, label, colour, np.asarray(frames), boxes, np.asarray(walking, bool),
                        crossing, np.asarray(looking, bool), pose, attributes or {})


@dataclass(frozen=True)
class _Scene:
    """What the scenario functions share: the street, frame count, clip number, side the crosser starts from."""

    street: Street
    n: int
    num: int
    index: int
    d: int  # +1: the crosser walks left to right; the walker and one bystander use the other sidewalk
    common: dict  # attributes that describe the place, the same for every pedestrian of the clip


def _crosser(sc: _Scene, rng, colour) -> PlannedTrack:
    """Waits on the near curb, then walks laterally across the road (``crossing`` while on it) and on."""
    street, n, d, t = sc.street, sc.n, sc.d, np.arange(sc.n)
    yc = street.h * rng.uniform(0.66, 0.78)
    pw, _ = street.person_size(yc)
    left, right = street.road_edges(yc)
    near, far = (left, right) if d == 1 else (right, left)
    x0 = near - d * pw * rng.uniform(0.8, 1.3)
    go = int(n * rng.uniform(0.15, 0.3))
    speed = (abs(far - x0) + 0.5 * pw) / (0.6 * n)  # on the far sidewalk by 90 % of the clip at the latest
    xs = x0 + d * speed * np.clip(t - go, 0, None)
    look = (t >= go - n // 10) & (t < go + n // 20)
    tr = _track(street, ped_id=f"0_{sc.num}_1b", old_id="pedestrian1", label=BEHAVIOURAL_LABEL, colour=colour,
                xs=xs, ys=np.full(n, yc), frames=t, walking=t >= go, looking=look,
                pose="right" if d == 1 else "left", on_road=True)
    tr.attributes = {**sc.common, "age": "adult", "gender": str(rng.choice(["female", "male"])), "crossing": "1",
                     "crossing_point": str(int(np.flatnonzero(tr.crossing)[0])), "decision_point": str(go),
                     "motion_direction": "LAT"}
    return tr


def _stander(sc: _Scene, rng, colour, crosser: PlannedTrack) -> PlannedTrack:
    """Waits on the far curb, a little further away than the crosser, looking now and then; never crosses."""
    street, n, d, t = sc.street, sc.n, sc.d, np.arange(sc.n)
    yc = float(crosser.boxes[0, 3])
    y = yc - street.h * rng.uniform(0.03, 0.07)
    width, _ = street.person_size(y)
    curb = street.road_edges(y)[1 if d == 1 else 0]
    x = curb + d * (1.2 * street.person_size(yc)[0] + width)
    return _track(street, ped_id=f"0_{sc.num}_2b", old_id="pedestrian2", label=BEHAVIOURAL_LABEL, colour=colour,
                  xs=np.full(n, x), ys=np.full(n, y), frames=t, walking=np.zeros(n, bool),
                  looking=(t // max(n // 6, 1)) % 2 == 1, pose="front",
                  attributes={**sc.common, "age": "senior" if sc.index % 2 else "young", "gender": "female",
                              "crossing": "0", "crossing_point": "-1", "decision_point": "-1",
                              "motion_direction": "n/a"})


def _walker(sc: _Scene, colour) -> PlannedTrack:
    """Comes along the other sidewalk towards the camera; in clips 0, 3, 6 ... some frames are missing (a gap)."""
    street, n, t = sc.street, sc.n, np.arange(sc.n)
    ys = np.linspace(street.h * 0.5, street.h * 0.72, n)
    xs = np.array([street.w / 2 - sc.d * 1.4 * street.road_half_width(y) for y in ys])
    keep = np.ones(n, bool)
    if sc.index % 3 == 0:
        keep[int(0.45 * n): int(0.45 * n) + max(5, n // 12)] = False
    return _track(street, ped_id=f"0_{sc.num}_3b", old_id="pedestrian3", label=BEHAVIOURAL_LABEL, colour=colour,
                  xs=xs[keep], ys=ys[keep], frames=t[keep], walking=np.ones(keep.sum()), pose="front",
                  attributes={**sc.common, "age": "adult", "gender": "male",
                              "crossing": "-1" if sc.index % 2 else "0", "crossing_point": "-1",
                              "decision_point": "-1", "motion_direction": "LONG"})


def _bystanders(sc: _Scene, colours) -> list[PlannedTrack]:
    """``ped`` tracks far away on the sidewalks (one walking away; in even clips one standing from a third on),
    and in the first clip a ``people`` group three people wide."""
    street, n, d, t = sc.street, sc.n, sc.d, np.arange(sc.n)
    ys = np.linspace(street.h * 0.56, street.h * 0.5, n)
    xs = np.array([street.w / 2 + d * 1.35 * street.road_half_width(y) for y in ys])
    out = [_track(street, ped_id=f"0_{sc.num}_4", old_id="ped1", label=BYSTANDER_LABEL, colour=colours[0],
                  xs=xs, ys=ys, frames=t, walking=np.ones(n), pose="back")]
    if sc.index % 2 == 0:
        part, y = t[n // 3:], street.h * 0.53
        out.append(_track(street, ped_id=f"0_{sc.num}_5", old_id="ped2", label=BYSTANDER_LABEL, colour=colours[1],
                          xs=np.full(len(part), street.w / 2 - d * 2.2 * street.road_half_width(y)),
                          ys=np.full(len(part), y), frames=part, walking=np.zeros(len(part))))
    if sc.index == 0:
        y = street.h * 0.5
        group = _track(street, ped_id=f"0_{sc.num}_1p", old_id="people1", label=GROUP_LABEL, colour=colours[2],
                       xs=np.full(n, street.w / 2 - d * 1.9 * street.road_half_width(y)), ys=np.full(n, y),
                       frames=t, walking=np.zeros(n))
        group.boxes[:, 2] = group.boxes[:, 0] + 3 * (group.boxes[:, 2] - group.boxes[:, 0])
        out.append(group)
    return out


def _waiters(sc: _Scene, rng) -> list[PlannedTrack]:
    """``visual_cue="signal"``: six pedestrians on the curbs; each crosses with probability 1/2, raising
    the sign ``SIGNAL_LEAD`` frames before the first step (at a uniform frame of the clip's middle)."""
    street, n, t = sc.street, sc.n, np.arange(sc.n)
    out = []
    for k in range(6):
        side = 1 if k % 2 == 0 else -1  # +1: waits on the left curb and crosses to the right
        row = k // 2
        y = street.h * WAITER_ROWS[row] + street.h * rng.uniform(-0.01, 0.01)
        pw, _ = street.person_size(y)
        left, right = street.road_edges(y)
        near, far = (left, right) if side == 1 else (right, left)
        x0 = near - side * pw * rng.uniform(*WAITER_SETBACK[row])
        crosses = bool(rng.random() < 0.5)
        go = int(rng.integers(n // 5, n - n // 5)) if crosses else n
        speed = (abs(far - x0) + pw) / 60.0  # across the road in about 2 s
        xs = x0 + side * speed * np.clip(t - go, 0, None)
        tr = _track(street, ped_id=f"0_{sc.num}_{k + 1}b", old_id=f"pedestrian{k + 1}", label=BEHAVIOURAL_LABEL,
                    colour=WAITER_PALETTE[(k + sc.index) % len(WAITER_PALETTE)], xs=xs, ys=np.full(n, y), frames=t, walking=t >= go,
                    pose="right" if side == 1 else "left", on_road=True)
        # up for the SIGNAL_LEAD frames before the first step, down once walking: a crosser's sign never
        # passes through a waiting pedestrian's crop on the way across
        tr.signal = (t >= go - SIGNAL_LEAD) & (t < go) if crosses else np.zeros(n, bool)
        tr.attributes = {**sc.common, "age": "adult", "gender": "female" if k % 3 else "male",
                         "crossing": "1" if tr.crossing.any() else "0",
                         "crossing_point": str(int(np.flatnonzero(tr.crossing)[0])) if tr.crossing.any() else "-1",
                         "decision_point": str(go) if crosses else "-1", "motion_direction": "LAT"}
        out.append(tr)
    return out


def plan_clip(config: SampleConfig, clip: str, index: int) -> ClipPlan:
    """The scenario of one clip; a pure function of (config, clip, index)."""
    rng = np.random.default_rng([config.seed, index])
    colours = [PALETTE[i] for i in rng.permutation(len(PALETTE))]
    zebra = bool(rng.random() < 0.5)
    common = {"designated": "D" if zebra else "ND", "intersection": "no", "signalized": "NS" if zebra else "n/a",
              "traffic_direction": "TW", "num_lanes": "2", "group_size": "1"}
    sc = _Scene(street=Street(config.width, config.height), n=config.frames, num=int(clip.rsplit("_", 1)[-1]),
                index=index, d=1 if rng.random() < 0.5 else -1, common=common)
    if config.visual_cue == "signal":
        tracks = _waiters(sc, rng)
        yc = float(tracks[0].boxes[0, 3])
    else:
        crosser = _crosser(sc, rng, colours[0])
        tracks = [crosser, _stander(sc, rng, colours[1], crosser), _walker(sc, colours[2]),
                  *_bystanders(sc, colours[3:6])]
        yc = float(crosser.boxes[0, 3])
    plan = ClipPlan(clip=clip, index=index, n_frames=config.frames, size=(config.width, config.height), seed=config.seed,
                    zebra_y=yc if zebra else None,
                    video_attributes={"time_of_day": str(rng.choice(["daytime", "afternoon"])),
                                      "weather": str(rng.choice(["clear", "cloudy"])), "location": "street"},
                    tracks=tracks)
    _label_occlusion(plan)
    return plan


def _depth_order(boxes: list[tuple[int, np.ndarray]]) -> list[tuple[int, np.ndarray]]:
    """Far to near (drawing order): by the box's bottom row, then by track index."""
    return sorted(boxes, key=lambda item: (int(item[1][3]), item[0]))


def _label_occlusion(plan: ClipPlan) -> None:
    """JAAD's occlusion labels from the geometry: ``part`` 25-75 % covered by nearer figures, ``full`` above."""
    at = [dict(zip(tr.frames.tolist(), tr.boxes)) for tr in plan.tracks]
    for k, tr in enumerate(plan.tracks):
        tr.occlusion = []
        for f, box in zip(tr.frames.tolist(), tr.boxes):
            order = _depth_order([(j, a[f]) for j, a in enumerate(at) if f in a])
            nearer = [b for j, b in order[[j for j, _ in order].index(k) + 1:]]
            mask = np.zeros((box[3] - box[1], box[2] - box[0]), bool)
            for b in nearer:
                mask[max(b[1] - box[1], 0): max(b[3] - box[1], 0), max(b[0] - box[0], 0): max(b[2] - box[0], 0)] = True
            covered = mask.mean() if mask.size else 0.0
            tr.occlusion.append("full" if covered > 0.75 else "part" if covered >= 0.25 else "none")


def render_background(plan: ClipPlan) -> np.ndarray:
    """The clip's static street, BGR uint8 (height, width, 3)."""
    w, h = plan.size
    street = Street(w, h)
    rng = np.random.default_rng([plan.seed, plan.index, 1])
    img = np.empty((h, w, 3), np.uint8)
    hz = int(street.horizon)
    cloudy = plan.video_attributes["weather"] == "cloudy"
    top, bottom = np.array((190, 185, 180) if cloudy else (215, 165, 120)), np.array((215, 212, 210))
    img[:hz] = (top + (bottom - top) * np.linspace(0, 1, hz)[:, None]).astype(np.uint8)[:, None, :]
    img[hz:] = (150, 152, 158)
    x = 0
    while x < w:  # buildings along both sides, with rows of windows
        bw = int(w * rng.uniform(0.06, 0.14))
        if abs(x + bw / 2 - w / 2) > 0.12 * w:
            y_top = int(h * rng.uniform(0.05, 0.3))
            colour = tuple(int(c) for c in rng.integers(70, 170, 3))
            cv2.rectangle(img, (x, y_top), (x + bw - 2, hz + int(0.02 * h)), colour, -1)
            step = max(h // 30, 4)
            for wy in range(y_top + step, hz - step, 2 * step):
                for wx in range(x + step // 2, x + bw - step, 2 * step):
                    cv2.rectangle(img, (wx, wy), (wx + step - 1, wy + step - 1), (60, 50, 40), -1)
        x += bw
    half = street.road_half_width(h)
    road = np.array([[w / 2 - 2, hz], [w / 2 + 2, hz], [w / 2 + half, h], [w / 2 - half, h]], np.int32)
    cv2.fillConvexPoly(img, road, (78, 80, 84))
    for frac in np.arange(0.0, 1.0, 0.08):  # dashed centre line
        y1, y2 = hz + (h - hz) * frac ** 1.5, hz + (h - hz) * (frac + 0.04) ** 1.5
        cv2.line(img, (w // 2, int(y1)), (w // 2, int(y2)), (220, 220, 220), max(1, int(0.004 * w * frac)))
    if plan.zebra_y is not None:
        y1, y2 = plan.zebra_y - 0.035 * h, plan.zebra_y + 0.01 * h
        left, right = street.road_edges(y2)
        stripe = (right - left) / 15
        for i in range(0, 15, 2):
            cv2.rectangle(img, (int(left + i * stripe), int(y1)), (int(left + (i + 1) * stripe), int(y2)), (225, 225, 225), -1)
    coarse = rng.normal(0, 1, (max(h // 16, 2), max(w // 16, 2), 1)).astype(np.float32)
    texture = 9 * cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)[..., None]
    grain = rng.normal(0, 3, (h, w, 1)).astype(np.float32)
    return np.clip(img + texture + grain, 0, 255).astype(np.uint8)


def draw_figure(img: np.ndarray, box, colour, *, walking: bool, step: int) -> None:
    """A person filling ``box`` = ``[x1, y1, x2, y2)`` of ``img`` (BGR, drawn in place, nothing outside the box)."""
    x1, y1, x2, y2 = (int(v) for v in box)
    roi = img[max(y1, 0):y2, max(x1, 0):x2]
    bh, bw = roi.shape[:2]
    if bh < 4 or bw < 2:  # too small for limbs: a block of the figure's colour
        roi[:] = colour
        return
    arm = tuple(int(c * 0.75) for c in colour)
    cv2.rectangle(roi, (0, int(0.22 * bh)), (bw - 1, int(0.55 * bh)), arm, -1)
    cv2.rectangle(roi, (int(0.14 * bw), int(0.18 * bh)), (int(0.86 * bw), int(0.6 * bh)), colour, -1)
    r = max(int(min(0.09 * bh, 0.45 * bw)), 1)
    cv2.circle(roi, (bw // 2, r), r, SKIN, -1)
    swing = 0.3 * bw * np.sin(2 * np.pi * step / 16) if walking else 0.0
    hip_y, cx, half = int(0.58 * bh), bw / 2, max(0.12 * bw, 1)
    for sign in (-1, 1):
        foot = cx + sign * (0.12 * bw + swing)
        hip = cx + sign * half
        leg = np.array([[hip - half, hip_y], [hip + half, hip_y], [foot + half, bh], [foot - half, bh]], np.int32)
        cv2.fillConvexPoly(roi, leg, LEGS)


def render_frame(plan: ClipPlan, frame: int, background: np.ndarray) -> np.ndarray:
    """Frame ``frame`` of the clip (BGR), figures drawn far to near."""
    img = background.copy()
    items = []
    for tr in plan.tracks:
        i = np.searchsorted(tr.frames, frame)
        if i < len(tr.frames) and tr.frames[i] == frame:
            items.append((tr, i))
    for tr, i in sorted(items, key=lambda item: (int(item[0].boxes[item[1]][3]), plan.tracks.index(item[0]))):
        if tr.label == GROUP_LABEL:
            x1, y1, x2, y2 = tr.boxes[i]
            third = (x2 - x1) // 3
            for k in range(3):
                draw_figure(img, (x1 + k * third, y1 + 2 * k, x1 + (k + 1) * third, y2), tr.colour, walking=False, step=0)
        else:
            draw_figure(img, tr.boxes[i], tr.colour, walking=bool(tr.walking[i]), step=frame)
            if tr.signal is not None and tr.signal[i]:
                x1, y1, x2, y2 = sign_area(tr.boxes[i])
                img[max(y1, 0) : y2, max(x1, 0) : x2] = SIGNAL_COLOUR
    return img


def sign_area(box) -> tuple[int, int, int, int]:
    """The raised sign of a figure whose box is ``(x1, y1, x2, y2)``: the top quarter of the box."""
    x1, y1, x2, y2 = (int(v) for v in box)
    return x1, y1, x2, y1 + max((y2 - y1) // 4, 1)


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    el = ET.SubElement(parent, tag, dict(sorted(attrib.items())))
    el.text = text
    return el


def _main_xml(plan: ClipPlan) -> ET.Element:
    """``annotations/<clip>.xml``: the CVAT dump with meta/task and one track per person."""
    root = ET.Element("annotations")
    _sub(root, "version", "1.1")
    task = _sub(_sub(root, "meta"), "task")
    for tag, text in (("id", str(plan.index + 1)), ("name", plan.clip), ("size", str(plan.n_frames)),
                      ("mode", "interpolation"), ("overlap", "5"), ("bugtracker", None), ("flipped", "False"),
                      ("created", STAMP), ("updated", STAMP), ("source", f"data/{plan.clip}.mp4")):
        _sub(task, tag, text)
    labels = _sub(task, "labels")
    for name, specs in LABEL_SPECS.items():
        label = _sub(labels, "label")
        _sub(label, "name", name)
        attrs = _sub(label, "attributes")
        for spec in specs:
            _sub(attrs, "attribute", spec)
    segment = _sub(_sub(task, "segments"), "segment")
    for tag, text in (("id", "1"), ("start", "0"), ("stop", str(plan.n_frames - 1)), ("url", "")):
        _sub(segment, tag, text)
    owner = _sub(task, "owner")
    _sub(owner, "username", "ptinet-sample")
    _sub(owner, "email", "")
    size = _sub(task, "original_size")
    _sub(size, "width", str(plan.size[0]))
    _sub(size, "height", str(plan.size[1]))
    video = _sub(task, "video_attributes")
    for key in ("time_of_day", "weather", "location"):
        _sub(video, key, plan.video_attributes[key])
    _sub(root.find("meta"), "dumped", STAMP)
    for tr in plan.tracks:
        track = _sub(root, "track", label=tr.label)
        for i, f in enumerate(tr.frames.tolist()):
            x1, y1, x2, y2 = (f"{float(v):.1f}" for v in tr.boxes[i])
            box = _sub(track, "box", frame=str(f), keyframe="1", occluded="0" if tr.occlusion[i] == "none" else "1",
                       outside="0", xtl=x1, ytl=y1, xbr=x2, ybr=y2)
            values = [("id", tr.ped_id), ("old_id", tr.old_id)]
            if tr.label == BEHAVIOURAL_LABEL:
                values += [("look", "looking" if tr.looking[i] else "not-looking"), ("reaction", "__undefined__"),
                           ("action", "walking" if tr.walking[i] else "standing"),
                           ("cross", "crossing" if tr.crossing[i] else "not-crossing"),
                           ("hand_gesture", "__undefined__"), ("occlusion", tr.occlusion[i]), ("nod", "__undefined__")]
            else:
                values.append(("occlusion", tr.occlusion[i]))
            for name, text in values:
                ET.SubElement(box, "attribute", {"name": name}).text = text
    return root


def _attributes_xml(plan: ClipPlan) -> ET.Element:
    root = ET.Element("ped_attributes")
    for tr in plan.tracks:
        if tr.label == BEHAVIOURAL_LABEL:
            _sub(root, "pedestrian", id=tr.ped_id, old_id=tr.old_id, **tr.attributes)
    return root


def _traffic_xml(plan: ClipPlan) -> ET.Element:
    root = ET.Element("traffic_scene")
    _sub(root, "road_type", "street")
    crossing = "1" if plan.zebra_y is not None else "0"
    for f in range(plan.n_frames):
        _sub(root, "frame", id=str(f), ped_crossing=crossing, ped_sign="0", stop_sign="0", traffic_light="n/a")
    return root


def _vehicle_xml(plan: ClipPlan) -> ET.Element:
    root = ET.Element("vehicle_info")
    for f in range(plan.n_frames):  # the camera does not move: the car is stopped throughout
        _sub(root, "frame", id=str(f), action="stopped")
    return root


def _appearance_xml(plan: ClipPlan) -> ET.Element:
    root = ET.Element("pedestrian_appearance")
    for tr in plan.tracks:
        if tr.label == GROUP_LABEL:
            continue
        light = sum(tr.colour) / 3 > 120
        flags = dict.fromkeys(APPEARANCE_FLAGS, "0")
        flags.update({f"pose_{tr.pose}": "1", "clothes_upper_light" if light else "clothes_upper_dark": "1",
                      "clothes_lower_dark": "1"})
        track = _sub(root, "track", id=tr.ped_id, label=tr.label, old_id=tr.old_id)
        for f in tr.frames.tolist():
            _sub(track, "box", frame=str(f), **flags)
    return root


XML_WRITERS = {
    "annotations": _main_xml,
    "annotations_attributes": _attributes_xml,
    "annotations_traffic": _traffic_xml,
    "annotations_vehicle": _vehicle_xml,
    "annotations_appearance": _appearance_xml,
}


def write_video(path: Path, plan: ClipPlan) -> None:
    """Render every frame of ``plan`` into an mp4v MP4 at 30 fps, via a temporary name."""
    with atomic_path(path, suffix=".tmp.mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, plan.size)
        if not writer.isOpened():
            raise OSError(f"{path}: OpenCV cannot open an mp4v video writer (no FFmpeg backend?)")
        background = render_background(plan)
        try:
            for f in range(plan.n_frames):
                writer.write(render_frame(plan, f, background))
        finally:
            writer.release()


def _check_target(out: Path) -> dict:
    """The previous sample's info when ``out`` holds one; refuse a folder that holds anything else."""
    info_path = out / INFO_FILE
    if info_path.exists():
        try:
            return json.loads(info_path.read_text(encoding="utf-8"))
        except (UnicodeError, ValueError) as e:
            raise ValueError(f"{info_path}: unreadable sample record ({e}); remove the folder or choose another") from None
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out}: folder is not empty and holds no {INFO_FILE}; "
                         "the sample is written only into an empty folder or over an earlier sample")
    return {}


def write_sample(config: SampleConfig) -> Path:
    """Write the sample dataset into ``config.out`` (the JAAD root) and return that root."""
    out = Path(config.out)
    previous = _check_target(out)
    manifest = data_manifest.load("jaad")
    clips = pick_clips(manifest, config.clips)
    written: list[str] = []
    summary = []
    for index, clip in enumerate(tqdm(clips, desc="sample clips", unit="clip", disable=None)):
        plan = plan_clip(config, clip, index)
        for folder, pattern in ANNOTATION_DIRS.items():
            rel = Path(folder) / pattern.format(clip=clip)
            write_bytes_atomic(out / rel, ET.tostring(XML_WRITERS[folder](plan), encoding="utf-8"))
            written.append(rel.as_posix())
        video = video_path(out, clip)
        write_video(video, plan)
        written.append(video.relative_to(out).as_posix())
        behavioural = [t for t in plan.tracks if t.label == BEHAVIOURAL_LABEL]
        summary.append({
            "clip": clip, "splits": {s: manifest.split_of(clip, s) for s in (*LIST_SCHEMES, PAIRED_SCHEME)},
            "pedestrians": len(behavioural), "crossing": sum(bool(t.crossing.any()) for t in behavioural),
            "bystanders": sum(t.label == BYSTANDER_LABEL for t in plan.tracks),
            "gaps": sum(bool(np.any(np.diff(t.frames) > 1)) for t in plan.tracks),
        })
    for scheme in LIST_SCHEMES:
        for split in SPLITS:
            rel = Path("split_ids") / scheme / f"{split}.txt"
            listed = [c for c in sorted(clips) if manifest.split_of(c, scheme) == split]
            write_bytes_atomic(out / rel, "".join(f"{c}\n" for c in listed).encode())
            written.append(rel.as_posix())
    for stale in set(previous.get("files", ())) - set(written):
        (out / stale).unlink(missing_ok=True)
    info = {"config": {**asdict(config), "out": None}, "manifest_version": manifest.version,
            "clips": summary, "files": sorted(written)}
    write_bytes_atomic(out / INFO_FILE, json.dumps(info, indent=1, sort_keys=True).encode())
    return out


def describe(root: Path) -> str:
    """A few lines saying what the sample at ``root`` holds (from its ``ptinet_sample.json``)."""
    root = Path(root)
    try:
        info = json.loads((root / INFO_FILE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{root}: no {INFO_FILE}; not a ptinet sample") from None
    c = info["config"]
    lines = [f"sample JAAD dataset at {root}: {len(info['clips'])} clips x {c['frames']} frames at 30 fps, "
             f"{c['width']}x{c['height']}, seed {c['seed']}, {len(info['files'])} files"]
    for row in info["clips"]:
        s = row["splits"]
        lines.append(f"  {row['clip']}  default={s['default']:<5} {PAIRED_SCHEME}={s[PAIRED_SCHEME]:<5} "
                     f"{row['pedestrians']} pedestrians ({row['crossing']} crossing), {row['bystanders']} bystanders, "
                     f"{row['gaps']} track(s) with a gap  JAAD_clips/{row['clip']}.mp4")
    return "\n".join(lines)
