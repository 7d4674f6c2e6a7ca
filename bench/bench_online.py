"""Inference cost of a checkpoint: batch throughput against the core's matmul rate, online update
latency, and ``ptinet evaluate`` with the checkpoint against baselines only.

``python bench/bench_online.py CHECKPOINT SHARDS`` (CHECKPOINT: a file or a zoo name, ``ptinet models``; annotation-only shards, e.g. the JAAD ones of
``ptinet-prep extract --dataset jaad --no-frames --all-pedestrians``) prints, in one run and on ``--threads`` torch threads (default 1):

* batch: FLOPs per window of one forward pass at the checkpoint's horizon
  (``torch.utils.flop_counter.FlopCounterMode``, plus the LSTM encoders' FLOPs, which it does not count:
  :func:`recurrent_flops`), the achieved GFLOP/s of
  :func:`model.network.infer.predict_windows` over ``--windows`` test windows (fastest of ``--repeat``),
  the GFLOP/s of a 256x512 @ 512x512 float32 matmul on the same threads, and their ratio;
* online: p50 and p99 of :meth:`model.serving.online.Predictor.update` for 1, 10 and 100 tracked
  pedestrians (each track replays a real test track's boxes and context), eager and with the
  TorchScript and torch.export exports (ONNX Runtime with ``--onnx FILE``, an AOTInductor package of
  ``ptinet export --format aoti`` with ``--aoti FILE``), beside the floor: the update's FLOPs at the
  matmul rate;
* with ``--evaluate``: seconds of ``run_evaluate`` (ptinet protocol, test split, the command's
  defaults) with baselines only and with the checkpoint, in that order, in this process.

``--only batch`` and ``--only evaluate`` need no :mod:`model.serving.online`, so they also time an older
checkout (one with ``model/serving/``): ``PYTHONPATH=OLD python bench/bench_online.py ... --only batch``. Run from the repository
root with ``PYTHONPATH=.`` (an installed ptinet may point at another checkout). Asserts nothing.
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

import click
import numpy as np
import torch


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f}"


def evaluate_rows(checkpoint: Path, shards: Path) -> list[tuple[str, float]]:
    """Seconds of run_evaluate with baselines only, then with the checkpoint (and the baselines)."""
    from model.evaluation.evaluate import EvaluateConfig, run_evaluate

    rows = []
    for what, ckpt in (("baselines only", None), ("checkpoint + baselines", checkpoint)):
        t0 = time.perf_counter()
        run_evaluate(EvaluateConfig(shards=shards, checkpoint=ckpt, progress=False))
        rows.append((what, time.perf_counter() - t0))
    return rows


def test_windows(checkpoint: Path, shards: Path):
    """The model, its config and the ptinet protocol's 1.5 s test windows (the checkpoint's obs_len)."""
    from dataclasses import replace

    from model.network.checkpoint import load_checkpoint, model_from_checkpoint
    from model.windows.protocols import get_protocol, window_sets
    from model.windows.cut import cut_windows
    from pipeline.shard_index import index_shards, read_tracks

    model, config = model_from_checkpoint(load_checkpoint(checkpoint))
    index = index_shards(shards)
    # the protocol's longest window set, as model.serving.predict.window_spec cuts it (spelt out for older checkouts)
    spec = replace(window_sets(get_protocol(config.protocol), index.fps())[-1].spec, obs_len=config.obs_len, horizon=45)
    tracks = read_tracks(h for h in index if h.split("default") == "test" and (h.behavioural or not spec.behavioural_only))
    return model, config, cut_windows(tracks, spec)


def recurrent_flops(module: torch.nn.LSTM, inputs: torch.Tensor) -> int:
    """Multiply-add FLOPs (2 per multiply-add, as FlopCounterMode counts a matmul) of ``module`` over
    ``inputs``: each layer's input-to-gates and hidden-to-gates products at every step. FlopCounterMode
    counts none of them on CPU or CUDA (``aten::mkldnn_rnn_layer`` and cuDNN's RNN have no formula), so
    the LSTM encoders, about two thirds of this model's arithmetic, would be left out."""
    steps = inputs.shape[0] * inputs.shape[1]  # batch x time, either layout
    gates, total = 4 * module.hidden_size, 0
    for layer in range(module.num_layers):
        width = module.input_size if layer == 0 else module.hidden_size * (2 if module.bidirectional else 1)
        total += 2 * steps * gates * (width + module.hidden_size) * (2 if module.bidirectional else 1)
    return total


def model_flops(model, *args, **kwargs) -> tuple[int, int]:
    """``(all, counted)`` FLOPs of ``model(*args, **kwargs)`` without gradients: ``counted`` is
    FlopCounterMode's total, ``all`` puts each nn.LSTM's :func:`recurrent_flops` in place of what the
    counter saw inside it (nothing, on the CPU and cuDNN paths)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter, start, tally = FlopCounterMode(display=False), {}, {"inside": 0, "recurrent": 0}

    def pre(mod, inputs):
        start[mod] = counter.get_total_flops()

    def post(mod, inputs, out):
        tally["inside"] += counter.get_total_flops() - start.pop(mod)
        tally["recurrent"] += recurrent_flops(mod, inputs[0])

    lstms = [m for m in model.modules() if isinstance(m, torch.nn.LSTM)]
    hooks = [h for m in lstms for h in (m.register_forward_pre_hook(pre), m.register_forward_hook(post))]
    try:
        with torch.no_grad(), counter:
            model(*args, **kwargs)
    finally:
        for h in hooks:
            h.remove()
    counted = counter.get_total_flops()
    return counted - tally["inside"] + tally["recurrent"], counted


def flops_per_window(model, windows, horizon: int, rows: int = 100) -> tuple[float, float]:
    """:func:`model_flops` of one forward pass over ``rows`` windows at ``horizon`` frames, per window."""
    from model.windows.dataset import WindowDataset, window_loader

    batch = next(iter(window_loader(WindowDataset(windows.subset(range(rows))), batch_size=rows, shuffle=False)))
    total, counted = model_flops(model, batch, horizon=horizon, sample=False)
    return total / rows, counted / rows


def matmul_gflops(device: torch.device, repeat: int = 50) -> float:
    a, b = torch.randn(256, 512, device=device), torch.randn(512, 512, device=device)
    best = math.inf
    for _ in range(5):
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(repeat):
            a @ b
        _sync(device)
        best = min(best, (time.perf_counter() - t0) / repeat)
    return 2 * 256 * 512 * 512 / best / 1e9


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def batch_rows(model, config, windows, device, repeat: int, flops: float) -> list[tuple]:
    from model.network.infer import predict_windows

    rows = []
    for batch_size in (256, 1024):
        best = math.inf
        for _ in range(repeat):
            _sync(device)
            t0 = time.perf_counter()
            predict_windows(model, config, windows, horizon=45, batch_size=batch_size)
            _sync(device)
            best = min(best, time.perf_counter() - t0)
        rows.append((batch_size, len(windows), best, flops))
    return rows


def online_rows(checkpoint: Path, windows, device: str, exported: dict[str, Path], frames: int) -> list[tuple]:
    """p50/p99 ms of Predictor.update for 1, 10 and 100 tracks; each track replays one test window's
    observed boxes and context over and over (shifted so that it moves on)."""
    from model.serving.online import Predictor
    from model.serving.export import load_exported

    rows = []
    for kind in ("eager", *exported):
        for n in (1, 10, 100):
            p = Predictor.from_checkpoint(checkpoint, device=device)
            if kind != "eager":
                p.run_exported(load_exported(exported[kind], device=str(p.device))[0])
            m = p.obs_len
            times = []
            warm = 2 * m  # the first ready updates are not timed (TorchScript optimises its graph on them)
            for f in range(warm + frames):
                tracks, context = {}, {}
                for t in range(n):
                    w = t % len(windows)
                    k = f % m
                    drift = 3.0 * (f // m) * m
                    tracks[t] = (windows.obs_boxes[w, k] + np.float32([drift, 0, drift, 0])).tolist()
                    ctx = {g: windows.groups[g][w, k].tolist() for g in p.groups}
                    if p.attributes is not None:
                        ctx["attributes"] = windows.attributes[w].tolist()
                    if ctx:
                        context[t] = ctx
                ego = windows.groups["ego"][0, f % m].tolist() if p.ego is not None else None
                t0 = time.perf_counter()
                out = p.update(f, tracks, ego=ego, context=context)
                if f >= m:
                    assert len(out) == n  # every track ready
                if f >= warm:
                    times.append(time.perf_counter() - t0)
            q = np.percentile(np.asarray(times) * 1e3, [50, 99])
            rows.append((kind, n, len(times), q[0], q[1]))
    return rows


def _checkpoint(ctx, param, value: str) -> Path:
    """A checkpoint file or a zoo name (model/zoo.py); an older checkout, without the zoo, takes files alone."""
    try:
        from model.zoo import ZooError, resolve
    except ImportError:
        if not Path(value).is_file():
            raise click.BadParameter(f"{value}: no such checkpoint file") from None
        return Path(value)
    try:
        return resolve(value)
    except ZooError as e:
        raise click.BadParameter(str(e)) from None


@click.command()
@click.argument("checkpoint", callback=_checkpoint)
@click.argument("shards", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True)
@click.option("--only", type=click.Choice(["all", "batch", "online", "evaluate"]), default="all", show_default=True)
@click.option("--evaluate/--no-evaluate", default=False, show_default=True,
              help="Also time run_evaluate, baselines only and with the checkpoint (minutes).")
@click.option("--device", default="cpu", show_default=True)
@click.option("--repeat", type=click.IntRange(min=1), default=3, show_default=True, help="Batch runs (fastest kept).")
@click.option("--frames", type=click.IntRange(min=10), default=200, show_default=True,
              help="Timed online updates per row.")
@click.option("--onnx", type=click.Path(dir_okay=False, exists=True, path_type=Path), default=None,
              help="Also time the online rows with this ONNX export of CHECKPOINT (ptinet export --format onnx; "
                   "needs the onnx extra). Not exported here: the export takes minutes.")
@click.option("--aoti", type=click.Path(dir_okay=False, exists=True, path_type=Path), default=None,
              help="Also time the online rows with this AOTInductor package of CHECKPOINT (ptinet export --format "
                   "aoti). Not compiled here: that takes minutes.")
@click.option("--profile/--no-profile", default=False, show_default=True,
              help="Also print torch.profiler's table of one predict_windows pass (batch 256).")
def main(checkpoint, shards, threads, only, evaluate, device, repeat, frames, onnx, aoti, profile):
    """Print the tables."""
    import tempfile

    from pipeline.device import model_device

    torch.set_num_threads(threads)
    dev = model_device(device)
    print(f"\n{checkpoint.name} on {shards}; {threads} thread(s); device {device}; {_load()}\n")
    if only in ("all", "batch", "online"):
        model, config, windows = test_windows(checkpoint, shards)
        model.to(dev)
        flops, counted = flops_per_window(model, windows, 45)
        mm = matmul_gflops(dev)
        print(f"FLOPs per window at 45 frames (100 windows): {flops / 1e6:.2f} M, of which FlopCounterMode counts "
              f"{counted / 1e6:.2f} M (it has no formula for the LSTM encoders, counted from their shapes: "
              f"{(flops - counted) / 1e6:.2f} M); 256x512 @ 512x512 float32 matmul: {mm:.1f} GFLOP/s\n")
    if only in ("all", "batch"):
        rows = batch_rows(model, config, windows, dev, repeat, flops)
        print("| predict_windows, ptinet 1.5 s test windows | windows | seconds | windows/s | GFLOP/s | of matmul "
              "| GFLOP/s, FlopCounterMode's count |")
        print("|---|---|---|---|---|---|---|")
        for bs, n, t, fl in rows:
            print(f"| batch {bs} | {n} | {t:.3f} | {n / t:,.0f} | {n * fl / t / 1e9:.1f} | {n * fl / t / 1e9 / mm:.1%} "
                  f"| {n * counted / t / 1e9:.1f} |")
        print(f"\n{_load()}\n")
        if profile:
            from torch.profiler import ProfilerActivity, profile as prof

            from model.network.infer import predict_windows

            with prof(activities=[ProfilerActivity.CPU]) as p:
                predict_windows(model, config, windows, horizon=45, batch_size=256)
            print(p.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
    if only in ("all", "online"):
        from model.serving.export import export_checkpoint

        with tempfile.TemporaryDirectory() as tmp:
            exported = {"torchscript": Path(tmp) / "m.pt", "export": Path(tmp) / "m.pt2", **({"onnx": onnx} if onnx else {}),
                        **({"aoti": aoti} if aoti else {})}
            for fmt in ("torchscript", "export"):
                export_checkpoint(checkpoint, exported[fmt], fmt=fmt)
            rows = online_rows(checkpoint, windows, device, exported, frames)
        print("| Predictor.update | tracks | updates | p50 ms | p99 ms | floor ms: the FLOPs at the matmul rate |")
        print("|---|---|---|---|---|---|")
        for kind, n, k, p50, p99 in rows:
            print(f"| {kind} | {n} | {k} | {p50:.2f} | {p99:.2f} | {n * flops / mm / 1e6:.2f} |")
        print(f"\n{_load()}\n")
    if only == "evaluate" or (only == "all" and evaluate):
        rows = evaluate_rows(checkpoint, shards)
        print("| run_evaluate, ptinet protocol, test split | seconds |")
        print("|---|---|")
        for what, t in rows:
            print(f"| {what} | {t:.1f} |")
        print(f"\nratio {rows[1][1] / rows[0][1]:.2f}; {_load()}")


if __name__ == "__main__":
    main()
