"""Subnormal weights and what flushing them costs or saves.

Loads a trained checkpoint, counts its subnormal float32 weights per module, then
times on the checkpoint's own test windows, with ``torch.set_flush_denormal``
off and on: the deterministic prediction (``model.network.infer.predict_windows``) and
training steps (forward, loss, backward, Adam step, from the checkpoint's
weights, on its train windows, the same batches and seed both ways). It prints
the largest output difference between the two settings. Asserts nothing.

    python bench/bench_denormal.py SHARDS ptinet-annotated [--steps 30] [--threads 1]

CHECKPOINT is a file or a zoo name (`ptinet models`).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import data_manifest  # noqa: E402
from model.network.checkpoint import load_checkpoint, model_from_checkpoint  # noqa: E402
from model.windows.dataset import WindowDataset, window_loader  # noqa: E402
from model.network.infer import batch_to, predict_windows  # noqa: E402
from model.network.ptinet import ptinet_loss  # noqa: E402
from model.windows.cut import WindowSpec, cut_windows, horizon_frames  # noqa: E402
from model.zoo import ZooError, resolve  # noqa: E402
from pipeline.shard_index import index_shards, read_tracks  # noqa: E402

TINY = torch.finfo(torch.float32).tiny


def subnormal_counts(state: dict) -> dict[str, tuple[int, int]]:
    """Per top-level module: (subnormal weights, weights)."""
    counts: dict[str, list[int]] = {}
    for name, v in state.items():
        if v.is_floating_point():
            c = counts.setdefault(name.split(".")[0], [0, 0])
            c[0] += int(((v != 0) & (v.abs() < TINY)).sum())
            c[1] += v.numel()
    return {k: (a, b) for k, (a, b) in counts.items()}


def train_steps(ckpt: dict, windows, horizon: int, prefixes, steps: int) -> tuple[float, torch.Tensor]:
    """Seconds for ``steps`` optimiser steps from the checkpoint's weights; the final weights, flattened."""
    model, config = model_from_checkpoint(ckpt)
    model.train()
    torch.manual_seed(0)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, eps=config.eps, weight_decay=config.weight_decay)
    data = WindowDataset(windows, frames=False, flow=False)
    loader = window_loader(data, batch_size=config.batch_size, shuffle=True, seed=0, epoch=0)
    t0 = time.perf_counter()
    for step, batch in enumerate(loader):
        if step >= steps:
            break
        terms = ptinet_loss(model(batch_to(batch, torch.device("cpu")), horizon=horizon), batch, config.loss,
                            prefixes=prefixes)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
    elapsed = time.perf_counter() - t0
    data.close()
    return elapsed, torch.cat([p.detach().flatten() for p in model.parameters()])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("shards", type=Path)
    ap.add_argument("checkpoint", help="a checkpoint file or a zoo name (`ptinet models`)")
    ap.add_argument("--steps", type=int, default=30, help="training steps timed per setting")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    try:
        args.checkpoint = resolve(args.checkpoint)
    except ZooError as e:
        ap.error(str(e))
    torch.set_num_threads(args.threads)
    ckpt = load_checkpoint(args.checkpoint)
    _, config = model_from_checkpoint(ckpt)
    index = index_shards(args.shards)
    fps = data_manifest.load(index.dataset()).fps
    horizon = int(ckpt.get("horizon") or horizon_frames(config.horizon_s, fps))
    prefixes = tuple(horizon_frames(h, fps) for h in config.loss.horizons_s)
    spec = WindowSpec(obs_len=config.obs_len, horizon=horizon, stride=config.obs_len,
                      drop_crossing_in_obs=config.drop_crossing_in_obs)
    tracks = read_tracks([h for h in index if h.split(config.scheme) in ("train", "test")])
    test = cut_windows(tracks, spec, scheme=config.scheme, split="test")
    train = cut_windows(tracks, replace(spec, stride=config.train_stride), scheme=config.scheme, split="train")

    print(f"checkpoint {args.checkpoint}, {args.threads} thread(s), load {os.getloadavg()[0]:.2f}, "
          f"{len(test)} test windows, {args.steps} train steps of {config.batch_size}\n")
    print("| module | subnormal weights | weights |\n|---|---:|---:|")
    counts = subnormal_counts(ckpt["model"])
    for name, (sub, total) in sorted(counts.items(), key=lambda kv: -kv[1][0]):
        print(f"| {name} | {sub} | {total} |")
    print(f"| all | {sum(a for a, _ in counts.values())} | {sum(b for _, b in counts.values())} |\n")

    rows, outs = [], {}
    for flush in (False, True):
        torch.set_flush_denormal(flush)
        model, _ = model_from_checkpoint(ckpt)
        t0 = time.perf_counter()
        p = predict_windows(model, config, test, horizon=horizon, batch_size=256)
        t_pred = time.perf_counter() - t0
        t_train, weights = train_steps(ckpt, train, horizon, prefixes, args.steps)
        outs[flush] = (p, weights)
        rows.append((flush, t_pred, len(test) / t_pred, t_train, args.steps * config.batch_size / t_train))
    torch.set_flush_denormal(False)
    print("| flush denormals | predict s | windows/s | train s | samples/s |\n|---|---:|---:|---:|---:|")
    for flush, tp, wps, tt, sps in rows:
        print(f"| {'on' if flush else 'off'} | {tp:.2f} | {wps:.0f} | {tt:.2f} | {sps:.1f} |")
    (p0, w0), (p1, w1) = outs[False], outs[True]
    print(f"\nlargest difference, off vs on: boxes {abs(p0.boxes - p1.boxes).max():.3g} px, crossing probability "
          f"{abs(p0.crossing_prob - p1.crossing_prob).max():.3g}, weights after {args.steps} steps "
          f"{float((w0 - w1).abs().max()):.3g}")


if __name__ == "__main__":
    main()
