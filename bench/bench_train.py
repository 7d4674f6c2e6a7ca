"""Benchmark the trainer: samples/s and peak memory, channels_last and bf16, a 200-epoch estimate, a profile.

    python bench/bench_train.py                    # ~10 min on 2 CPU cores
    python bench/bench_train.py --full-steps 1 --skip-variants

Needs the real JAAD annotations (``--jaad-root``, else ``$PTINET_JAAD_ROOT``,
else ``data/JAAD``, else the archive in ``../shared/data/jaad``); annotation-
only shards of the ``default`` train and val clips are extracted into a
temporary folder with ``pipeline.extract.run_extract`` (frames off).

1. Windows of the ``ptinet`` protocol (obs 16, stride 16, crossing in the
   observation dropped) per horizon in the train and val splits.
2. Trajectory+context model (paper sizes, no frames or flow): ``run_train``
   for ``--traj-batches`` batches of 4 on those shards, and validation speed.
3. Full model (frames ConvLSTM + flow ResNet-50) at 240x420 with 16 frames on
   a synthetic batch (``--full-batch``, default 1: a batch of 4 would need
   about 4x the ~5 GB measured for 1): seconds per training step in fp32,
   with ``ModelConfig.channels_last``, with ``ModelConfig.media_bf16`` (bf16
   autocast for the frame and flow encoders only), both, and bf16 autocast
   over the whole model; the largest output difference of each variant
   against fp32 on the same weights and batch (eval mode, latent means),
   against a stated tolerance.
4. Estimated time of 200 JAAD epochs (train + one validation pass per epoch).
5. Where the time goes (torch.profiler, top operators by self CPU time).
6. The lean visual model (``--lean``; ``--lean-only`` runs this alone, without
   the JAAD annotations): the trajectory+ego model at the JAAD results' sizes
   (hidden 128, no VAE) with the lean encoders of ``ptinet-prep visual``'s
   inputs (32x32 crops and pooled flow statistics, 16 steps), one whole epoch of
   ``--lean-windows`` (1190: JAAD's default train split at 1.5 s) synthetic
   windows in batches of ``--lean-batch``, then inference over them (batch 64,
   eval mode): seconds per epoch, windows/s and peak RSS, against the goals
   (<= 10 min, >= 50 windows/s, <= 4 GB). The batches are built in memory, so
   shard reads (about 3 kB a window) are not timed.

Each measurement runs in its own process so that peak memory (``ru_maxrss``)
is its own. The machine is shared: compare rows of one run, not across runs.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import data_manifest  # noqa: E402
from model.network.config import LossConfig, ModelConfig
from model.network.ptinet import build_ptinet, ptinet_loss  # noqa: E402
from pipeline.device import model_device  # noqa: E402

BOX_TOL_PX, PROB_TOL = 2.0, 0.01  # bf16 / channels_last outputs must stay this close to fp32


def peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def find_jaad(arg: str | None, tmp: Path) -> Path:
    for cand in (arg, os.environ.get("PTINET_JAAD_ROOT"), str(REPO / "data" / "JAAD")):  # the CLI's default root
        if cand and (Path(cand) / "annotations").is_dir():
            return Path(cand)
    shared = Path(os.environ.get("PTINET_SHARED", REPO.parent / "shared"))
    tar = shared / "data" / "jaad" / "JAAD-annotations.tar.xz"
    if tar.exists():
        with tarfile.open(tar, "r:xz") as t:
            t.extractall(tmp, filter="data")
        return tmp / "JAAD"
    sys.exit(f"no JAAD annotations: pass --jaad-root DIR (DIR/annotations/video_0001.xml) or set PTINET_JAAD_ROOT; tried {tar}")


def extract(root: Path, out: Path) -> Path:
    from pipeline.extract import ExtractConfig, run_extract

    run_extract(ExtractConfig(dataset="jaad", root=root, out=out, splits=("train", "val"), frames=False, verbose=False))
    return out


def count_windows(shards: Path) -> dict:
    from model.windows.cut import WindowSpec, load_windows
    from pipeline.schema import list_shards

    import numpy as np

    paths, out = list_shards(shards), {}
    for n in (15, 30, 45):
        spec = WindowSpec(obs_len=16, horizon=n, stride=16)
        out[n] = {s: len(load_windows(paths, spec, scheme="default", split=s)) for s in ("train", "val")}
    w = load_windows(paths, WindowSpec(obs_len=16, horizon=45, stride=16), scheme="default", split="train")
    boxes = np.concatenate([w.obs_boxes, w.future_boxes], 1) / np.tile(w.image_size, 2)[:, None, :]
    vel_std = float(np.diff(boxes, axis=1).reshape(-1, 4).std(axis=0).mean())  # what fit_normalisation computes
    return out, vel_std


def fake_batch(cfg: ModelConfig, *, b: int, m: int = 16, n: int = 45, media: bool = False) -> dict:
    g = torch.Generator().manual_seed(0)

    def codes(cols, shape):
        out = torch.zeros(*shape, len(cols))
        for j, w in enumerate(cols):
            out[..., j] = torch.randint(-1, w, shape, generator=g).float() if w else torch.randn(shape, generator=g)
        return out

    t = torch.arange(m + n, dtype=torch.float32)
    boxes = torch.stack([800 + 3 * t, 400 + t, 860 + 3 * t, 560 + t], -1).expand(b, -1, -1).contiguous()
    batch = {"obs_boxes": boxes[:, :m], "future_boxes": boxes[:, m:], "image_size": torch.tensor([[1920.0, 1080.0]] * b),
             "obs_crossing": torch.zeros(b, m, dtype=torch.long), "future_crossing": torch.randint(0, 2, (b, n), generator=g),
             **{k: codes(getattr(cfg, f"{k}_columns"), (b, m)) for k in ("behaviour", "scene", "ego")},
             "attributes": codes(cfg.attributes_columns, (b,))}
    if media:
        batch["frames"] = torch.randint(0, 256, (b, m, 240, 420, 3), dtype=torch.uint8, generator=g)
        batch["flow"] = torch.randn(b, m, 2, 240, 420, generator=g) * 3
    return batch


def profile_table(fn, steps: int, rows: int = 8) -> list[tuple[str, float, float]]:
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            fn()
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events) or 1
    return [(e.key, e.self_cpu_time_total / 1e6 / steps, 100 * e.self_cpu_time_total / total) for e in events[:rows]]


def case_traj(args) -> dict:
    from model.network.config import TrainConfig
    from model.training.train import evaluate, run_train

    with tempfile.TemporaryDirectory() as out:
        config = TrainConfig(shards=args.shards, out=out, epochs=1, max_batches=args.traj_batches, threads=args.threads,
                             progress=False, frames=False, flow=False)
        t0 = time.time()
        result = run_train(config)
        total = time.time() - t0
    row = result.history[0]
    model = result.model
    from model.windows.cut import WindowSpec, load_windows
    from pipeline.schema import list_shards

    val = load_windows(list_shards(Path(args.shards)), WindowSpec(obs_len=16, horizon=45, stride=16), scheme="default", split="val")
    t0 = time.time()
    evaluate(model, config, val, horizon=45)
    val_s = time.time() - t0
    batch = fake_batch(model.config, b=4)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step():
        loss = ptinet_loss(model(batch, horizon=45), batch, LossConfig())["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    prof = profile_table(step, 5)
    return {"samples_per_s": row["samples_per_s"], "batches": min(args.traj_batches, -(-result.train_windows // 4)),
            "val_windows": len(val), "val_windows_per_s": len(val) / val_s, "run_train_s": total,
            "peak_gb": peak_gb(), "params_m": sum(p.numel() for p in model.parameters()) / 1e6, "profile": prof}


VARIANTS = {  # name -> (ModelConfig overrides, autocast the whole step in bf16)
    "fp32": ({}, False),
    "channels_last": ({"channels_last": True}, False),
    "bf16 encoders": ({"media_bf16": True}, False),
    "channels_last + bf16 encoders": ({"channels_last": True, "media_bf16": True}, False),
    "bf16 whole model": ({}, True),
}


def case_full(args) -> dict:
    torch.set_num_threads(args.threads)
    overrides, whole = VARIANTS[args.variant]
    base = ModelConfig.for_manifest(data_manifest.load("jaad"), use_frames=True, use_flow=True)
    batch = fake_batch(base, b=args.full_batch, media=True)

    def build(**kw):
        torch.manual_seed(0)  # the same initial weights for every variant
        net = build_ptinet(ModelConfig(**{**base.__dict__, **kw}))
        net.vel_std.fill_(args.vel_std)  # JAAD's, as fit_normalisation sets it: predicted motion of a realistic scale
        return net

    ref = None
    if args.variant != "fp32":
        with torch.no_grad():
            ref = build().eval()(batch, horizon=45)
    net = build(**overrides).train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=whole):
            loss = ptinet_loss(net(batch, horizon=45), batch, LossConfig())["loss"]
        opt.zero_grad()
        loss.float().backward()
        opt.step()

    times = []
    for _ in range(args.full_steps):
        t0 = time.time()
        step()
        times.append(time.time() - t0)
    res = {"step_s": min(times), "steps": len(times), "peak_gb": peak_gb(),
           "params_m": sum(p.numel() for p in net.parameters()) / 1e6}
    if args.profile:
        res["profile"] = profile_table(step, 1)
    if ref is not None:
        net = build(**overrides).eval()
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=whole):
            out = net(batch, horizon=45)
        res["box_diff_px"] = float((out["boxes"].float() - ref["boxes"]).abs().max())
        motion = (ref["boxes"] - batch["obs_boxes"][:, -1:]).abs().max()
        res["motion_px"] = float(motion)  # the largest predicted displacement from the last observed box
        res["prob_diff"] = float((torch.sigmoid(out["cross_logit"].float()) - torch.sigmoid(ref["cross_logit"])).abs().max())
    return res


LEAN_GOALS = {"epoch_s": 600.0, "infer_windows_per_s": 50.0, "peak_gb": 4.0}


def case_lean(args) -> dict:
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    jaad = data_manifest.load("jaad")
    cfg = ModelConfig.for_manifest(jaad, hidden=128, decoder_hidden=128, use_vae=False, use_behaviour=False,
                                   use_scene=False, use_attributes=False, trajectory_output="residual_cv",
                                   use_crop=True, use_flow_stats=True)
    net = build_ptinet(cfg)
    net.vel_std.fill_(args.vel_std)
    g = torch.Generator().manual_seed(0)
    n, b = args.lean_windows, args.lean_batch
    full = fake_batch(cfg, b=n)
    full["crop"] = torch.randint(0, 256, (n, 16, 32, 32, 3), dtype=torch.uint8, generator=g)
    full["flow_stats"] = torch.randn(n, 16, 12, generator=g) * 3
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_cfg = LossConfig(trajectory="displacement", lambda_traj=10.0)
    t0 = time.time()
    for i in range(0, n, b):
        batch = {k: v[i : i + b] for k, v in full.items()}
        loss = ptinet_loss(net(batch, horizon=45), batch, loss_cfg)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    epoch_s = time.time() - t0
    net.eval()
    t0 = time.time()
    with torch.no_grad():
        for i in range(0, n, 64):
            net({k: v[i : i + 64] for k, v in full.items()}, horizon=45, sample=False)
    infer_s = time.time() - t0
    return {"epoch_s": epoch_s, "train_windows_per_s": n / epoch_s, "infer_windows_per_s": n / infer_s,
            "peak_gb": peak_gb(), "params_m": sum(p.numel() for p in net.parameters()) / 1e6}


def print_lean(args, r: dict) -> None:
    ok = (r["epoch_s"] <= LEAN_GOALS["epoch_s"] and r["infer_windows_per_s"] >= LEAN_GOALS["infer_windows_per_s"]
          and r["peak_gb"] <= LEAN_GOALS["peak_gb"])
    print(f"\n| lean visual model (crop + flow_stats, hidden 128, no VAE, {args.threads} thread(s)) | windows | batch "
          "| epoch (s) | training windows/s | inference windows/s | peak RSS (GB) | params (M) | goals met |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| one epoch of 16-step windows, then inference | {args.lean_windows} | {args.lean_batch} | {r['epoch_s']:.1f} "
          f"| {r['train_windows_per_s']:.1f} | {r['infer_windows_per_s']:.1f} | {r['peak_gb']:.2f} | {r['params_m']:.2f} "
          f"| {'yes' if ok else 'NO'} (<= 600 s, >= 50 windows/s, <= 4 GB) |")


def run_case(case: str, args, **extra) -> dict:
    cmd = [sys.executable, __file__, "--case", case, "--threads", str(args.threads), "--shards", args.shards or "",
           "--traj-batches", str(args.traj_batches), "--full-steps", str(args.full_steps),
           "--full-batch", str(args.full_batch), "--lean-windows", str(args.lean_windows),
           "--lean-batch", str(args.lean_batch)]
    for k, v in extra.items():
        cmd += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=REPO)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jaad-root", default=None, help="JAAD root with annotations/ (see above for the fallbacks).")
    ap.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)), help="Torch threads (default: cores).")
    ap.add_argument("--traj-batches", type=int, default=40, help="Training batches (of 4) timed for the trajectory model.")
    ap.add_argument("--full-steps", type=int, default=2, help="Training steps per full-model variant (the fastest is kept).")
    ap.add_argument("--full-batch", type=int, default=1, help="Batch size of the full model.")
    ap.add_argument("--skip-variants", action="store_true", help="Full model in fp32 only.")
    ap.add_argument("--lean", action="store_true", help="Also measure the lean visual model (item 6 above).")
    ap.add_argument("--lean-only", action="store_true", help="Measure the lean visual model alone (no JAAD needed).")
    ap.add_argument("--lean-windows", type=int, default=1190, help="Windows in the lean model's epoch.")
    ap.add_argument("--lean-batch", type=int, default=8, help="Batch size of the lean model.")
    ap.add_argument("--case", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--shards", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--variant", default="fp32", help=argparse.SUPPRESS)
    ap.add_argument("--profile", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--vel-std", type=float, default=1.0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        model_device("cpu")  # subnormals flushed, as `ptinet train` and `evaluate` run
        cases = {"traj": case_traj, "full": case_full, "lean": case_lean}
        print(json.dumps(cases[args.case](args)))
        return
    if args.lean_only:
        print(f"machine: {os.cpu_count()} CPU cores ({args.threads} torch threads), no GPU; load average "
              f"{os.getloadavg()[0]:.1f} at start; torch {torch.__version__}")
        print_lean(args, run_case("lean", args))
        return

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.time()
        shards = extract(find_jaad(args.jaad_root, tmp), tmp / "shards")
        counts, args.vel_std = count_windows(shards)
        print(f"machine: {os.cpu_count()} CPU cores ({args.threads} torch threads), no GPU; "
              f"load average {load:.1f} at start; torch {torch.__version__}")
        print(f"annotation-only JAAD shards extracted in {time.time() - t0:.0f} s; velocity std of the train "
              f"windows {args.vel_std:.5f} (image-normalised, per frame)\n")
        print("| horizon (frames) | train windows | val windows |\n|---|---|---|")
        for n, c in counts.items():
            print(f"| {n} | {c['train']} | {c['val']} |")
        args.shards = str(shards)
        trajs = {}
        for threads in sorted({1, args.threads}):
            trajs[threads] = run_case("traj", argparse.Namespace(**{**vars(args), "threads": threads}))
        traj = trajs[args.threads]
    variants = ["fp32"] if args.skip_variants else list(VARIANTS)
    extra = {"vel_std": args.vel_std}
    full = {v: run_case("full", args, variant=v, **extra, **({"profile": True} if v == "fp32" else {})) for v in variants}

    print("\n| model | batch | samples/s (training) | peak RSS (GB) | params (M) |\n|---|---|---|---|---|")
    for threads, r in trajs.items():
        print(f"| trajectory+context (run_train, {r['batches']} batches, {threads} thread{'s' * (threads > 1)}) | 4 | "
              f"{r['samples_per_s']:.1f} | {r['peak_gb']:.2f} | {r['params_m']:.1f} |")
    for v, r in full.items():
        print(f"| full 240x420x16, {v} ({r['step_s']:.1f} s/step, {args.threads} threads) | {args.full_batch} | "
              f"{args.full_batch / r['step_s']:.3f} | {r['peak_gb']:.2f} | {r['params_m']:.1f} |")
    if len(full) > 1:
        base = full["fp32"]["step_s"]
        print(f"\n| full-model variant | speed-up vs fp32 | max box diff (px) | of max predicted motion (px) | max prob diff "
              f"| within {BOX_TOL_PX} px / {PROB_TOL} |")
        print("|---|---|---|---|---|---|")
        for v, r in full.items():
            if v == "fp32":
                continue
            ok = r["box_diff_px"] <= BOX_TOL_PX and r["prob_diff"] <= PROB_TOL
            print(f"| {v} | {base / r['step_s']:.2f}x | {r['box_diff_px']:.3f} | {r['motion_px']:.1f} | {r['prob_diff']:.4f} "
                  f"| {'yes' if ok else 'NO'} |")

    n_train, n_val = counts[45]["train"], counts[45]["val"]
    fastest = max(trajs, key=lambda t: trajs[t]["samples_per_s"])
    traj = trajs[fastest]
    epoch_s = n_train / traj["samples_per_s"] + n_val / traj["val_windows_per_s"]
    full_epoch_s = n_train * full["fp32"]["step_s"] / args.full_batch
    print(f"\n| 200 JAAD epochs (default split, horizon 45, {n_train} train + {n_val} val windows) | estimate |\n|---|---|")
    print(f"| trajectory+context, batch 4, this CPU, {fastest} thread{'s' * (fastest > 1)} (the faster row) | "
          f"{200 * epoch_s / 3600:.1f} h ({epoch_s:.0f} s/epoch) |")
    print(f"| full model, batch {args.full_batch}, this CPU (training only) | {200 * full_epoch_s / 86400:.0f} days |")

    if args.lean:
        print_lean(args, run_case("lean", args, vel_std=args.vel_std))

    for name, prof in ((f"trajectory+context, {fastest} thread(s), 5 steps of batch 4", traj["profile"]),
                       ("full model fp32, 1 step", full["fp32"].get("profile", []))):
        print(f"\n| where the time goes: {name} | self CPU s/step | % |\n|---|---|---|")
        for key, s, pct in prof:
            print(f"| {key} | {s:.3f} | {pct:.1f} |")


if __name__ == "__main__":
    main()
