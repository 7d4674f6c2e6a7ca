"""Figures: the paper's qualitative window figure (PNG, MP4) and training curves (PNG).

The window figure shows the current (last observed) box, the ground-truth and
predicted future box centres as dotted lines in two colours, and along the
bottom a bar per future step whose height is the predicted crossing
probability. It is drawn on the shard's stored frame (240x420, boxes scaled
from original pixels) when the shard has frames, else on a plain canvas of
the original image size. Entry points: :func:`run_render` (a
:class:`RenderConfig`) and :func:`plot_training_curves`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.atomic import atomic_path
from pipeline.schema import FRAME_HEIGHT, FRAME_WIDTH, open_shard
from pipeline.shard_index import index_shards, read_tracks

from .evaluate import MethodOutput, baseline_methods, checkpoint_method
from .metrics import centres
from .protocols import PTINET
from .windows import WindowSpec, Windows, cut_windows, horizon_frames

# RGB colours
CURRENT = (255, 255, 255)
TRUTH = (40, 200, 40)
PREDICTED = (230, 60, 40)
BAR = (250, 180, 30)
CANVAS = (60, 60, 60)


@dataclass(frozen=True)
class RenderConfig:
    """Which window to draw, with what, and where.

    ``checkpoint`` None draws ``baseline``'s trajectory and no crossing bar.
    ``clip`` / ``ped_id`` narrow the windows (``ptinet`` protocol windows of
    ``horizon_s``); ``index`` picks one of those that remain.
    """

    shards: Path
    out: Path
    checkpoint: Path | None = None
    baseline: str = "constant_velocity"
    clip: str | None = None
    ped_id: str | None = None
    index: int = 0
    horizon_s: float = 1.5
    video: Path | None = None

    def __post_init__(self):
        if Path(self.out).suffix.lower() != ".png":
            raise ValueError(f"--out must end in .png, got {self.out}")
        if self.video is not None and Path(self.video).suffix.lower() != ".mp4":
            raise ValueError(f"--video must end in .mp4, got {self.video}")
        if self.index < 0:
            raise ValueError(f"index must be >= 0, got {self.index}")


@dataclass
class RenderResult:
    png: Path
    video: Path | None
    clip: str
    ped_id: str
    first_frame: int
    on_frames: bool
    method: str


def _image_temporary(path: Path):
    """:func:`atomic_path` whose temporary ends as ``path`` does (OpenCV and matplotlib pick the format by it)."""
    return atomic_path(path, suffix=".tmp" + Path(path).suffix)


def write_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB uint8 image (H, W, 3) as PNG, atomically."""
    with _image_temporary(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: OpenCV could not write the PNG")


def _dotted(img: np.ndarray, points: np.ndarray, colour, *, spacing: float, radius: int) -> None:
    """Dots every ``spacing`` pixels along the polyline ``points`` (n, 2)."""
    if len(points) == 0:
        return
    seg = np.diff(points, axis=0)
    length = np.r_[0.0, np.cumsum(np.linalg.norm(seg, axis=1))]
    at = np.arange(0.0, length[-1] + 1e-9, spacing) if length[-1] > 0 else np.zeros(1)
    xs, ys = np.interp(at, length, points[:, 0]), np.interp(at, length, points[:, 1])
    for x, y in zip(xs, ys):
        cv2.circle(img, (int(round(x)), int(round(y))), radius, colour, -1, lineType=cv2.LINE_AA)


def _box(img, box, colour, thickness):
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    cv2.rectangle(img, (x1, y1), (x2, y2), colour, thickness, lineType=cv2.LINE_AA)


def _bar(img: np.ndarray, prob: np.ndarray, *, current_step: int | None = None) -> None:
    """Crossing probability per future step along the bottom: one cell per step, height = probability."""
    h, w = img.shape[:2]
    bar_h = max(12, h // 8)
    top = h - bar_h
    img[top:] = (img[top:].astype(np.float32) * 0.35).astype(np.uint8)
    edges = np.linspace(0, w, len(prob) + 1)
    for k, p in enumerate(np.clip(prob, 0.0, 1.0)):
        x1, x2 = int(edges[k]) + 1, max(int(edges[k + 1]) - 1, int(edges[k]) + 1)
        y = h - 1 - int(round(p * (bar_h - 2)))
        cv2.rectangle(img, (x1, y), (x2, h - 1), BAR, -1)
        if current_step == k:
            cv2.rectangle(img, (x1, top), (x2, h - 1), CURRENT, 1)
    half = h - 1 - (bar_h - 2) // 2
    cv2.line(img, (0, half), (w - 1, half), CURRENT, 1)


def draw_window(canvas: np.ndarray, *, current_box: np.ndarray, true_future: np.ndarray | None,
                pred_future: np.ndarray, crossing_prob: np.ndarray | None, scale: tuple[float, float] = (1.0, 1.0),
                box: np.ndarray | None = None, current_step: int | None = None) -> np.ndarray:
    """The figure drawn on a copy of ``canvas`` (H, W, 3) uint8 RGB.

    Boxes are (4,) / (n, 4) in original pixels and multiplied by ``scale`` =
    (sx, sy) to canvas pixels. ``box`` (4,) overrides the box drawn (a video's
    moving box); ``current_step`` outlines that step's probability cell.
    """
    if canvas.ndim != 3 or canvas.shape[2] != 3 or canvas.dtype != np.uint8:
        raise ValueError(f"canvas must be uint8 (H, W, 3), got {canvas.dtype} {canvas.shape}")
    img = canvas.copy()
    s = np.array([scale[0], scale[1], scale[0], scale[1]], dtype=np.float64)
    h = img.shape[0]
    thick, radius, spacing = max(1, h // 240), max(1, h // 200), max(4.0, h / 60)
    if true_future is not None:
        _dotted(img, centres(np.asarray(true_future) * s), TRUTH, spacing=spacing, radius=radius)
    _dotted(img, centres(np.asarray(pred_future) * s), PREDICTED, spacing=spacing, radius=radius)
    _box(img, (np.asarray(current_box if box is None else box) * s), CURRENT, thick)
    if crossing_prob is not None:
        _bar(img, np.asarray(crossing_prob, dtype=np.float64), current_step=current_step)
    _legend(img, with_bar=crossing_prob is not None)
    return img


def _legend(img: np.ndarray, *, with_bar: bool) -> None:
    """Colour key at the top left; the bar's meaning just above it."""
    h = img.shape[0]
    font = max(0.35, h / 1200)
    step, thick = int(30 * font) + 6, max(1, h // 540)
    for k, (text, colour) in enumerate((("true future", TRUTH), ("predicted", PREDICTED))):
        cv2.putText(img, text, (6, step * (k + 1)), cv2.FONT_HERSHEY_SIMPLEX, font, colour, thick, cv2.LINE_AA)
    if with_bar:
        top = h - max(12, h // 8)
        cv2.putText(img, "P(crossing) per future step", (6, top - 6), cv2.FONT_HERSHEY_SIMPLEX, font, BAR, thick,
                    cv2.LINE_AA)


def _select(config: RenderConfig) -> tuple[Windows, int, float]:
    index = index_shards(config.shards)
    if not len(index):
        raise ValueError(f"{config.shards}: no shards (*.h5) found; run `ptinet-prep extract` first")
    fps = index.fps()
    spec = WindowSpec(obs_len=PTINET.obs_len, horizon=horizon_frames(config.horizon_s, fps), stride=PTINET.stride,
                      drop_crossing_in_obs=PTINET.drop_crossing_in_obs, behavioural_only=PTINET.behavioural_only)
    w = cut_windows(read_tracks(index), spec)
    keep = [i for i in range(len(w)) if (config.clip is None or w.clip[i] == config.clip)
            and (config.ped_id is None or w.ped_id[i] == config.ped_id)]
    if config.index >= len(keep):
        raise ValueError(f"{config.shards}: {len(keep)} window(s) of {config.horizon_s} s match clip={config.clip!r} "
                         f"ped_id={config.ped_id!r}; index {config.index} is out of range")
    return w.subset([keep[config.index]]), spec.obs_len, fps


def _frames_of(shard: str, first: int, count: int) -> np.ndarray | None:
    """Stored frames [first, first + count) of a shard, or None when it has none."""
    with open_shard(Path(shard)) as f:
        if "frames" not in f:
            return None
        stop = min(first + count, f["frames"].shape[0])
        return f["frames"][first:stop]


def _predict(config: RenderConfig, w: Windows) -> tuple[str, MethodOutput]:
    if config.checkpoint is not None:
        method = checkpoint_method(Path(config.checkpoint), samples=0, batch_size=1, seed=0)
    else:
        (method,) = baseline_methods((config.baseline,))
    out = method.predict(w)
    if out.boxes is None:
        raise ValueError(f"{method.name} predicts no trajectory; choose a trajectory baseline or a checkpoint")
    return method.name, out


def run_render(config: RenderConfig) -> RenderResult:
    """Draw one window's figure to ``config.out`` (and its video to ``config.video``)."""
    w, m, fps = _select(config)
    name, out = _predict(config, w)
    start, shard = int(w.start[0]), w.shard[0]
    width, height = (int(v) for v in w.image_size[0])
    n = w.future_boxes.shape[1]
    frames = _frames_of(shard, start, m + n)
    on_frames = frames is not None
    scale = (FRAME_WIDTH / width, FRAME_HEIGHT / height) if on_frames else (1.0, 1.0)
    blank = np.empty((height, width, 3), np.uint8)
    blank[:] = CANVAS
    prob = out.crossing_prob[0] if out.crossing_prob is not None else None
    kw = dict(current_box=w.obs_boxes[0, -1], true_future=w.future_boxes[0], pred_future=out.boxes[0],
              crossing_prob=prob, scale=scale)
    write_png(config.out, draw_window(frames[m - 1] if on_frames else blank, **kw))
    if config.video is not None:
        boxes = np.concatenate([w.obs_boxes[0], w.future_boxes[0]])
        images = [frames[t] if on_frames and t < len(frames) else blank for t in range(m + n)]
        write_mp4(config.video, [draw_window(images[t], box=boxes[t], current_step=t - m if t >= m else None, **kw)
                                 for t in range(m + n)], fps=fps)
    return RenderResult(png=Path(config.out), video=config.video, clip=w.clip[0], ped_id=w.ped_id[0],
                        first_frame=int(w.first_frame[0]), on_frames=on_frames, method=name)


def write_mp4(path: Path, images: list[np.ndarray], *, fps: float) -> None:
    """RGB frames (H, W, 3) as an MP4 (``mp4v``), atomically."""
    if not images:
        raise ValueError(f"{path}: no frames to write")
    h, w = images[0].shape[:2]
    with _image_temporary(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise OSError(f"{path}: OpenCV cannot write MP4 (mp4v) here")
        for img in images:
            writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        writer.release()


CURVE_PANELS = (
    ("loss", ("train_loss", "val_loss")),
    ("displacement (px)", ("val_ade", "val_fde")),
    ("crossing F1", ("val_f1",)),
    ("learning rate", ("lr",)),
)


def plot_training_curves(log: Path, out: Path) -> list[str]:
    """Plot the trainer's ``metrics.jsonl`` (one JSON object per epoch) to the PNG ``out``.

    Returns the keys plotted; panels whose keys are absent are left out.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import MaxNLocator

    log = Path(log)
    try:
        lines = [ln for ln in log.read_text(encoding="utf-8").splitlines() if ln.strip()]
        rows = [json.loads(ln) for ln in lines]
    except FileNotFoundError:
        raise ValueError(f"{log}: no such metrics log") from None
    except UnicodeDecodeError:
        raise ValueError(f"{log}: not JSON lines (not UTF-8 text)") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{log}: not JSON lines ({e})") from None
    if not rows or not all(isinstance(r, dict) and "epoch" in r for r in rows):
        raise ValueError(f"{log}: expected one JSON object with an 'epoch' key per line")
    panels = [(title, [k for k in keys if any(r.get(k) is not None for r in rows)]) for title, keys in CURVE_PANELS]
    panels = [(t, ks) for t, ks in panels if ks]
    if not panels:
        raise ValueError(f"{log}: none of the keys {[k for _, ks in CURVE_PANELS for k in ks]} is present")
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    for ax, (title, keys) in zip(axes[0], panels):
        for k in keys:
            pts = [(r["epoch"], r[k]) for r in rows if r.get(k) is not None]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", ms=3, label=k)
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with _image_temporary(out) as tmp:
            fig.savefig(tmp, dpi=100)
    finally:
        plt.close(fig)
    return [k for _, ks in panels for k in ks]
