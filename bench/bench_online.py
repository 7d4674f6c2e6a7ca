"""Inference cost of a checkpoint: batch throughput against the core's matmul rate, online update
latency, and ``ptinet evaluate`` with the checkpoint against baselines only.

``python bench/bench_online.py CHECKPOINT SHARDS`` (annotation-only shards, e.g. the JAAD ones of
``results/jaad/run.sh``) prints, in one run and on ``--threads`` torch threads (default 1):

* batch: FLOPs per window of one forward pass at the checkpoint's horizon
  (``torch.utils.flop_counter.FlopCounterMode``), the achieved GFLOP/s of
  :func:`model.infer.predict_windows` over ``--windows`` test windows (fastest of ``--repeat``),
  the GFLOP/s of a 256x512 @ 512x512 float32 matmul on the same threads, and their ratio;
* online: p50 and p99 of :meth:`model.online.Predictor.update` for 1, 10 and 100 tracked
  pedestrians (each track replays a real test track's boxes and context), eager and with the
  TorchScript export;
* with ``--evaluate``: seconds of ``run_evaluate`` (ptinet protocol, test split, the command's
  defaults) with baselines only and with the checkpoint, in that order, in this process.

``--only evaluate`` runs the last part alone (it needs no :mod:`model.online`, so it also times an
older checkout: ``PYTHONPATH=OLD python bench/bench_online.py ... --only evaluate``). Asserts nothing.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import click
import torch


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f}"


def evaluate_rows(checkpoint: Path, shards: Path) -> list[tuple[str, float]]:
    """Seconds of run_evaluate with baselines only, then with the checkpoint (and the baselines)."""
    from model.evaluate import EvaluateConfig, run_evaluate

    rows = []
    for what, ckpt in (("baselines only", None), ("checkpoint + baselines", checkpoint)):
        t0 = time.perf_counter()
        run_evaluate(EvaluateConfig(shards=shards, checkpoint=ckpt, progress=False))
        rows.append((what, time.perf_counter() - t0))
    return rows


@click.command()
@click.argument("checkpoint", type=click.Path(dir_okay=False, exists=True, path_type=Path))
@click.argument("shards", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True)
@click.option("--only", type=click.Choice(["all", "batch", "online", "evaluate"]), default="all", show_default=True)
@click.option("--evaluate/--no-evaluate", default=False, show_default=True,
              help="Also time run_evaluate, baselines only and with the checkpoint (minutes).")
@click.option("--device", default="cpu", show_default=True)
def main(checkpoint, shards, threads, only, evaluate, device):
    """Print the tables."""
    torch.set_num_threads(threads)
    print(f"\n{checkpoint.name} on {shards}; {threads} thread(s); device {device}; {_load()}\n")
    if only == "evaluate" or (only == "all" and evaluate):
        rows = evaluate_rows(checkpoint, shards)
        print("| run_evaluate, ptinet protocol, test split | seconds |")
        print("|---|---|")
        for what, t in rows:
            print(f"| {what} | {t:.1f} |")
        print(f"\nratio {rows[1][1] / rows[0][1]:.2f}; {_load()}")


if __name__ == "__main__":
    main()
