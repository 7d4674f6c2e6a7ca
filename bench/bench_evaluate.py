"""Evaluation cost: where the time of ``ptinet evaluate`` goes on annotation-only shards.

Builds ``--tracks`` synthetic annotation-only shards (straight walks of
``--length`` frames over 4 clips per split) and times, fastest of
``--repeat``: cutting the windows of one window set (``load_windows``, all
three splits), each baseline (fit + predict), the pooled metrics of one
method, best-of-20 metrics, and the whole ``run_evaluate`` (both protocols,
every baseline). Run: ``python bench/bench_evaluate.py [--tracks 300]``.
Prints a table; asserts nothing.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path

import click
import numpy as np

from model.evaluation import baselines as B
from model.evaluation import metrics as M
from model.evaluation.evaluate import EvaluateConfig, run_evaluate
from model.windows.protocols import PTINET, window_sets
from model.windows.cut import load_windows
from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def _best(repeat: int, fn) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _write(root: Path, tracks: int, length: int, seed: int) -> list[Path]:
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(tracks):
        split = ("train", "train", "val", "test")[i % 4]
        t = np.arange(length, dtype=np.float32)
        x = rng.uniform(100, 1500) + rng.uniform(-4, 4) * t + rng.normal(0, 1, length)
        y = rng.uniform(300, 700) + rng.uniform(-1, 1) * t
        boxes = np.stack([x, y, x + 50, y + 120], 1).astype(np.float32)
        crossing = (t >= rng.integers(length // 2, length + 20)).astype(np.int8)
        seg = TrackSegment(
            dataset="jaad", clip=f"video_{i % 16:04d}_{split}", ped_id=f"{i}b", segment=0, label="pedestrian",
            behavioural=True, fps=30.0, image_size=(1920, 1080), frames=np.arange(length, dtype=np.int32),
            boxes=boxes, occlusion=np.zeros(length, np.int8), crossing=crossing,
            groups={g: rng.integers(0, 3, (length, 4)).astype(np.float32) for g in PER_FRAME_GROUPS},
            attributes=rng.integers(0, 3, 6).astype(np.float32), intention=math.nan, splits={"default": split},
        )
        path = root / schema.shard_relpath("jaad", seg.clip, seg.ped_id, 0)
        schema.write_shard(path, seg, columns={}, manifest_version=1)
        paths.append(path)
    return paths


@click.command()
@click.option("--tracks", type=click.IntRange(min=8), default=300, show_default=True, help="Shards to write.")
@click.option("--length", type=click.IntRange(min=61), default=240, show_default=True, help="Frames per track.")
@click.option("--repeat", type=click.IntRange(min=1), default=3, show_default=True, help="Runs per row (fastest kept).")
@click.option("--seed", type=int, default=0, show_default=True)
def main(tracks, length, repeat, seed):
    """Time the parts of a baseline evaluation and print a Markdown table."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        shards = _write(root, tracks, length, seed)
        ws = window_sets(PTINET, 30.0)[-1]
        rows = []
        t, per = _best(repeat, lambda: {s: load_windows(shards, ws.spec, scheme="default", split=s)
                                        for s in ("train", "val", "test")})
        n_test, n_train = len(per["test"]), len(per["train"])
        rows.append(("load_windows, 3 splits (1.5 s set)", n_test + n_train + len(per["val"]), t))
        for name in B.BASELINES:
            def fit_predict(name=name):
                if name in B.TRAJECTORY:
                    return B.TRAJECTORY[name](per["test"].obs_boxes, ws.spec.horizon)
                return B.INTENTION[name]().fit(per["train"]).predict(per["test"])
            t, _ = _best(repeat, fit_predict)
            rows.append((f"baseline {name} (fit on train, predict test)", n_test, t))
        pred = B.constant_velocity(per["test"].obs_boxes, ws.spec.horizon)
        truth = per["test"].future_boxes
        t, _ = _best(repeat, lambda: M.trajectory_metrics(pred, truth, M.TRAJECTORY_METRICS))
        rows.append(("pooled trajectory metrics (7)", n_test, t))
        samples = pred[None] + np.random.default_rng(seed).normal(0, 5, (20, *pred.shape))
        t, _ = _best(repeat, lambda: M.best_of_k(samples, truth, ("ADE", "FDE")))
        rows.append(("best-of-20 ADE + FDE", n_test, t))
        prob = np.random.default_rng(seed).uniform(0, 1, per["test"].future_crossing.shape)
        t, _ = _best(repeat, lambda: M.intention_metrics(per["test"].future_crossing, prob))
        rows.append(("intention metrics (per step + per window)", n_test, t))
        for protocol in ("ptinet", "pie"):
            t, res = _best(repeat, lambda p=protocol: run_evaluate(EvaluateConfig(shards=root, protocol=p)))
            n = sum(w["n_windows"]["test"] for w in res.window_sets)
            rows.append((f"run_evaluate --protocol {protocol}, every baseline", n, t))
    load = os.getloadavg()
    print(f"\n{tracks} annotation-only shards of {length} frames; fastest of {repeat}; "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}\n")
    print("| what | windows | seconds | windows/s |")
    print("|---|---|---|---|")
    for what, n, t in rows:
        print(f"| {what} | {n} | {t:.4f} | {n / t if t else math.inf:,.0f} |")


if __name__ == "__main__":
    main()
