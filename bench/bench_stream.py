"""Does ``ptinet stream`` keep up, and does it stay bounded over time?

    python bench/bench_stream.py CHECKPOINT                       # 100 tracks x 300 frames through `ptinet stream`
    python bench/bench_stream.py CHECKPOINT --exported m.pt2      # the same with an exported program
    python bench/bench_stream.py CHECKPOINT --soak 10             # 10 minutes of tracks born, lost and reborn

CHECKPOINT is a file or a zoo name (`ptinet models`), e.g. ``realtime-observable``.

``throughput`` (the default) writes ``--tracks`` pedestrians walking across the image for ``--frames``
frames as JSON lines into one ``ptinet stream`` process (stdin to stdout, ``--threads`` torch threads) and
times each frame from writing its line to reading its answer's line (parsing it is the client's time):
frames/s over the whole run, p50 and p99 per frame, and the process's start (until its first answer).
``--soak MINUTES`` runs the stream's own code in this process (:func:`model.serving.online.answer` and
:func:`~model.serving.online.encode`, what ``ptinet stream`` calls for each line) for that long
with ``--tracks`` ids, each live track lost at random and reborn later under the same id, gaps beyond
``--max-gap`` included, and prints per minute: the peak RSS (from ``/proc/self/status``), the tracks the
state holds against the live ones, and the p99 of a frame. The goals: RSS within 5 % of its value after
the first minute, the state no larger than the tracks seen in this frame or the ``max_gap + 1`` before it
(a track is dropped at the first update after it missed more than ``max_gap`` frames), the last minute's
p99 within 10 % of the first's. Prints what it measured; asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def frame_line(frame: int, boxes: dict, ego: bool) -> str:
    """One stream input line: ``boxes`` {id: [x1, y1, x2, y2]}, ego code 1 (moving slow) when the model reads it."""
    msg = {"frame": frame, "tracks": {str(t): [round(float(v), 2) for v in b] for t, b in boxes.items()}}
    if ego:
        msg["ego"] = [1]
    return json.dumps(msg)


def walking(track: int, frame: int, width: float = 1920.0) -> list[float]:
    """Track ``track``'s box at ``frame``: a pedestrian walking across at 2-4 px a frame, in its own lane."""
    x = (40 + 97 * track + (2 + track % 3) * frame) % (width - 100)
    y = 300 + (track % 10) * 60
    return [x, y, x + 50, y + 120]


def throughput(args) -> None:
    from model.network.checkpoint import load_checkpoint, model_from_checkpoint

    model, _ = model_from_checkpoint(load_checkpoint(Path(args.checkpoint)))
    ego = model.config.active("ego")
    if model.config.input_set != "observable":
        raise SystemExit(f"{args.checkpoint}: reads annotated groups; this bench feeds boxes and ego only")
    cmd = [sys.executable, "-c", "import cli; cli.main()", "stream", args.checkpoint, "--threads", str(args.threads),
           "--device", "cpu"] + (["--exported", args.exported] if args.exported else [])
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
    times, started = [], None
    for f in range(args.frames):
        line = frame_line(f, {t: walking(t, f) for t in range(args.tracks)}, ego)
        s = time.perf_counter()
        p.stdin.write(line + "\n")
        p.stdin.flush()
        reply = p.stdout.readline()
        times.append(time.perf_counter() - s)  # the stream's time: reading its answer back is the client's
        answer = json.loads(reply)
        if started is None:
            started = time.perf_counter() - t0
        if "error" in answer or answer.get("errors"):
            raise SystemExit(f"frame {f}: {answer}")
    p.stdin.close()
    p.wait(timeout=60)
    ms = np.asarray(times[1:]) * 1e3  # the first answer includes loading the model
    ready = np.asarray(times[15:]) * 1e3  # from the frame every track has its history on (obs_len frames)
    print(f"{_load()} after the run; {args.threads} thread(s); {'exported ' + args.exported if args.exported else 'eager'}")
    print("| tracks | frames | start s | frames/s | p50 ms/frame | p99 ms/frame | p99 ms, every track predicted |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {args.tracks} | {args.frames} | {started:.1f} | {len(ms) / (ms.sum() / 1e3):.1f} | {np.percentile(ms, 50):.1f} "
          f"| {np.percentile(ms, 99):.1f} | {np.percentile(ready, 99):.1f} |")


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def soak(args) -> None:
    from model.serving.online import Predictor, answer, encode

    predictor = Predictor.from_checkpoint(Path(args.checkpoint), device="cpu", max_gap=args.max_gap)
    ego = predictor.ego is not None
    rng = np.random.default_rng(args.seed)
    alive = {t: 0 for t in range(args.tracks)}  # id -> frames walked; lost ids wait in `away`
    away: dict[int, int] = {}  # id -> frame it comes back at
    seen_at: dict[int, int] = {}
    end, frame, minute, rows = time.time() + 60 * args.soak, 0, [], []
    first_minute_end = time.time() + 60
    print(f"{_load()} at the start; {args.tracks} ids, max_gap {args.max_gap}, {args.soak} min")
    print("| minute | frames | peak RSS MB | state tracks (max) | seen in this frame or the max_gap+1 before (max) "
          "| p99 ms/frame |")
    print("|---:|---:|---:|---:|---:|---:|")
    state_max = live_max = 0
    peak = 0.0
    while time.time() < end:
        for t in [t for t, back in away.items() if back <= frame]:  # reborn under the same id: a new track
            del away[t]
            alive[t] = 0
        for t in list(alive):
            if rng.random() < 0.01:  # lost: back after a gap, often beyond max_gap
                del alive[t]
                away[t] = frame + int(rng.integers(1, 4 * args.max_gap + 30))
        boxes = {t: walking(t, frame + n) for t, n in alive.items()}
        s = time.perf_counter()
        out, kind = answer(predictor, frame + 1, frame_line(frame, boxes, ego))
        encode(out)  # as `ptinet stream` writes it
        minute.append(time.perf_counter() - s)
        if kind != "ok":
            raise SystemExit(f"frame {frame}: {out}")
        for t in alive:
            alive[t] += 1
            seen_at[t] = frame
        # the gap rule drops a track at the first update after it missed more than max_gap frames, so the state
        # may still hold those seen up to max_gap + 1 frames before this one
        recent = sum(1 for f in seen_at.values() if frame - f <= args.max_gap + 1)
        state_max, live_max = max(state_max, len(predictor.tracks)), max(live_max, recent)
        peak = max(peak, _rss_mb())
        frame += 1
        if time.time() >= first_minute_end or time.time() >= end:
            rows.append((peak, float(np.percentile(np.asarray(minute) * 1e3, 99))))
            print(f"| {len(rows)} | {frame} | {peak:.1f} | {state_max} | {live_max} | {rows[-1][1]:.1f} |", flush=True)
            minute, state_max, live_max, first_minute_end = [], 0, 0, time.time() + 60
    if len(rows) > 1:
        (rss1, p1), (rss_n, p_n) = rows[0], rows[-1]
        print(f"peak RSS {rss_n:.1f} MB against {rss1:.1f} after the first minute ({100 * (rss_n / rss1 - 1):+.1f} %, goal "
              f"within 5 %); last minute's p99 {p_n:.1f} ms against the first's {p1:.1f} ({100 * (p_n / p1 - 1):+.1f} %, "
              f"goal within 10 %); {_load()} at the end")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a checkpoint file or a zoo name (`ptinet models`)")
    ap.add_argument("--exported", default=None, help="an export of the checkpoint (`ptinet export`) to stream with")
    ap.add_argument("--tracks", type=int, default=100)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--soak", type=float, default=0.0, help="minutes of the soak instead of the throughput run")
    ap.add_argument("--max-gap", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from model.zoo import ZooError, resolve

    try:
        args.checkpoint = str(resolve(args.checkpoint))
    except ZooError as e:
        ap.error(str(e))
    if args.soak:
        import torch

        torch.set_num_threads(args.threads)
        soak(args)
    else:
        throughput(args)


if __name__ == "__main__":
    main()
