"""Start-up cost of `ptinet train` and `ptinet evaluate`: seconds and HDF5 opens per shard before the work starts.

For training, the clock runs from ``run_train`` until the first epoch asks for
its batches (the DataLoader is made); for evaluation, from ``run_evaluate``
until the first method is fitted. Every ``h5py.File`` open is counted per
shard path. Prints one Markdown table; asserts nothing.

Run on the JAAD annotation shards (``ptinet-prep extract --dataset jaad --no-frames --all-pedestrians`` makes them, or
``ptinet-prep extract --dataset jaad --no-frames --all-pedestrians``):

    python bench/bench_startup.py /tmp/jaad_work/shards_all [--repeat 3]

The script uses only names that older trees have too, so ``--tree OLD``
(e.g. a ``git worktree`` of an earlier commit) measures that version the same way.
"""
from __future__ import annotations

import argparse
import collections
import statistics
import sys
import tempfile
import time
from pathlib import Path

import h5py


class Started(Exception):
    """Raised when the work proper begins: everything before it is start-up."""


def _count_opens(counter: collections.Counter):
    real = h5py.File.__init__

    def counting(self, name, *args, **kwargs):
        if isinstance(name, (str, Path)):  # h5py also makes File objects from open file ids (e.g. ``.file``)
            counter[str(name)] += 1
        real(self, name, *args, **kwargs)

    h5py.File.__init__ = counting
    return lambda: setattr(h5py.File, "__init__", real)


def _train_startup(shards: Path) -> None:
    from model.training import train
    from model.network.config import ModelConfig, TrainConfig

    def started(*args, **kwargs):
        raise Started

    train.window_loader = started
    with tempfile.TemporaryDirectory() as out:
        config = TrainConfig(shards=str(shards), out=out, epochs=1, threads=1, progress=False,
                             model=ModelConfig(hidden=16, latent=8, decoder_hidden=16))
        try:
            train.run_train(config)
        except Started:
            return
    raise RuntimeError("training never started")


def _evaluate_startup(shards: Path) -> None:
    from model.evaluation import evaluate

    real = evaluate.baseline_methods

    def methods(names):
        out = real(names)
        for m in out:
            def fit(*args, **kwargs):
                raise Started
            m.fit = fit
        return out

    evaluate.baseline_methods = methods
    try:
        evaluate.run_evaluate(evaluate.EvaluateConfig(shards=shards, protocol="ptinet", split="test", progress=False,
                                                      baselines=("constant_velocity",)))
    except Started:
        return
    finally:
        evaluate.baseline_methods = real
    raise RuntimeError("evaluation never started")


def measure(what: str, shards: Path, repeat: int) -> dict:
    """``repeat`` timed runs after one untimed one (which pays for importing torch and warms the file cache)."""
    times, opens = [], collections.Counter()
    for r in range(repeat + 1):
        counter = collections.Counter()
        restore = _count_opens(counter)
        t0 = time.perf_counter()
        try:
            (_train_startup if what == "train" else _evaluate_startup)(shards)
        finally:
            restore()
        if r:
            times.append(time.perf_counter() - t0)
        opens = counter
    per_shard = list(opens.values()) or [0]
    return {"what": what, "median_s": statistics.median(times), "min_s": min(times), "shards": len(opens),
            "max_opens": max(per_shard), "mean_opens": sum(per_shard) / max(len(opens), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("shards", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tree", type=Path, default=Path(__file__).resolve().parents[1],
                    help="the source tree whose code is measured [default: this one]")
    ap.add_argument("--label", default=None, help="the code column [default: the tree's folder]")
    args = ap.parse_args()
    sys.path.insert(0, str(args.tree.resolve()))
    args.label = args.label or args.tree.resolve().name
    rows = [measure(w, args.shards, args.repeat) for w in ("train", "evaluate")]
    print(f"| code | command | start-up s (median of {args.repeat}, warm) | min s | shards opened | opens per shard (max / mean) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {args.label} | {r['what']} | {r['median_s']:.2f} | {r['min_s']:.2f} | {r['shards']} | "
              f"{r['max_opens']} / {r['mean_opens']:.2f} |")


if __name__ == "__main__":
    main()
