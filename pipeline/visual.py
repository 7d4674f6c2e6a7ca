"""Stage 3, ``ptinet-prep visual``: compact visual inputs the lean encoders read, into the shards.

The frames (240x420x3 per frame) and flow (2x240x420) are what the paper's
encoders read, and on a CPU they cost seconds a window. This stage reduces
them, once and offline, to what a window needs at the size the lean encoders
use (:mod:`pipeline.schema` gives names, dtypes, shapes and units):

* ``crop`` (T, 32, 32, 3) uint8: the pedestrian-centred square of side
  ``CROP_CONTEXT`` box heights around the box centre, from the shard's frames
  (what the pedestrian looks like and does: pose, a raised hand, a signal);
* ``flow_stats`` (T, 12) float32, when the shard has flow: mean flow (dx, dy)
  over the image's four quadrants (the ego-motion that dominates box motion in
  a dashcam: a turn moves every quadrant alike, driving forward spreads them),
  inside the box, and in the ring around it (the pedestrian against the
  background).

The unit of work is one shard; a shard whose ``visual_meta`` equals this run's
is skipped (extract writes shards without visual inputs and flow drops them,
so a shard with them is up to date). Each shard is rebuilt whole at a
temporary name (:func:`pipeline.schema.write_visual`). A run holds
``<out>/.ptinet/visual.lock`` (``visual.partKofN.lock`` for ``part``: shard i
of the sorted shards when ``i % N == K - 1``) and excludes extract
and flow runs on the folder.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from . import schema
from .resume import check_part, part_of, stage_lock

STAGE = "visual"
VISUAL_VERSION = 1  # bump when what a crop or a flow statistic means changes


@dataclass(frozen=True)
class VisualConfig:
    """What ``ptinet-prep visual`` does: every shard with frames under ``out`` (``part=(K, N)``: its share)."""

    out: Path = Path("shards")
    part: tuple[int, int] = (1, 1)
    progress: bool = True

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "part", check_part(self.part))


@dataclass(frozen=True)
class VisualResult:
    written: int = 0
    skipped: int = 0
    without_frames: int = 0
    without_flow: int = 0
    failures: tuple[tuple[str, str], ...] = ()

    @property
    def ok(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        lines = [f"visual: {self.written} shards written, {self.skipped} already done"]
        if self.without_frames:
            lines.append(f"{self.without_frames} shards have no frames (no crop); run extract with videos")
        if self.without_flow:
            lines.append(f"{self.without_flow} shards have no flow (no flow_stats); run `ptinet-prep flow` first")
        lines += [f"failed: {unit}: {reason}" for unit, reason in self.failures]
        return "\n".join(lines)


def frame_boxes(boxes: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Boxes (T, 4) in original-image pixels -> pixels of the stored 240x420 frames."""
    w, h = image_size
    return boxes.astype(np.float64) * np.array([schema.FRAME_WIDTH / w, schema.FRAME_HEIGHT / h] * 2)


def crop_square(box) -> tuple[int, int, int]:
    """(left, top, side) in pixels of the square a crop is cut from: side ``CROP_CONTEXT`` x the box's
    height, centred on the box ``(x1, y1, x2, y2)``."""
    x1, y1, x2, y2 = box
    side = max(int(round(schema.CROP_CONTEXT * (y2 - y1))), 2)
    return int(round((x1 + x2) / 2)) - side // 2, int(round((y1 + y2) / 2)) - side // 2, side


def crop_frames(frames: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Frames (T, 240, 420, 3) uint8 and boxes (T, 4) in frame pixels -> crops (T, 32, 32, 3) uint8.

    Each crop is the square of side ``CROP_CONTEXT`` x box height centred on the box, zero where it
    leaves the frame, resized with area averaging."""
    out = np.zeros((len(frames), schema.CROP_SIZE, schema.CROP_SIZE, 3), np.uint8)
    for t, (frame, box) in enumerate(zip(frames, boxes)):
        a, b, side = crop_square(box)
        square = np.zeros((side, side, 3), np.uint8)
        fx1, fy1 = max(a, 0), max(b, 0)
        fx2, fy2 = min(a + side, frame.shape[1]), min(b + side, frame.shape[0])
        if fx2 > fx1 and fy2 > fy1:
            square[fy1 - b : fy2 - b, fx1 - a : fx2 - a] = frame[fy1:fy2, fx1:fx2]
        out[t] = cv2.resize(square, (schema.CROP_SIZE, schema.CROP_SIZE), interpolation=cv2.INTER_AREA)
    return out


def _mean(region: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, float]:
    """(dx, dy) mean of flow ``region`` (2, h, w), over ``mask`` (h, w) when given; 0 when empty."""
    if mask is not None:
        if not mask.any():
            return 0.0, 0.0
        return float(region[0][mask].mean()), float(region[1][mask].mean())
    if region.shape[1] == 0 or region.shape[2] == 0:
        return 0.0, 0.0
    return float(region[0].mean()), float(region[1].mean())


def flow_statistics(flow: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Flow (T, 2, 240, 420) pixels and boxes (T, 4) in frame pixels -> (T, 12) float32 in
    :data:`pipeline.schema.FLOW_STATS_COLUMNS` order (quadrants, box, ring)."""
    h, w = flow.shape[2:]
    out = np.zeros((len(flow), len(schema.FLOW_STATS_COLUMNS)), np.float32)
    for t, (f, (x1, y1, x2, y2)) in enumerate(zip(flow, boxes)):
        row = []
        for top, left in ((0, 0), (0, w // 2), (h // 2, 0), (h // 2, w // 2)):
            row += _mean(f[:, top : top + h // 2, left : left + w // 2])
        bx1, by1 = int(np.clip(np.floor(x1), 0, w)), int(np.clip(np.floor(y1), 0, h))
        bx2, by2 = int(np.clip(np.ceil(x2), 0, w)), int(np.clip(np.ceil(y2), 0, h))
        row += _mean(f[:, by1:by2, bx1:bx2])
        gw, gh = (schema.CROP_CONTEXT - 1) / 2 * (x2 - x1), (schema.CROP_CONTEXT - 1) / 2 * (y2 - y1)
        ox1, oy1 = int(np.clip(np.floor(x1 - gw), 0, w)), int(np.clip(np.floor(y1 - gh), 0, h))
        ox2, oy2 = int(np.clip(np.ceil(x2 + gw), 0, w)), int(np.clip(np.ceil(y2 + gh), 0, h))
        ring = np.ones((oy2 - oy1, ox2 - ox1), bool)
        ring[by1 - oy1 : by2 - oy1, bx1 - ox1 : bx2 - ox1] = False
        row += _mean(f[:, oy1:oy2, ox1:ox2], ring)
        out[t] = row
    return out


def visual_meta(has_flow: bool) -> dict:
    """What made a shard's visual inputs; a shard whose ``visual_meta`` equals this is up to date."""
    return {"version": VISUAL_VERSION, "crop_size": schema.CROP_SIZE, "crop_context": schema.CROP_CONTEXT,
            "crop_compression": None,
            "flow_stats_columns": list(schema.FLOW_STATS_COLUMNS) if has_flow else []}


def _one_shard(path: Path) -> str:
    """Write one shard's visual inputs; returns ``written``, ``skipped`` or ``no frames``."""
    with schema.open_shard(path) as f:
        if "frames" not in f:
            return "no frames"
        has_flow = "flow" in f
        meta = visual_meta(has_flow)
        if json.loads(f.attrs.get("visual_meta", "null") or "null") == meta:
            return "skipped"
        boxes = frame_boxes(f["boxes"][()], (int(f.attrs["image_width"]), int(f.attrs["image_height"])))
        crop = crop_frames(f["frames"][()], boxes)
        stats = flow_statistics(schema.read_flow(f), boxes) if has_flow else None
    schema.write_visual(path, crop=crop, flow_stats=stats, meta=meta)
    return "written"


def run_visual(config: VisualConfig) -> VisualResult:
    """Write ``crop`` (and ``flow_stats`` where there is flow) into every shard with frames under
    ``config.out``; a shard that fails is reported and the others go on. Raises
    :class:`pipeline.resume.StageBusy` when another visual, extract or flow run holds the folder."""
    out = config.out
    if not out.is_dir():
        raise ValueError(f"{out}: no such shard folder; run `ptinet-prep extract` first")
    counts = {"written": 0, "skipped": 0, "no frames": 0, "no flow": 0}
    failures = []
    with stage_lock(out, STAGE, part=config.part, excludes=("extract", "flow")):
        shards = part_of(schema.list_shards(out), config.part)
        for path in tqdm(shards, desc="visual", unit="shard", disable=not config.progress, file=sys.stderr):
            try:
                status = _one_shard(path)
                if status == "written":
                    with schema.open_shard(path) as f:
                        counts["no flow"] += "flow_stats" not in f
            except (OSError, ValueError, KeyError) as e:
                failures.append((path.relative_to(out).as_posix(), str(e)))
                continue
            counts[status] += 1
    if counts["no frames"] and not (counts["written"] or counts["skipped"] or failures):
        # nothing visual could ever do here: the rule `flow` follows, an error that says why and how
        raise ValueError(f"{out}: none of its {counts['no frames']} shards{'' if config.part == (1, 1) else ' of this part'} "
                         "has frames (annotation-only shards), so there are no crops to write; extract them again "
                         "with the videos present (without --no-frames), then rerun flow and visual")
    return VisualResult(written=counts["written"], skipped=counts["skipped"], without_frames=counts["no frames"],
                        without_flow=counts["no flow"], failures=tuple(failures))
