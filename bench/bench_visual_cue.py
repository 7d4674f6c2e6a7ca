"""Does the visual path learn? The annotation-only model against the visual one on the signal sample.

    python bench/bench_visual_cue.py                         # ~15-25 min on 2 busy CPU cores
    python bench/bench_visual_cue.py --seeds 0 --epochs 4    # a quick look

The built-in sample with ``visual_cue="signal"`` (``ptinet-prep sample
--visual-cue signal``): pedestrians wait on the curbs and those who will cross
raise a yellow sign 1.5 s before their first step; nothing in the boxes or the
annotations says who or when. The script writes it (``--clips`` clips of
``--frames`` frames at 320x180), extracts shards with frames, computes flow
(``--flow``, DIS by default; ``none`` skips it) and runs ``ptinet-prep
visual``. Then, per seed, it trains the same configuration (:func:`train_config`,
``--inputs observable``) once without any visual input and once per ``--variants``
with the lean visual encoders it names (``crop``, ``flow_stats`` or both, e.g.
``--variants crop flow_stats crop+flow_stats`` to measure the options against
each other; the default is crop+flow_stats, crop alone with ``--flow none``), and scores
each ``best.pt`` on the test split's windows of the ``ptinet`` protocol at 1.5 s
(the same windows for every model, constant velocity beside them): ADE and FDE
of box centres in pixels of the 320x180 clips, and per-step crossing F1 at 0.5,
with "always crossing" (the F1 a model with no information reaches) beside it.
The last columns are the visual model's gains over the annotation-only model of
the same seed: ADE below it, and crossing F1 above the better of it and
"always crossing". The goal is >= 20 % in ADE or in crossing F1,
whichever the cue drives, at every seed.

``tests/test_visual_cue.py`` (slow) runs :func:`compare` and asserts the goal.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

GOAL = 0.20  # the visual model at least this fraction better than the annotation-only one (ADE or F1), every seed


def build_shards(work: Path, *, clips: int, frames: int, flow: str, seed: int = 0) -> Path:
    """The signal sample -> shards with frames (and flow) and the visual stage's inputs, under ``work``."""
    from pipeline.extract import ExtractConfig, run_extract
    from pipeline.flow import FlowConfig, run_flow
    from pipeline.sample import SampleConfig, write_sample
    from pipeline.visual import VisualConfig, run_visual

    root = write_sample(SampleConfig(out=work / "JAAD", clips=clips, frames=frames, width=320, height=180, seed=seed,
                                     visual_cue="signal"))
    shards = work / "shards"
    if not run_extract(ExtractConfig(dataset="jaad", root=root, out=shards, verbose=False)).ok:
        raise RuntimeError("extract failed")
    if flow != "none" and not run_flow(FlowConfig(out=shards, method=flow, threads=1, progress=False)).ok:
        raise RuntimeError("flow failed")
    if not run_visual(VisualConfig(out=shards, progress=False)).ok:
        raise RuntimeError("visual failed")
    return shards


VISUAL = ("crop", "flow_stats")  # the lean visual inputs of ``ptinet-prep visual`` (a variant is a subset)


def train_config(shards: Path, out: Path, *, visual: tuple[str, ...], seed: int, epochs: int, threads: int):
    """The one configuration every model trains with; ``visual`` names the lean visual encoders it reads
    (none: the annotation-only model; frames and flow themselves stay off: a visual model reads them through
    the visual stage's inputs)."""
    from model.network.config import LossConfig, ModelConfig, TrainConfig

    unknown = sorted(set(visual) - set(VISUAL))
    if unknown:
        raise ValueError(f"train_config: visual inputs are {VISUAL}, got {unknown}")
    return TrainConfig(
        shards=str(shards), out=str(out), inputs="observable", epochs=epochs, batch_size=8, lr=1e-3,
        train_stride=2, best_by="val_ade", seed=seed, threads=threads, device="cpu", progress=False,
        frames=False, flow=False, crop="crop" in visual, flow_stats="flow_stats" in visual,
        loss=LossConfig(trajectory="displacement", lambda_traj=10.0),
        model=ModelConfig(hidden=64, decoder_hidden=64, use_vae=False, trajectory_output="residual_cv"),
    )


def score(checkpoint: Path) -> dict:
    """ADE/FDE (px) and per-step crossing F1 of ``checkpoint`` and of constant velocity on the test windows."""
    from model.evaluation import baselines, metrics
    from model.network.checkpoint import load_checkpoint, model_from_checkpoint
    from model.training.train import _data, evaluate

    model, config = model_from_checkpoint(load_checkpoint(checkpoint))
    data = _data(replace(config, val_split="test"), progress=False)
    res = evaluate(model, config, data.val, horizon=data.horizon)
    cv = baselines.constant_velocity(data.val.obs_boxes, data.horizon)
    always = metrics.binary_metrics(data.val.future_crossing, np.ones(data.val.future_crossing.shape))["f1"]
    return {"windows": len(data.val), "ade": res["val_ade"], "fde": res["val_fde"], "f1": res["val_f1"],
            "always_f1": always,
            "cv_ade": metrics.ade(cv, data.val.future_boxes), "cv_fde": metrics.fde(cv, data.val.future_boxes),
            "crop": model.config.use_crop, "flow_stats": model.config.use_flow_stats}


def compare(shards: Path, work: Path, *, seeds=(0, 1), epochs: int = 12, threads: int = 1,
            variants: tuple[tuple[str, ...], ...] = (("crop",),)) -> list[dict]:
    """Per seed, the annotation-only model and one visual model per variant (a tuple of :data:`VISUAL`
    names), each trained by :func:`train_config` and scored; a row's ``visual`` is its variant, () for the
    annotation-only model."""
    from model.training.train import run_train

    rows = []
    for seed in seeds:
        for visual in ((), *variants):
            out = work / f"run_{'+'.join(visual) or 'boxes'}_s{seed}"
            t0 = time.time()
            result = run_train(train_config(shards, out, visual=visual, seed=seed, epochs=epochs, threads=threads))
            rows.append({"seed": seed, "visual": visual, "train_s": time.time() - t0,
                         "train_windows": result.train_windows, **score(result.best)})
    return rows


def gains(rows: list[dict]) -> dict[tuple[int, tuple[str, ...]], dict[str, float]]:
    """Per (seed, variant), the visual model's gains on the test windows: ``ade``, the fraction by which its ADE
    is below the seed's annotation-only model's; ``f1``, the fraction by which its crossing F1 is above the
    better of the annotation-only model's and "always crossing"'s (so that beating a model that never says
    crossing is not enough)."""
    boxes = {r["seed"]: r for r in rows if not r["visual"]}
    out = {}
    for r in rows:
        if r["visual"]:
            base = boxes[r["seed"]]
            floor = max(base["f1"], base["always_f1"])
            out[(r["seed"], r["visual"])] = {"ade": 1 - r["ade"] / base["ade"],
                                             "f1": r["f1"] / floor - 1 if floor > 0 else float("inf")}
    return out


def met(g: dict, variant: tuple[str, ...] | None = None) -> bool:
    """The goal: >= GOAL in ADE or in crossing F1 at every seed (for ``variant``, or for every variant)."""
    return all(max(v["ade"], v["f1"]) >= GOAL for (_, var), v in g.items() if variant is None or var == variant)


def table(rows: list[dict]) -> str:
    """The rows of :func:`compare` as a markdown table, with each visual model's gains over its seed's
    annotation-only model and the verdict on the goal per variant."""
    lines = ["| seed | model | inputs | train windows | test windows | ADE 1.5 s (px) | FDE 1.5 s (px) | crossing F1 "
             "| always crossing F1 | CV ADE (px) | train s | ADE below annotation-only | F1 above the better of both |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    g = gains(rows)
    for r in rows:
        inputs = ", ".join(("boxes", "ego", *(n for n in VISUAL if r[n])))
        gain = g.get((r["seed"], r["visual"]))
        cells = f"{100 * gain['ade']:.1f} % | {100 * gain['f1']:.0f} %" if gain else " |"
        lines.append(f"| {r['seed']} | {'visual' if r['visual'] else 'annotation-only'} | {inputs} | "
                     f"{r['train_windows']} | {r['windows']} | {r['ade']:.2f} | {r['fde']:.2f} | {r['f1']:.3f} | "
                     f"{r['always_f1']:.3f} | {r['cv_ade']:.2f} | {r['train_s']:.0f} | {cells} |")
    lines.append("")
    for variant in dict.fromkeys(r["visual"] for r in rows if r["visual"]):
        lines.append(f"goal ({' + '.join(variant)}): visual >= {100 * GOAL:.0f} % better than annotation-only in ADE "
                     f"or crossing F1 at every seed: {'met' if met(g, variant) else 'NOT met'}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", type=int, default=15, help="Sample clips (a third each train, val, test).")
    ap.add_argument("--frames", type=int, default=120, help="Frames per clip.")
    ap.add_argument("--flow", default="dis", choices=["dis", "farneback", "none"], help="Flow method (none: crops only).")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--variants", nargs="+", default=None,
                    help="Visual models to train beside the annotation-only one, each a '+'-joined subset of "
                         f"{', '.join(VISUAL)} [default: crop+flow_stats, or crop with --flow none].")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--shards", default=None, help="Reuse shards an earlier run built (under its --work).")
    ap.add_argument("--work", default=None, help="Keep the sample, shards and runs here [default: a temporary folder].")
    args = ap.parse_args()
    import torch

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work or tmp)
        t0 = time.time()
        shards = Path(args.shards) if args.shards else build_shards(work, clips=args.clips, frames=args.frames,
                                                                    flow=args.flow)
        built = time.time() - t0
        variants = args.variants or (["crop"] if args.flow == "none" else ["crop+flow_stats"])
        rows = compare(shards, work, seeds=tuple(args.seeds), epochs=args.epochs, threads=args.threads,
                       variants=tuple(tuple(v.split("+")) for v in variants))
    print(f"machine: {os.cpu_count()} CPU cores, {args.threads} torch thread(s), no GPU; load average {load:.1f} at "
          f"start, {os.getloadavg()[0]:.1f} at the end; torch {torch.__version__}")
    print(f"signal sample: {args.clips} clips x {args.frames} frames at 320x180, flow {args.flow}; shards, flow and "
          f"visual inputs built in {built:.0f} s; {args.epochs} epochs per model\n")
    print(table(rows))


if __name__ == "__main__":
    main()
