"""Torch threads on a shared CPU: training and inference samples/s at 1 and 2 threads, with and without
a competing busy loop on one core. The measurement behind the default of ``--threads`` (docs/benchmarks.md, "Threads").

    python bench/bench_threads.py /tmp/jw/shards_all          # ~5-15 min on 2 cores
    python bench/bench_threads.py SHARDS --batches 10 --threads 1 --threads 2

SHARDS: annotation-only JAAD shards (``ptinet-prep extract --dataset jaad --no-frames --all-pedestrians``). Each case runs in its own
process: ``run_train`` for ``--batches`` batches of 32 at the JAAD results' sizes (hidden 128, decoder
hidden 128, annotated inputs, no frames or flow), then ``predict_windows`` on up to ``--predict-windows``
validation windows with the trained model. "busy loop" starts one extra process spinning
``while True: pass`` (what another job on the machine does to one core) before the case and stops it
after. The machine is shared: the load average before each case is printed beside it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def case(args) -> dict:
    import torch

    from model.network.config import ModelConfig, TrainConfig
    from model.network.infer import predict_windows
    from model.training.train import run_train
    from pipeline.device import set_threads

    with tempfile.TemporaryDirectory() as out:
        config = TrainConfig(shards=args.shards, out=out, epochs=1, batch_size=32, lr=1e-3, max_batches=args.batches,
                             threads=args.threads, device="cpu", progress=False, frames=False, flow=False,
                             model=ModelConfig(hidden=128, decoder_hidden=128, use_vae=False))
        result = run_train(config)
    from model.windows.cut import WindowSpec, cut_windows
    from pipeline.shard_index import index_shards, read_tracks

    set_threads(args.threads)
    index = index_shards(args.shards)
    tracks = read_tracks([h for h in index if h.behavioural and h.split("default") == "val"])
    val = cut_windows(tracks, WindowSpec(obs_len=16, horizon=45, stride=16), scheme="default", split="val")
    val = val.subset(list(range(min(len(val), args.predict_windows))))
    model = result.model.eval()
    t0 = time.perf_counter()
    predict_windows(model, config, val, horizon=45, batch_size=256)
    predict_s = time.perf_counter() - t0
    return {"train_samples_per_s": result.history[0]["samples_per_s"], "predict_windows": len(val),
            "predict_windows_per_s": len(val) / predict_s, "torch_threads": torch.get_num_threads()}


def busy_loop() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def run_case(args, threads: int, busy: bool) -> dict:
    cmd = [sys.executable, __file__, args.shards, "--case", "--threads", str(threads), "--batches", str(args.batches),
           "--predict-windows", str(args.predict_windows)]
    load = os.getloadavg()[0]
    spinner = busy_loop() if busy else None
    try:
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=REPO)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()
    return {"load": load, **json.loads(out.stdout.strip().splitlines()[-1])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("shards", help="Annotation-only JAAD shards.")
    ap.add_argument("--threads", type=int, action="append", default=None, help="Torch threads (repeatable) [1 and 2].")
    ap.add_argument("--batches", type=int, default=10, help="Training batches of 32 per case.")
    ap.add_argument("--predict-windows", type=int, default=2000, help="At most this many val windows predicted.")
    ap.add_argument("--repeat", type=int, default=1, help="Runs of every case (each row is one run).")
    ap.add_argument("--case", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        args.threads = args.threads[0]
        print(json.dumps(case(args)))
        return
    import torch

    threads = args.threads or [1, 2]
    print(f"machine: {os.cpu_count()} CPU cores ({len(os.sched_getaffinity(0))} usable), no GPU; torch "
          f"{torch.__version__}; training: {args.batches} batches of 32, hidden 128, no VAE; inference: "
          f"predict_windows, batch 256, 45 frames\n")
    print("| threads | competing load | load avg before | train samples/s | predict windows/s |\n|---:|---|---:|---:|---:|")
    for _ in range(args.repeat):
        for busy in (False, True):
            for t in threads:
                r = run_case(args, t, busy)
                print(f"| {t} | {'busy loop on one core' if busy else 'none'} | {r['load']:.1f} | "
                      f"{r['train_samples_per_s']:.1f} | {r['predict_windows_per_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
