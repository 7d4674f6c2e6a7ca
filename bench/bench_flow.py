"""Benchmark the flow stage: pairs per second per method, and stored bytes and error per encoding.

    python bench/bench_flow.py                      # this machine's CPU, a few minutes
    python bench/bench_flow.py --device cuda --pairs 32 --batch-size 8

Speed: frame pairs per second at 240x420 (RAFT pads to 240x424) for
raft_small and raft_large at 12 and 6 updates, OpenCV Farneback and DIS.
RAFT runs with RANDOMLY initialised weights: the arithmetic, hence the time,
is the same as with trained ones, but the flow is meaningless.

Storage: flow fields from DIS and Farneback on a rendered driving-like scene
(zoom + pan + a moving block, so the fields have ego-motion structure and
estimator noise), stored in one HDF5 chunk per frame as each encoding and
compression; bytes per frame, error of the decoded flow against float32, and
read time per frame. ``int16/S`` stores round(px * S) (range +-32767/S px);
``int8/8`` clips beyond +-15.9 px, which near pedestrians exceed at 30 fps.
The shard schema stores ``int16/64`` + gzip (``pipeline.schema.FLOW_ENCODING``).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import h5py
import numpy as np
import torch

from pipeline import schema
from pipeline.flow import DISFlow, FarnebackFlow
from pipeline.raft import RaftFlow

H, W = schema.FRAME_HEIGHT, schema.FRAME_WIDTH
ENCODINGS = {
    "float32": (np.float32, None),
    "float16": (np.float16, None),
    "int16/64": (np.int16, 64.0),
    "int16/32": (np.int16, 32.0),
    "int8/8": (np.int8, 8.0),
}
COMPRESSIONS = {"none": {}, "lzf": {"compression": "lzf"}, "gzip": {"compression": "gzip", "compression_opts": 4},
                "gzip+shuffle": {"compression": "gzip", "compression_opts": 4, "shuffle": True}}


def scene(n: int, seed: int = 0) -> np.ndarray:
    """``n`` uint8 RGB frames (n, 240, 420, 3): a texture under a zoom and pan, and a block crossing fast (25 px/frame)."""
    rng = np.random.default_rng(seed)
    tex = cv2.resize(rng.integers(0, 256, (H // 4, W // 4, 3), dtype=np.uint8), (W, H), interpolation=cv2.INTER_CUBIC)
    block = cv2.resize(rng.integers(0, 256, (12, 10, 3), dtype=np.uint8), (50, 60), interpolation=cv2.INTER_NEAREST)
    out = []
    for k in range(n):
        s = 1 + 0.02 * k
        m = np.array([[s, 0, (1 - s) * W / 2 + 1.5 * k], [0, s, (1 - s) * H / 2 + 0.4 * k]], np.float32)
        f = cv2.warpAffine(tex, m, (W, H), borderMode=cv2.BORDER_REFLECT)
        x = (20 + 25 * k) % (W - 60)
        f[120:180, x : x + 50] = block
        out.append(f)
    return np.stack(out)


def time_method(name: str, fn, frames: np.ndarray, pairs: int, batch: int) -> tuple[str, float, float, float]:
    """(name, pairs/s of the fastest call, ms/pair of the fastest call, mean ms/pair) over >= ``pairs`` pairs."""
    first, second = frames[:-1], frames[1:]
    fn(first[:batch], second[:batch])  # warm-up
    done, times = 0, []
    while done < pairs:
        k = done % (len(first) - batch + 1)
        t0 = time.perf_counter()
        fn(first[k : k + batch], second[k : k + batch])
        times.append((time.perf_counter() - t0) / batch)
        done += batch
    return name, 1 / min(times), 1000 * min(times), 1000 * sum(times) / len(times)


def raft_fn(model: str, updates: int, device: str):
    torch.manual_seed(0)
    net = RaftFlow(model=model, state_dict=None, num_flow_updates=updates).to(device)

    def run(a, b):
        with torch.inference_mode():
            out = net(torch.from_numpy(a).to(device), torch.from_numpy(b).to(device)).cpu()
        return out

    return run


def speed_table(args) -> list[tuple[str, float, float, float]]:
    frames = scene(args.batch_size + 4)
    rows = []
    for model in ("raft_small", "raft_large"):
        for updates in (12, 6):
            fn = raft_fn(model, updates, args.device)
            n = args.pairs if model == "raft_small" else max(args.batch_size, args.pairs // 2)
            rows.append(time_method(f"{model}, {updates} updates (random weights)", fn, frames, n, args.batch_size))
    for est in (FarnebackFlow(), DISFlow()):
        rows.append(time_method(f"opencv {est.meta['method']}", est, frames, args.pairs * 4, args.batch_size))
    return rows


def encode(flow: np.ndarray, dtype, scale) -> np.ndarray:
    if scale is None:
        return flow.astype(dtype)
    info = np.iinfo(dtype) if np.issubdtype(dtype, np.integer) else None
    q = np.rint(flow * scale)
    return (np.clip(q, -info.max, info.max) if info else q).astype(dtype)


def decode(stored: np.ndarray, scale) -> np.ndarray:
    return stored.astype(np.float32) / (scale or 1.0)


def storage_table(n_frames: int) -> list[tuple]:
    frames = scene(n_frames + 1, seed=1)
    fields = []
    for est in (DISFlow(), FarnebackFlow()):
        fields.append(est(frames[:-1], frames[1:]))
    flow = np.concatenate(fields).astype(np.float32)
    peak = float(np.abs(flow).max())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for enc, (dtype, scale) in ENCODINGS.items():
            stored = encode(flow, dtype, scale)
            err = np.abs(decode(stored, scale) - flow)
            for comp, kw in COMPRESSIONS.items():
                path = Path(tmp) / f"{enc.replace('/', '_')}_{comp}.h5"
                with h5py.File(path, "w") as f:
                    f.create_dataset("flow", data=stored, chunks=(1, 2, H, W), **kw)
                t0 = time.perf_counter()
                with h5py.File(path, "r") as f:
                    for i in range(len(stored)):
                        f["flow"][i]
                read_ms = 1000 * (time.perf_counter() - t0) / len(stored)
                rows.append((enc, comp, os.path.getsize(path) / len(stored), float(err.max()), float(err.mean()), read_ms))
    return rows, peak, len(flow)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    ap.add_argument("--pairs", type=int, default=4, help="frame pairs timed for raft_small (half for raft_large, 4x OpenCV)")
    ap.add_argument("--batch-size", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0, help="torch/OpenCV threads (0: their defaults)")
    ap.add_argument("--storage-frames", type=int, default=12, help="flow fields per estimator in the storage table")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
        cv2.setNumThreads(args.threads)
    print(f"device {args.device}, torch threads {torch.get_num_threads()}, batch {args.batch_size}, frames {H}x{W}, "
          f"load average {os.getloadavg()[0]:.1f} at the start\n")
    print("| method | pairs/s (fastest call) | ms/pair (fastest) | ms/pair (mean) |\n|---|---:|---:|---:|")
    for name, rate, fastest, mean in speed_table(args):
        print(f"| {name} | {rate:.2f} | {fastest:.0f} | {mean:.0f} |")
    rows, peak, n = storage_table(args.storage_frames)
    print(f"\nstorage: {n} flow fields (DIS + Farneback on a rendered scene), |flow| up to {peak:.1f} px; "
          f"error of decoded flow vs float32 in px\n")
    print("| encoding | compression | bytes/frame | max error | mean error | read ms/frame |\n|---|---|---:|---:|---:|---:|")
    for enc, comp, size, emax, emean, read_ms in rows:
        mark = " (stored)" if enc == schema.FLOW_ENCODING and comp == "gzip" else ""
        print(f"| {enc}{mark} | {comp} | {size:,.0f} | {emax:.4f} | {emean:.5f} | {read_ms:.2f} |")
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
