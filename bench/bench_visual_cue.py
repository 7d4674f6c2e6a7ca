"""Does the visual path learn? The annotation-only model against the visual one on the signal sample.

    python bench/bench_visual_cue.py                         # ~15-25 min on 2 busy CPU cores
    python bench/bench_visual_cue.py --seeds 0 --epochs 4    # a quick look
    python bench/bench_visual_cue.py --json rows.json        # also the figures per seed and model, as JSON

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

Every model trains with ``trajectory_reads_crossing`` (the trajectory decoder reads the crossing head's
probability at each step; ``--plain-decoder``: without it, to measure it against today's decoder).

Onset windows (:func:`model.windows.cut.onset_windows`) are those whose future holds the pedestrian's first step: its box
is the same at every observed frame and differs from it at some future frame. On this sample a waiter's
box is constant, to the pixel, until the frame after its ``decision_point`` (the first step) and moves at
every frame after it, so these are exactly the windows whose observation ends at or before the
``decision_point`` and whose horizon reaches past it. The table gives each model's ADE and FDE on them
beside constant velocity's (which predicts no motion there), and the onset goals: the visual model's ADE
on onset windows at most ``ONSET_GOAL`` x constant velocity's, and on all windows at most ``ALL_GOAL`` x,
with crossing F1 at least ``F1_GOAL``, at every seed. ``--split val`` scores the validation windows
instead of the test ones (to choose a mechanism without reading the test set). ``--json FILE`` writes,
per seed and model, ``ade``, ``fde``, ``ade_onset``, ``fde_onset``, ``cv_ade``, ``cv_ade_onset``, ``f1`` and
``n_onset`` (with the run's settings), written to a temporary name and renamed into place. Crossing F1 is
the checkpoint's as it loads, Platt-calibrated on val by the trainer; ``f1_raw`` (the last column) is the
crossing head's own probability at 0.5.

Every figure here is of the synthetic sample: none is comparable with a published JAAD result.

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
ONSET_GOAL = 0.5  # the visual model's ADE on onset windows at most this times constant velocity's, every seed
ALL_GOAL = 0.85  # ... and on all windows at most this times constant velocity's
F1_GOAL = 0.88  # ... with crossing F1 at least this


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


def train_config(shards: Path, out: Path, *, visual: tuple[str, ...], seed: int, epochs: int, threads: int,
                 reads_crossing: bool = True):
    """The one configuration every model trains with; ``visual`` names the lean visual encoders it reads
    (none: the annotation-only model; frames and flow themselves stay off: a visual model reads them through
    the visual stage's inputs); ``reads_crossing``: ``trajectory_reads_crossing``."""
    from model.network.config import LossConfig, ModelConfig, TrainConfig

    unknown = sorted(set(visual) - set(VISUAL))
    if unknown:
        raise ValueError(f"train_config: visual inputs are {VISUAL}, got {unknown}")
    return TrainConfig(
        shards=str(shards), out=str(out), inputs="observable", epochs=epochs, batch_size=8, lr=1e-3,
        train_stride=2, best_by="val_ade", seed=seed, threads=threads, device="cpu", progress=False,
        frames=False, flow=False, crop="crop" in visual, flow_stats="flow_stats" in visual,
        loss=LossConfig(trajectory="displacement", lambda_traj=10.0),
        model=ModelConfig(hidden=64, decoder_hidden=64, use_vae=False, trajectory_output="residual_cv",
                          trajectory_reads_crossing=reads_crossing),
    )


def score(checkpoint: Path, *, split: str = "test") -> dict:
    """ADE/FDE (px) and per-step crossing F1 of ``checkpoint`` (calibrated as it loads, and ``f1_raw`` with
    the crossing head's own probability) and of constant velocity on ``split``'s windows, and ADE/FDE on its
    onset windows (:func:`model.windows.cut.onset_windows`; NaN where there are none)."""
    from model.demo import onset_scores
    from model.evaluation import baselines, metrics
    from model.network.checkpoint import load_checkpoint, model_from_checkpoint
    from model.training.train import _data, evaluate

    model, config = model_from_checkpoint(load_checkpoint(checkpoint))
    data = _data(replace(config, val_split=split), progress=False)
    res = evaluate(model, config, data.val, horizon=data.horizon)
    cv = baselines.constant_velocity(data.val.obs_boxes, data.horizon)
    always = metrics.binary_metrics(data.val.future_crossing, np.ones(data.val.future_crossing.shape))["f1"]
    on = onset_scores(model, config, data.val, horizon=data.horizon)
    model.set_calibration(1.0, 0.0)  # the crossing head's own probability, before the val calibration
    raw_f1 = evaluate(model, config, data.val, horizon=data.horizon)["val_f1"]
    return {"f1_raw": raw_f1, "windows": len(data.val), "ade": res["val_ade"], "fde": res["val_fde"], "f1": res["val_f1"],
            "always_f1": always,
            "cv_ade": metrics.ade(cv, data.val.future_boxes), "cv_fde": metrics.fde(cv, data.val.future_boxes),
            "n_onset": on["windows"], "ade_onset": on["ade"], "fde_onset": on["fde"],
            "cv_ade_onset": on["cv_ade"], "cv_fde_onset": on["cv_fde"],
            "crop": model.config.use_crop, "flow_stats": model.config.use_flow_stats,
            "reads_crossing": model.config.trajectory_reads_crossing}


def compare(shards: Path, work: Path, *, seeds=(0, 1), epochs: int = 12, threads: int = 1,
            variants: tuple[tuple[str, ...], ...] = (("crop",),), reads_crossing: bool = True,
            split: str = "test") -> list[dict]:
    """Per seed, the annotation-only model and one visual model per variant (a tuple of :data:`VISUAL`
    names), each trained by :func:`train_config` and scored on ``split``; a row's ``visual`` is its variant,
    () for the annotation-only model."""
    from model.training.train import run_train

    rows = []
    for seed in seeds:
        for visual in ((), *variants):
            out = work / f"run_{'+'.join(visual) or 'boxes'}_s{seed}"
            t0 = time.time()
            result = run_train(train_config(shards, out, visual=visual, seed=seed, epochs=epochs, threads=threads,
                                            reads_crossing=reads_crossing))
            rows.append({"seed": seed, "visual": visual, "train_s": time.time() - t0,
                         "train_windows": result.train_windows, **score(result.best, split=split)})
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


def onset_met(rows: list[dict], variant: tuple[str, ...]) -> dict[str, bool]:
    """The onset goals for ``variant``'s rows, each at every seed: ``onset`` (ADE on onset windows <=
    ONSET_GOAL x constant velocity's) and ``all`` (ADE <= ALL_GOAL x constant velocity's, F1 >= F1_GOAL;
    ``all_uncalibrated``: the same with the uncalibrated F1)."""
    mine = [r for r in rows if r["visual"] == variant]
    return {"onset": bool(mine) and all(r["ade_onset"] <= ONSET_GOAL * r["cv_ade_onset"] for r in mine),
            "all": bool(mine) and all(r["ade"] <= ALL_GOAL * r["cv_ade"] and r["f1"] >= F1_GOAL for r in mine),
            "all_uncalibrated": bool(mine) and all(r["ade"] <= ALL_GOAL * r["cv_ade"] and r["f1_raw"] >= F1_GOAL
                                                   for r in mine)}


def json_rows(rows: list[dict]) -> list[dict]:
    """:func:`compare`'s rows as plain JSON values: per seed and model, the figures ``--json`` writes."""
    keys = ("ade", "fde", "ade_onset", "fde_onset", "cv_ade", "cv_fde", "cv_ade_onset", "cv_fde_onset", "f1",
            "f1_raw", "always_f1", "n_onset", "windows", "train_windows", "train_s", "reads_crossing")
    return [{"seed": r["seed"], "model": "visual" if r["visual"] else "annotation-only",
             "inputs": ["boxes", "ego", *r["visual"]],
             **{k: (None if isinstance(r[k], float) and not np.isfinite(r[k]) else r[k]) for k in keys}}
            for r in rows]


def onset_table(rows: list[dict]) -> str:
    """ADE and FDE on the onset windows, every model beside constant velocity, and the onset goals' verdicts."""
    lines = ["| seed | model | onset windows | ADE onset (px) | CV ADE onset (px) | ADE / CV | FDE onset (px) "
             "| CV FDE onset (px) | ADE all / CV | crossing F1 | crossing F1 uncalibrated |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = "+".join(r["visual"]) or "annotation-only"
        lines.append(f"| {r['seed']} | {name} | {r['n_onset']} | {r['ade_onset']:.2f} | {r['cv_ade_onset']:.2f} | "
                     f"{r['ade_onset'] / r['cv_ade_onset']:.2f} | {r['fde_onset']:.2f} | {r['cv_fde_onset']:.2f} | "
                     f"{r['ade'] / r['cv_ade']:.2f} | {r['f1']:.3f} | {r['f1_raw']:.3f} |")
    lines.append("")
    for variant in dict.fromkeys(r["visual"] for r in rows if r["visual"]):
        ok = onset_met(rows, variant)
        lines.append(f"goal ({' + '.join(variant)}): ADE on onset windows <= {ONSET_GOAL} x constant velocity's at "
                     f"every seed: {'met' if ok['onset'] else 'NOT met'}; on all windows <= {ALL_GOAL} x with "
                     f"crossing F1 >= {F1_GOAL}: {'met' if ok['all'] else 'NOT met'} (with the uncalibrated F1: "
                     f"{'met' if ok['all_uncalibrated'] else 'NOT met'})")
    return "\n".join(lines)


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
    ap.add_argument("--split", default="test", choices=["test", "val"],
                    help="Score on these windows (val: to choose between mechanisms without the test set).")
    ap.add_argument("--plain-decoder", action="store_true",
                    help="Train without trajectory_reads_crossing (the decoder as it was before the option).")
    ap.add_argument("--json", default=None, help="Also write the figures per seed and model to this JSON file.")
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
                       variants=tuple(tuple(v.split("+")) for v in variants), reads_crossing=not args.plain_decoder,
                       split=args.split)
    print(f"machine: {os.cpu_count()} CPU cores, {args.threads} torch thread(s), no GPU; load average {load:.1f} at "
          f"start, {os.getloadavg()[0]:.1f} at the end; torch {torch.__version__}")
    print(f"signal sample: {args.clips} clips x {args.frames} frames at 320x180, flow {args.flow}; shards, flow and "
          f"visual inputs built in {built:.0f} s; {args.epochs} epochs per model; trajectory_reads_crossing "
          f"{'off' if args.plain_decoder else 'on'}; scored on the {args.split} windows (synthetic figures, not "
          f"comparable with published JAAD results)\n")
    print(table(rows))
    print("\nOnset windows (the future holds the first step):\n")
    print(onset_table(rows))
    if args.json:
        from pipeline.atomic import write_json_atomic

        write_json_atomic(Path(args.json), {"clips": args.clips, "frames": args.frames, "flow": args.flow,
                                            "epochs": args.epochs, "split": args.split,
                                            "trajectory_reads_crossing": not args.plain_decoder,
                                            "synthetic": True, "rows": json_rows(rows)})


if __name__ == "__main__":
    main()
