"""The demo: the whole job on the built-in synthetic sample, on a CPU, without a download.

:func:`run_demo` writes the sample dataset (a tiny JAAD, see
:mod:`pipeline.sample`) in its "signal" scenario: pedestrians wait on the
curbs, and those who will cross raise a yellow sign 1.5 s before their first
step, which only the camera shows. It extracts shards with frames, computes
optical flow (RAFT when its weights are already on disk, otherwise Farneback,
and says which), cuts the lean visual inputs (``ptinet-prep visual``: the
pedestrian crop and flow statistics), trains the lean preset (``ptinet train``'s
default) on what a car has online plus those visual inputs, evaluates it beside
the baselines on the test split, and renders the window where the most happens,
its video and the training curves. The summary says what each model read: the
baselines see boxes (and annotations) only, so only the model can see the sign.
The model trains in batches of :data:`BATCH_SIZE` and its trajectory decoder
reads its crossing head's probability (``trajectory_reads_crossing``), so a
start the sign foretells moves its path:
the summary gives its ADE on the onset windows (whose future holds the first
step, :func:`model.windows.cut.onset_windows`) beside constant velocity's, and the
figure shows the onset window that moves most.
Everything lands under ``DemoConfig.out``; a rerun resumes every stage (training
continues from the run's ``last.pt``).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.extract import ExtractConfig, run_extract
from pipeline.flow import FlowConfig, run_flow
from pipeline.raft import find_weights
from pipeline.sample import SampleConfig, write_sample
from pipeline.visual import VisualConfig, run_visual

from model.network.config import TrainConfig, preset_config, preset_values
from model.evaluation.evaluate import EvaluateConfig, run_evaluate
from model.evaluation.render import RenderConfig, busiest_window, plot_training_curves, run_render
from model.evaluation.report import write_json, write_markdown
from model.training.train import run_train

RAFT_MODEL = "raft_small"
# Shard bytes per pedestrian and clip frame with frames, Farneback flow and the visual inputs: the default
# demo (6 clips x 150 frames, 6 pedestrians a clip) wrote 1.73 GB of shards (1729947217 bytes, 2026-12-20).
# Each pedestrian's shard holds its own copy of the clip's frames and flow, which the visual stage reads.
SHARD_BYTES_PER_TRACK_FRAME = 1729947217 / (6 * 150 * 6)
PEDESTRIANS_PER_CLIP = 6  # the signal scenario's (pipeline.sample)
WINDOW_SET = "1.5s"  # the summary's horizon: the longest, where the sign is up before the first step
# The sample has a few hundred training windows, where the lean preset's batches of 32 (chosen on JAAD's
# thousands) leave the crossing velocity too few optimiser steps to learn a walk's speed in its 10 epochs.
BATCH_SIZE = 8


@dataclass(frozen=True)
class DemoConfig:
    """The demo's sizes. ``epochs`` 0 is the lean preset's; ``tiny`` shrinks the network (tests)."""

    out: Path = Path("demo_out")
    epochs: int = 0
    clips: int = 6
    frames: int = 150
    width: int = 640
    height: int = 360
    samples: int = 0
    tiny: bool = False
    threads: int = 0
    device: str = "auto"  # where the network (and RAFT) runs: auto, cpu, cuda or cuda:N
    progress: bool = True
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
        if self.epochs < 0:
            raise ValueError(f"DemoConfig.epochs must be >= 0 (0: the lean preset's), got {self.epochs}")
        if self.clips < 3:
            raise ValueError(f"DemoConfig.clips must be >= 3 (one each for train, val and test), got {self.clips}")

    def train_config(self, shards: Path, run: Path) -> TrainConfig:
        """The lean preset (what ``ptinet train shards/`` trains) on the observable inputs and the lean
        visual encoders, with the trajectory decoder reading the crossing probability and batches of
        :data:`BATCH_SIZE`; the tiny network for tests."""
        size = dict(hidden=16, decoder_hidden=16, attributes_hidden=8) if self.tiny else {}
        return preset_config("lean", shards=str(shards), out=str(run), inputs="observable", frames=False, flow=False,
                             crop=True, flow_stats=True, epochs=self.epochs or preset_values("lean", "ptinet")["epochs"],
                             seed=self.seed, threads=self.threads, device=self.device, progress=self.progress,
                             resume=(run / "last.pt").exists(), trajectory_reads_crossing=True,
                             batch_size=BATCH_SIZE, **size)


@dataclass
class DemoResult:
    out: Path
    data_root: Path
    shards: Path
    run: Path
    checkpoint: Path
    flow_method: str
    evaluation_json: Path
    evaluation_md: Path
    figure: Path
    video: Path
    curves: Path
    lines: list[str] = field(default_factory=list)
    crossing: dict = field(default_factory=dict)  # beside_best_baseline's numbers at WINDOW_SET
    onset: dict = field(default_factory=dict)  # onset_ade's numbers

    def summary(self) -> str:
        paths = [("sample dataset (JAAD layout)", self.data_root), ("shards (frames, flow, crops)", self.shards),
                 ("training run (checkpoints, metrics.jsonl)", self.run), ("evaluation (JSON)", self.evaluation_json),
                 ("evaluation (Markdown)", self.evaluation_md), ("window figure", self.figure),
                 ("window video", self.video), ("training curves", self.curves)]
        return "\n".join([*self.lines, "", "Where everything is:", *(f"  {name}: {p}" for name, p in paths)])


def choose_flow() -> tuple[str, str]:
    """(method, line saying why): RAFT when torchvision's cached weights are found, else Farneback."""
    weights = find_weights(RAFT_MODEL)
    if weights is not None:
        return "raft", f"flow: RAFT ({RAFT_MODEL}) with the weights found at {weights}"
    return "farneback", (f"flow: no {RAFT_MODEL} weights on this machine (nothing is downloaded), so OpenCV "
                         "Farneback is used instead; `ptinet-prep flow --method raft --weights FILE` uses RAFT")


def ordered(a: float, b: float, *, digits: int, most: int = 4) -> tuple[str, str, str]:
    """``a`` and ``b`` with the fewest digits (at least ``digits``, at most ``most``) that tell them apart, and
    ``" (ties)"`` where even ``most`` do not: two figures printed alike must not look like a tie they are not."""
    for d in range(digits, most + 1):
        if round(a, d) != round(b, d):
            return f"{a:.{d}f}", f"{b:.{d}f}", ""
    return f"{a:.{digits}f}", f"{b:.{digits}f}", " (ties)"


def beside_best_baseline(results: list[dict], window_set: str = WINDOW_SET) -> tuple[list[str], dict]:
    """The model beside the best baseline on the same ``window_set`` windows, each with what it read: per-window
    crossing F1 (at each method's val threshold) against the best intention baseline's and "always crossing"'s,
    and ADE against the best trajectory baseline's. Lines, and the F1s (``model``, ``baseline``, ``always``)."""
    rows = [r for r in results if r["window_set"] == window_set and r["decoding"] == "deterministic"]
    model = next(r for r in rows if r["source"] == "checkpoint")
    lines, numbers = [], {}
    if model["intention"]:
        intent = [r for r in rows if r["source"] == "baseline" and r["intention"] and r["method"] != "majority_class"]
        best = max(intent, key=lambda r: r["intention"]["per_window"]["f1"])
        always = 2 * model["intention"]["per_window"]["positive_rate"] / (1 + model["intention"]["per_window"]["positive_rate"])
        numbers = {"model": model["intention"]["per_window"]["f1"], "baseline": best["intention"]["per_window"]["f1"],
                   "always": always}
        ours, theirs, tie = ordered(numbers["model"], numbers["baseline"], digits=2)
        lines.append(f"crossing F1 ({window_set}, per window, {model['n_windows']} windows): model "
                     f"{ours} [reads {model['inputs']}]; best baseline {best['method']} "
                     f"{theirs} [reads {best['inputs']}]{tie}; always crossing {always:.2f}")
    traj = [r for r in rows if r["source"] == "baseline" and r["trajectory"]]
    if model["trajectory"] and traj:
        best = min(traj, key=lambda r: r["trajectory"]["ADE"])
        ours, theirs, tie = ordered(model["trajectory"]["ADE"], best["trajectory"]["ADE"], digits=1)
        lines.append(f"ADE ({window_set}): model {ours} px; best baseline {best['method']} "
                     f"{theirs} px [reads {best['inputs']}]{tie}")
    return lines, numbers


def onset_scores(model, config, windows, *, horizon: int) -> dict:
    """ADE and FDE (px) of ``model`` (of run ``config``) and of constant velocity on the onset windows among
    ``windows`` (those whose future holds the first step, :func:`model.windows.cut.onset_windows`): ``ade``,
    ``fde``, ``cv_ade``, ``cv_fde`` (NaN where there is no such window) and ``windows``."""
    from model.evaluation import baselines, metrics
    from model.training.train import evaluate
    from model.windows.cut import onset_windows

    onset = windows.subset(np.flatnonzero(onset_windows(windows)))
    if not len(onset):
        return {**dict.fromkeys(("ade", "fde", "cv_ade", "cv_fde"), float("nan")), "windows": 0}
    cv = baselines.constant_velocity(onset.obs_boxes, horizon)
    ours = evaluate(model, config, onset, horizon=horizon)
    return {"ade": ours["val_ade"], "fde": ours["val_fde"], "cv_ade": metrics.ade(cv, onset.future_boxes),
            "cv_fde": metrics.fde(cv, onset.future_boxes), "windows": len(onset)}


def onset_ade(checkpoint: Path, *, split: str = "test") -> dict:
    """ADE (px) of ``checkpoint`` and of constant velocity on ``split``'s onset windows at the checkpoint's
    own horizon and protocol (:func:`onset_scores`): ``model``, ``cv`` and ``windows``."""
    from dataclasses import replace

    from model.network.checkpoint import load_checkpoint, model_from_checkpoint
    from model.training.train import _data

    model, config = model_from_checkpoint(load_checkpoint(checkpoint))
    data = _data(replace(config, val_split=split, resume=False, progress=False), progress=False)
    onset = onset_scores(model, config, data.val, horizon=data.horizon)
    return {"model": onset["ade"], "cv": onset["cv_ade"], "windows": onset["windows"]}


def disk_estimate(config: DemoConfig) -> tuple[float, float]:
    """(shard bytes, checkpoint bytes) the demo writes: shards from :data:`SHARD_BYTES_PER_TRACK_FRAME`,
    checkpoints from the network's size (``best.pt`` and ``last.pt``, each the float32 weights and
    Adam's two moments)."""
    import data_manifest

    from model.network.config import ANNOTATED_GROUPS, ModelConfig
    from model.network.ptinet import build_ptinet

    train = config.train_config(Path("shards"), Path("run"))
    arch = {k: v for k, v in train.model.__dict__.items() if not k.endswith("_columns")}
    if train.inputs == "observable":  # as the trainer builds it: no encoder of an annotated group
        arch.update({f"use_{g}": False for g in ANNOTATED_GROUPS})
    net = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **{**arch, "use_crop": True,
                                                                             "use_flow_stats": True}))
    params = sum(p.numel() for p in net.parameters())
    shards = config.clips * PEDESTRIANS_PER_CLIP * config.frames * SHARD_BYTES_PER_TRACK_FRAME
    return shards, 2 * 3 * 4 * params


def run_demo(config: DemoConfig, *, say=print) -> DemoResult:
    """Run every stage into ``config.out`` and return where the outputs are."""
    out = config.out
    data_root, shards, run = out / "JAAD", out / "shards", out / "run"
    lines = []

    def note(line: str) -> None:
        lines.append(line)
        say(line)

    shard_bytes, checkpoint_bytes = disk_estimate(config)
    probe = next((p for p in (out, *out.resolve().parents) if p.exists()), Path("/"))
    note(f"disk: the demo writes about {(shard_bytes + checkpoint_bytes) / 1e9:.1f} GB under {out} "
         f"({shard_bytes / 1e6:.0f} MB of shards with frames, flow and crops, {checkpoint_bytes / 1e6:.0f} MB for "
         f"best.pt and last.pt); {shutil.disk_usage(probe).free / 1e9:.1f} GB are free there; fewer `--clips` or "
         "`--frames` make the shards smaller")

    write_sample(SampleConfig(out=data_root, clips=config.clips, frames=config.frames, width=config.width,
                              height=config.height, seed=config.seed, visual_cue="signal"))
    note(f"sample: {config.clips} synthetic clips of {config.frames} frames ({config.width}x{config.height}) in "
         f"{data_root}; pedestrians who will cross raise a yellow sign 1.5 s before their first step, which only "
         "the camera shows")
    extract = run_extract(ExtractConfig(dataset="jaad", root=data_root, out=shards, frames=True, verbose=config.progress))
    if not extract.ok:
        raise RuntimeError("extract failed:\n" + extract.summary())
    note("extract: " + extract.summary().splitlines()[0])
    method, why = choose_flow()
    note(why)
    flow = run_flow(FlowConfig(out=shards, method=method, model=RAFT_MODEL, threads=config.threads,
                               device=config.device, progress=config.progress))
    if not flow.ok:
        raise RuntimeError("flow failed:\n" + flow.summary())
    note(flow.summary().splitlines()[0])
    visual = run_visual(VisualConfig(out=shards, progress=config.progress))
    if not visual.ok:
        raise RuntimeError("visual failed:\n" + visual.summary())
    note(visual.summary().splitlines()[0])
    trained = run_train(config.train_config(shards, run))
    note(f"train (the lean preset in batches of {BATCH_SIZE}, observable inputs + crop + flow statistics, the "
         f"trajectory reading the crossing probability): {trained.epochs_done} epoch{'s' * (trained.epochs_done != 1)} on "
         f"{trained.train_windows} windows (val {trained.val_windows}), best {trained.best_by} {trained.best_score:.4f}")
    result = run_evaluate(EvaluateConfig(shards=shards, checkpoint=trained.best, split="test", samples=config.samples,
                                         threshold=None, progress=config.progress, threads=config.threads,
                                         device=config.device))
    eval_json, eval_md = out / "evaluation.json", out / "evaluation.md"
    write_json(result, eval_json)
    write_markdown(result, eval_md)
    lines_out, crossing = beside_best_baseline(result.results)
    note("evaluate (test split, ptinet protocol, thresholds chosen on val; synthetic sample: no published figure "
         "applies):")
    for line in lines_out:
        note("  " + line)
    onset = onset_ade(trained.best)
    note(f"  ADE on the {onset['windows']} onset windows ({WINDOW_SET}, the first step in the future): model "
         f"{onset['model']:.1f} px; constant velocity {onset['cv']:.1f} px" if onset["windows"] else
         f"  ADE on the onset windows ({WINDOW_SET}, the first step in the future): no test window has one")
    figure, video, curves = out / "figure.png", out / "figure.mp4", out / "curves.png"
    clip, ped_id, index = busiest_window(shards, onset=True)
    rendered = run_render(RenderConfig(shards=shards, out=figure, video=video, checkpoint=trained.best, clip=clip,
                                       ped_id=ped_id, index=index, threads=config.threads,
                                       device=config.device))
    plot_training_curves(run / "metrics.jsonl", curves)
    note(f"render: {rendered.clip} pedestrian {rendered.ped_id} from frame {rendered.first_frame} (the onset test "
         f"window that moves most) on the {'stored frame' if rendered.on_frames else 'plain canvas'}")
    return DemoResult(out=out, data_root=data_root, shards=shards, run=run, checkpoint=trained.best, flow_method=method,
                      evaluation_json=eval_json, evaluation_md=eval_md, figure=figure, video=video, curves=curves,
                      lines=lines, crossing=crossing, onset=onset)
