"""Figures: the paper's qualitative window figure (PNG, MP4) and training curves (PNG).

The window figure, as the paper's Fig. 4: a title (method, clip, pedestrian,
current frame, what was observed and predicted), the scene with the observed
past box centres, the current (last observed) box, the true and the predicted
future box centres (lines with dots, a ring and a box at the last step), a key,
and below it the predicted crossing probability per future step on a labelled
0-1 scale with the decision threshold and the time after the current frame.
The scene is the shard's stored frame (240x420, upscaled 3x, boxes scaled from
original pixels) when the shard has frames, else a plain canvas of the
original image's aspect ratio, both :data:`FIGURE_WIDTH` wide. Entry points: :func:`run_render` (a
:class:`RenderConfig`) and :func:`plot_training_curves`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.atomic import atomic_path
from pipeline.device import set_threads
from pipeline.schema import FRAME_HEIGHT, FRAME_WIDTH, open_shard
from pipeline.shard_index import index_shards, read_tracks

from .evaluate import MethodOutput, baseline_methods, checkpoint_method
from .metrics import centres
from model.windows.protocols import PTINET
from model.windows.cut import WindowSpec, Windows, cut_windows, horizon_frames, onset_windows

# RGB colours
CURRENT = (255, 255, 255)
PAST = (60, 170, 255)
TRUTH = (40, 200, 40)
PREDICTED = (230, 60, 40)
BAR = (250, 180, 30)
BAR_ON = (220, 60, 30)
THRESHOLD = (120, 0, 160)
CANVAS = (60, 60, 60)
PAPER = (248, 248, 248)
INK = (20, 20, 20)
GRID = (200, 200, 200)
# Width of the scene in the figure: the stored 240x420 frames are upscaled 3x, a plain canvas of the
# original image size is scaled to it, so that a short prediction is more than a dot.
FIGURE_WIDTH = 3 * FRAME_WIDTH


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
    threshold: float = 0.5  # the crossing decision's, drawn on the probability scale
    threads: int = 0  # torch CPU threads; 0: pipeline.device.DEFAULT_THREADS
    device: str = "auto"  # where the checkpoint runs (pipeline.device.resolve_device)

    def __post_init__(self):
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"threshold must be in (0, 1), got {self.threshold}")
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


def _track(img: np.ndarray, points: np.ndarray, colour, *, spacing: float, radius: int, thick: int,
           ring: bool = True) -> None:
    """A thin line through ``points`` (n, 2) with dots along it and a ring at its end, so that a short
    track still reads as a track (and its end as where it ends), not as one dot."""
    if len(points) == 0:
        return
    pts = np.round(points).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [pts], False, colour, max(1, thick // 2), lineType=cv2.LINE_AA)
    _dotted(img, points, colour, spacing=spacing, radius=radius)
    if ring:
        cv2.circle(img, tuple(int(v) for v in pts[-1, 0]), radius * 3, colour, max(1, thick), lineType=cv2.LINE_AA)


def _box(img, box, colour, thickness):
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    cv2.rectangle(img, (x1, y1), (x2, y2), colour, thickness, lineType=cv2.LINE_AA)


def draw_window(canvas: np.ndarray, *, current_box: np.ndarray, true_future: np.ndarray | None,
                pred_future: np.ndarray, scale: tuple[float, float] = (1.0, 1.0), past: np.ndarray | None = None,
                box: np.ndarray | None = None) -> np.ndarray:
    """The scene drawn on a copy of ``canvas`` (H, W, 3) uint8 RGB: the observed past box centres,
    the current box, the true and the predicted future box centres (each a line with dots, a ring
    at its last step) and the last predicted and true future boxes.

    Boxes are (4,) / (n, 4) in original pixels and multiplied by ``scale`` = (sx, sy) to canvas
    pixels. ``box`` (4,) overrides the current box drawn (a video's moving box).
    """
    if canvas.ndim != 3 or canvas.shape[2] != 3 or canvas.dtype != np.uint8:
        raise ValueError(f"canvas must be uint8 (H, W, 3), got {canvas.dtype} {canvas.shape}")
    img = canvas.copy()
    s = np.array([scale[0], scale[1], scale[0], scale[1]], dtype=np.float64)
    h = img.shape[0]
    thick, radius, spacing = max(1, h // 240), max(2, h // 200), max(4.0, h / 60)
    if past is not None:
        _track(img, centres(np.asarray(past) * s), PAST, spacing=spacing, radius=radius, thick=thick, ring=False)
    if true_future is not None:
        _track(img, centres(np.asarray(true_future) * s), TRUTH, spacing=spacing, radius=radius, thick=thick)
        _box(img, np.asarray(true_future)[-1] * s, TRUTH, 1)
    _track(img, centres(np.asarray(pred_future) * s), PREDICTED, spacing=spacing, radius=radius, thick=thick)
    _box(img, np.asarray(pred_future)[-1] * s, PREDICTED, 1)
    _box(img, (np.asarray(current_box if box is None else box) * s), CURRENT, thick)
    return img


def _text(img, text, org, *, scale=0.6, colour=INK, thick=1):
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def _title_strip(width: int, title: str, subtitle: str) -> np.ndarray:
    strip = np.full((58, width, 3), PAPER, np.uint8)
    _text(strip, title, (10, 24), scale=0.7, thick=2)
    _text(strip, subtitle, (10, 48), scale=0.5)
    return strip


def _legend_strip(width: int, *, with_past: bool, with_truth: bool) -> np.ndarray:
    """The key: a swatch per drawn element, in the order they are drawn."""
    strip = np.full((34, width, 3), PAPER, np.uint8)
    items = [("current box (last observed frame)", CURRENT, "box")]
    if with_past:
        items.append(("observed past (box centres)", PAST, "line"))
    if with_truth:
        items.append(("true future (ring: last step; box: last true box)", TRUTH, "line"))
    items.append(("predicted future (ring, box: last step)", PREDICTED, "line"))
    x = 10
    for text, colour, kind in items:
        if kind == "box":
            cv2.rectangle(strip, (x, 9), (x + 14, 25), (0, 0, 0), -1)
            cv2.rectangle(strip, (x + 2, 11), (x + 12, 23), colour, 2)
        else:
            cv2.line(strip, (x, 17), (x + 22, 17), colour, 2, cv2.LINE_AA)
            cv2.circle(strip, (x + 11, 17), 4, colour, -1, cv2.LINE_AA)
        _text(strip, text, (x + 28, 22), scale=0.45)
        x += 36 + cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0] + 18
    return strip


def probability_panel(width: int, prob: np.ndarray, *, fps: float, threshold: float,
                      current_step: int | None = None) -> np.ndarray:
    """Predicted crossing probability per future step as bars on a labelled 0-1 scale, with the
    decision threshold as a labelled dashed line and the time after the current frame below."""
    h, left, right, top, bottom = 150, 56, 16, 24, 34
    panel = np.full((h, width, 3), PAPER, np.uint8)
    y0, y1 = h - bottom, top  # probability 0 and 1
    n = len(prob)
    x_at = np.linspace(left, width - right, n + 1)

    def y_of(p):
        return int(round(y0 - float(p) * (y0 - y1)))

    for p in (0.0, 0.5, 1.0):
        cv2.line(panel, (left - 4, y_of(p)), (width - right, y_of(p)), GRID, 1)
        _text(panel, f"{p:.1f}", (left - 40, y_of(p) + 5), scale=0.45)
    for k, p in enumerate(np.clip(np.nan_to_num(prob), 0.0, 1.0)):
        xa, xb = int(x_at[k]) + 1, max(int(x_at[k + 1]) - 1, int(x_at[k]) + 1)
        cv2.rectangle(panel, (xa, y_of(p)), (xb, y0), BAR_ON if p >= threshold else BAR, -1)
        if current_step == k:
            cv2.rectangle(panel, (xa - 1, y1), (xb + 1, y0), INK, 1)
    yt = y_of(threshold)
    for xa in range(left, width - right, 14):
        cv2.line(panel, (xa, yt), (min(xa + 7, width - right), yt), THRESHOLD, 2)
    _text(panel, f"threshold {threshold:g}", (width - right - 130, yt - 6), scale=0.45, colour=THRESHOLD)
    _text(panel, "P(crossing) per future step (bars at or above the threshold: predicted crossing)", (left, 16),
          scale=0.5)
    for sec in np.arange(0.5, n / fps + 1e-9, 0.5):
        x = int(round(left + (width - right - left) * sec * fps / n))
        cv2.line(panel, (x, y0), (x, y0 + 5), INK, 1)
        _text(panel, f"{sec:.1f} s", (x - 16, y0 + 22), scale=0.45)
    return panel


def compose_figure(scene: np.ndarray, *, title: str, subtitle: str, prob: np.ndarray | None, fps: float,
                   threshold: float, with_past: bool, with_truth: bool, current_step: int | None = None) -> np.ndarray:
    """Title, the scene, the key and (with ``prob``) the probability panel, stacked (RGB uint8)."""
    width = scene.shape[1]
    parts = [_title_strip(width, title, subtitle), scene, _legend_strip(width, with_past=with_past, with_truth=with_truth)]
    if prob is not None:
        parts.append(probability_panel(width, np.asarray(prob, dtype=np.float64), fps=fps, threshold=threshold,
                                       current_step=current_step))
    return np.concatenate(parts, axis=0)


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
    """The method's name in words (``PTINet (best.pt; observable + crop)``, ``constant velocity``) and output."""
    if config.checkpoint is not None:
        method = checkpoint_method(Path(config.checkpoint), samples=0, batch_size=1, seed=0, device=config.device)
        name = f"PTINet ({Path(config.checkpoint).name}; {method.inputs})"
    else:
        (method,) = baseline_methods((config.baseline,))
        name = method.name.replace("_", " ")
    out = method.predict(w)
    if out.boxes is None:
        raise ValueError(f"{method.name} predicts no trajectory; choose a trajectory baseline or a checkpoint")
    return name, out


def busiest_window(shards: Path, *, horizon_s: float = 1.5, split: str = "test", scheme: str = "default",
                   onset: bool = False) -> tuple[str, str, int]:
    """``(clip, ped_id, index)`` for :class:`RenderConfig` of the ``split`` window (ptinet protocol, ``horizon_s``)
    whose box centre moves furthest over observation and future: a figure where something happens. ``onset``:
    among the windows whose future holds the first step (:func:`model.windows.cut.onset_windows`) where there are
    any, so that the figure shows a start the model has to foresee."""
    index = index_shards(shards)
    fps = index.fps()
    spec = WindowSpec(obs_len=PTINET.obs_len, horizon=horizon_frames(horizon_s, fps), stride=PTINET.stride,
                      drop_crossing_in_obs=PTINET.drop_crossing_in_obs, behavioural_only=PTINET.behavioural_only)
    w = cut_windows(read_tracks(index), spec, scheme=scheme, split=split)
    if not len(w):
        raise ValueError(f"{shards}: no {split} window of {horizon_s} s to draw")
    centres = (w.future_boxes[:, -1, :2] + w.future_boxes[:, -1, 2:]) / 2 - (w.obs_boxes[:, 0, :2] + w.obs_boxes[:, 0, 2:]) / 2
    moved = np.hypot(centres[:, 0], centres[:, 1])
    starts = onset_windows(w) if onset else np.zeros(len(w), bool)
    i = int(np.argmax(np.where(starts, moved, -np.inf) if starts.any() else moved))
    everyone = cut_windows(read_tracks(index), spec)  # RenderConfig counts a pedestrian's windows over every split
    same = [j for j in range(len(everyone)) if everyone.clip[j] == w.clip[i] and everyone.ped_id[j] == w.ped_id[i]]
    k = next(n for n, j in enumerate(same) if everyone.first_frame[j] == w.first_frame[i])
    return w.clip[i], w.ped_id[i], k


def _scene_canvas(frame: np.ndarray | None, width: int, height: int) -> tuple[np.ndarray, tuple[float, float]]:
    """The scene's background at :data:`FIGURE_WIDTH` and the scale from original pixels to it: the
    stored frame upscaled, or a plain canvas of the original image's aspect ratio."""
    if frame is not None:
        f = FIGURE_WIDTH / FRAME_WIDTH
        img = cv2.resize(frame, (FIGURE_WIDTH, int(round(FRAME_HEIGHT * f))), interpolation=cv2.INTER_CUBIC)
        return img, (FRAME_WIDTH / width * f, FRAME_HEIGHT / height * f)
    f = FIGURE_WIDTH / width
    img = np.empty((int(round(height * f)), FIGURE_WIDTH, 3), np.uint8)
    img[:] = CANVAS
    return img, (f, f)


def run_render(config: RenderConfig) -> RenderResult:
    """Draw one window's figure to ``config.out`` (and its video to ``config.video``)."""
    set_threads(config.threads)
    w, m, fps = _select(config)
    name, out = _predict(config, w)
    start, shard = int(w.start[0]), w.shard[0]
    width, height = (int(v) for v in w.image_size[0])
    n = w.future_boxes.shape[1]
    frames = _frames_of(shard, start, m + n)
    on_frames = frames is not None
    first, current = int(w.first_frame[0]), int(w.first_frame[0]) + m - 1
    title = f"{name}: clip {w.clip[0]}, pedestrian {w.ped_id[0]}, current frame {current}"
    subtitle = (f"observed frames {first}-{current} ({m} at {fps:g} fps), predicted the next {n} ({n / fps:.1f} s); "
                + ("on the stored frame" if on_frames else "on a plain canvas (the shard has no frames)"))
    prob = out.crossing_prob[0] if out.crossing_prob is not None else None
    kw = dict(current_box=w.obs_boxes[0, -1], true_future=w.future_boxes[0], pred_future=out.boxes[0],
              past=w.obs_boxes[0])
    figure = dict(title=title, subtitle=subtitle, prob=prob, fps=fps, threshold=config.threshold, with_past=True,
                  with_truth=True)

    def frame_at(t: int) -> tuple[np.ndarray, tuple[float, float]]:
        return _scene_canvas(frames[t] if on_frames and t < len(frames) else None, width, height)

    canvas, scale = frame_at(m - 1)
    write_png(config.out, compose_figure(draw_window(canvas, scale=scale, **kw), **figure))
    if config.video is not None:
        boxes = np.concatenate([w.obs_boxes[0], w.future_boxes[0]])
        images = []
        for t in range(m + n):
            canvas, scale = frame_at(t)
            scene = draw_window(canvas, scale=scale, box=boxes[t], **kw)
            # the title follows the frame shown: observed up to the current frame, then predicted
            now = (f"frame {first + t}, observed ({t + 1} of {m})" if t < m else
                   f"frame {first + t}, predicted step {t - m + 1} of {n} ({(t - m + 1) / fps:.2f} s ahead)")
            images.append(compose_figure(scene, current_step=t - m if t >= m else None,
                                         **{**figure, "title": f"{name}: clip {w.clip[0]}, pedestrian {w.ped_id[0]}, {now}"}))
        write_mp4(config.video, images, fps=fps)
    return RenderResult(png=Path(config.out), video=config.video, clip=w.clip[0], ped_id=w.ped_id[0],
                        first_frame=first, on_frames=on_frames, method=name)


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


def epoch_ticks(epochs: list[int], most: int = 12) -> list[int]:
    """Every epoch as a tick when there are at most ``most``, else [] (matplotlib's integer ticks)."""
    return list(epochs) if len(epochs) <= most else []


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
        epochs = sorted({int(r["epoch"]) for r in rows})
        ticks = epoch_ticks(epochs)
        if ticks:
            ax.set_xticks(ticks)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlim(epochs[0] - 0.5, epochs[-1] + 0.5)  # one epoch gets a unit-wide axis, not 0.945-1.05
        ax.legend(fontsize=8)
    _save_figure(fig, out)
    return [k for _, ks in panels for k in ks]


def _save_figure(fig, out: Path) -> None:
    """Lay out, write atomically as the PNG ``out``, and close a matplotlib figure."""
    from matplotlib import pyplot as plt

    fig.tight_layout()
    try:
        with _image_temporary(out) as tmp:
            fig.savefig(tmp, dpi=100)
    finally:
        plt.close(fig)


def plot_calibration(report: Path, out: Path, *, method: str | None = None) -> list[str]:
    """The reliability diagram of ``method`` (default: the report's checkpoint) from a ``ptinet evaluate``
    JSON ``report`` to the PNG ``out``: per window set, the observed crossing frequency against the mean
    predicted probability in each of the 15 equal-width bins (the diagonal is calibrated), with the bins'
    window counts below and ECE, Brier and F1 at 0.5 in the title. Returns the window sets drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    report = Path(report)
    try:
        data = json.loads(report.read_text(encoding="utf-8"))
        results = data["results"]
    except FileNotFoundError:
        raise ValueError(f"{report}: no such evaluation report") from None
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{report}: not a `ptinet evaluate --json` report ({type(e).__name__}: {e})") from None
    if method is None:
        method = next((r["method"] for r in results if r["source"] == "checkpoint"), None)
        if method is None:
            raise ValueError(f"{report}: no checkpoint was scored; name a baseline with --method")
    rows = [r for r in results if r["method"] == method and r["decoding"] == "deterministic" and r["intention"]]
    if not rows:
        scored = sorted({r["method"] for r in results if r["intention"]})
        raise ValueError(f"{report}: no crossing scores of {method!r} (scored: {', '.join(scored) or 'none'})")
    if any("reliability" not in r["intention"]["per_window"] for r in rows):
        raise ValueError(f"{report}: written before reports held reliability bins; evaluate again")
    fig, axes = plt.subplots(2, len(rows), figsize=(4 * len(rows), 5.6), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1]}, sharex=True)
    for (top, bottom), r in zip(axes.T, rows):
        w = r["intention"]["per_window"]
        rel = w["reliability"]
        edges = np.asarray(rel["edges"])
        centres, width = (edges[:-1] + edges[1:]) / 2, edges[1] - edges[0]
        observed = np.array([np.nan if v is None else v for v in rel["observed"]], float)
        predicted = np.array([np.nan if v is None else v for v in rel["predicted"]], float)
        top.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
        top.bar(centres, np.nan_to_num(observed), width=width * 0.9, color="#4c72b0", alpha=0.35, label="observed")
        top.plot(predicted, observed, marker="o", ms=4, color="#c44e52", label="observed at mean predicted")
        top.set(xlim=(0, 1), ylim=(0, 1), ylabel="observed crossing frequency",
                title=f"{r['window_set']}: ECE {w['ece']:.3f}, Brier {w['brier']:.3f}, F1@0.5 {w['f1_at_0.5']:.2f}")
        top.title.set_fontsize(9)
        top.legend(fontsize=7, loc="upper left")
        bottom.bar(centres, rel["count"], width=width * 0.9, color="0.4")
        bottom.set(xlabel="predicted crossing probability (window)", ylabel="windows")
    fig.suptitle(f"{method} ({rows[0].get('inputs', '-')}), {data['protocol']['name']} protocol, "
                 f"{data['data']['split']} split", fontsize=10)
    _save_figure(fig, out)
    return [r["window_set"] for r in rows]

