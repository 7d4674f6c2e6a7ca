"""Predictions of a trained PTINet on windows, in pixels: what the evaluator calls.

``predict_windows(model, config, windows, horizon=n)`` runs the deterministic
prediction (every VAE latent at its posterior mean) and, with ``samples=K``,
K more passes with latents drawn from the posterior (for best-of-K metrics),
seeded so that the same call gives the same samples; a model without a VAE gets no sampled pass. A model that reads
frames or flow runs at most :data:`MEDIA_BATCH` windows per forward pass.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np
import torch

from model.windows.dataset import WindowDataset, require_media, window_loader
from model.windows.cut import Windows

# Fewest rows a forward pass runs on the CPU. With fewer, the BLAS and oneDNN take other kernels whose
# float32 rounding differs in the last bits (up to ~1e-4 px after 45 steps on this project's machines);
# from 6 rows on, a window's output was the same bits whatever else its batch held. So a smaller batch
# is padded (its last row repeated) and the extra rows are dropped: predict_windows and the online
# predictor (model/serving/online.py) then agree on a window exactly, however they batch it.
MIN_ROWS = 8

# Windows per forward pass when the model reads frames or flow: 16 frames of 240x420 through a
# ResNet-50 take ~1 GB of activations per window even without gradients; results do not depend on it.
MEDIA_BATCH = 4


@dataclass
class Prediction:
    """``boxes`` (N, n, 4) float64 pixels [x1, y1, x2, y2]; ``crossing_prob`` (N, n) float64 and its
    ``crossing_logit`` (N, n); ``sampled_boxes`` (K, N, n, 4) float64 pixels or None when ``samples == 0``."""

    boxes: np.ndarray
    crossing_prob: np.ndarray
    sampled_boxes: np.ndarray | None = None
    crossing_logit: np.ndarray | None = None


def batch_to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def array_batch(windows: Windows, rows: slice) -> dict:
    """The annotation arrays of ``windows[rows]`` as the tensors a :class:`model.windows.dataset.WindowDataset`
    batch holds (no frames or flow), without building one item per window."""
    w = windows
    batch = {"obs_boxes": w.obs_boxes[rows], "future_boxes": w.future_boxes[rows],
             "image_size": w.image_size[rows].astype(np.float32), "obs_crossing": w.obs_crossing[rows].astype(np.int64),
             "future_crossing": w.future_crossing[rows].astype(np.int64), "attributes": w.attributes[rows],
             **{g: a[rows] for g, a in w.groups.items()}}
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in batch.items()}


def batches(model, windows: Windows, *, batch_size: int, workers: int = 0) -> Iterator[tuple[np.ndarray, dict]]:
    """``windows`` in order as ``(index, batch)``: the windows' positions (B,) and their arrays on the
    model's device, at most :data:`MEDIA_BATCH` windows a batch when the model reads frames or flow."""
    cfg = model.config
    device = next(model.parameters()).device
    if not (cfg.use_frames or cfg.use_flow or cfg.use_crop or cfg.use_flow_stats):
        # every array is in memory: slices, not a DataLoader's items
        for s in range(0, len(windows), batch_size):
            yield np.arange(s, min(s + batch_size, len(windows))), batch_to(array_batch(windows, slice(s, s + batch_size)), device)
        return
    if cfg.use_frames or cfg.use_flow:
        batch_size = min(batch_size, MEDIA_BATCH)
    data = WindowDataset(windows, frames=cfg.use_frames, flow=cfg.use_flow, crop=cfg.use_crop,
                         flow_stats=cfg.use_flow_stats)
    try:
        for batch in window_loader(data, batch_size=batch_size, shuffle=False, workers=workers):
            yield batch["index"].numpy(), batch_to(batch, device)
    finally:
        data.close()


def padded(batch: dict, rows: int = MIN_ROWS) -> tuple[dict, int]:
    """``batch`` with at least ``rows`` rows (its last row repeated; see :data:`MIN_ROWS`), and how many
    rows it had: outputs ``[:n]`` are the batch's own."""
    n = len(batch["obs_boxes"])
    if n >= rows or n == 0:
        return batch, n
    return {k: torch.cat([v, v[-1:].expand(rows - n, *v.shape[1:])]) for k, v in batch.items()}, n


def sampled_passes(model, samples: int) -> int:
    """How many of ``samples`` sampled passes ``model`` gets: all with a VAE or a future latent, none without."""
    return samples if model.config.stochastic else 0


@torch.no_grad()
def predict_windows(model, config, windows: Windows, *, horizon: int, samples: int = 0, batch_size: int = 256,
                    seed: int = 0) -> Prediction:
    """Predict ``horizon`` future steps for every window (``config``: the run's ``TrainConfig``).

    A model without a VAE or a future latent draws nothing, so its sampled passes would all equal the deterministic one:
    it gets none whatever ``samples`` says (``sampled_boxes`` None); see :func:`sampled_passes`."""
    if horizon < 1:
        raise ValueError(f"predict_windows: horizon must be >= 1, got {horizon}")
    if samples < 0:
        raise ValueError(f"predict_windows: samples must be >= 0, got {samples}")
    cfg = model.config
    samples = sampled_passes(model, samples)
    for name in ("frames", "flow", "crop", "flow_stats"):
        if getattr(cfg, f"use_{name}") and len(windows):
            require_media(windows.headers.values(), name)
    n = len(windows)
    boxes = np.zeros((n, horizon, 4))
    prob, logit = np.zeros((n, horizon)), np.zeros((n, horizon))
    sampled = np.zeros((samples, n, horizon, 4)) if samples else None
    if n == 0:
        return Prediction(boxes, prob, sampled, logit)
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    devices = [device.index] if device.type == "cuda" else []
    try:
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(seed)
            for idx, batch in batches(model, windows, batch_size=batch_size, workers=getattr(config, "workers", 0)):
                batch, rows = padded(batch)
                media = model.media_features(batch)  # frames/flow features: once per batch, not once per sample
                out = model(batch, horizon=horizon, sample=False, media=media)
                boxes[idx] = out["boxes"][:rows].double().cpu().numpy()
                logit[idx] = out["cross_logit"][:rows].double().cpu().numpy()
                prob[idx] = torch.sigmoid(out["cross_logit"][:rows]).double().cpu().numpy()
                for k in range(samples):
                    sampled[k, idx] = model(batch, horizon=horizon, sample=True,
                                            media=media)["boxes"][:rows].double().cpu().numpy()
    finally:
        model.train(was_training)
    return Prediction(boxes, prob, sampled, logit)
