"""The demo: the whole job on the built-in synthetic sample, on a CPU, without a download.

:func:`run_demo` writes the sample dataset (a tiny JAAD, see
:mod:`pipeline.sample`), extracts shards with frames, computes optical flow
(RAFT when its weights are already on disk, otherwise Farneback, and says
which), trains a small PTINet for a few epochs, evaluates it beside the
baselines on the test split, and renders a window figure, its video and the
training curves. Everything lands under ``DemoConfig.out``; a rerun resumes
every stage (training continues from the run's ``last.pt``).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.extract import ExtractConfig, run_extract
from pipeline.flow import FlowConfig, run_flow
from pipeline.raft import find_weights
from pipeline.sample import SampleConfig, write_sample

from .config import ModelConfig, TrainConfig
from .evaluate import EvaluateConfig, run_evaluate
from .render import RenderConfig, plot_training_curves, run_render
from .report import write_json, write_markdown
from .train import run_train

RAFT_MODEL = "raft_small"
# Shard bytes per clip frame with frames and Farneback flow: the default demo (6 clips x 150 frames)
# wrote 809 MB of shards (at commit e9e4f1c). The frames are what a demo of frames and flow needs, so
# the demo says what it will write rather than writing less.
SHARD_BYTES_PER_CLIP_FRAME = 0.9e6


@dataclass(frozen=True)
class DemoConfig:
    """The demo's sizes. ``tiny`` shrinks the network further (tests).

    Training uses learning rate 1e-3 and batch size 8 (the paper: 1e-4 and 4) so
    that a few epochs on the small sample already show the loss falling.
    """

    out: Path = Path("demo_out")
    epochs: int = 3
    clips: int = 6
    frames: int = 150
    width: int = 640
    height: int = 360
    samples: int = 0
    tiny: bool = False
    threads: int = 0
    progress: bool = True
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "out", Path(self.out))
        for name in ("epochs", "clips"):
            if getattr(self, name) < 1:
                raise ValueError(f"DemoConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.clips < 3:
            raise ValueError(f"DemoConfig.clips must be >= 3 (one each for train, val and test), got {self.clips}")

    def model(self) -> ModelConfig:
        """A small PTINet with every input on: ResNet-18 on the flow, frames and flow pooled 8x
        (to 30x52: the flow ResNet is most of the demo's CPU time; 4x made training 40 % slower)."""
        size = dict(hidden=16, latent=8, decoder_hidden=16, attributes_hidden=8, frame_feature=16, flow_feature=16,
                    conv_filters=4) if self.tiny else dict(hidden=64, latent=16, decoder_hidden=64, attributes_hidden=16,
                                                            frame_feature=64, flow_feature=64, conv_filters=8)
        return ModelConfig(**size, flow_backbone="resnet18", frame_downsample=8, flow_downsample=8)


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

    def summary(self) -> str:
        paths = [("sample dataset (JAAD layout)", self.data_root), ("shards (frames + flow)", self.shards),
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


def beside_best_baseline(results: list[dict]) -> list[str]:
    """Per window set: the model's deterministic ADE beside the best (lowest-ADE) trajectory baseline's
    on the same windows, e.g. ``0.5s: model ADE 5.7 px, constant_velocity 1.2 px (best baseline), 37 windows``."""
    lines = []
    for r in results:
        if r["source"] != "checkpoint" or r["decoding"] != "deterministic" or not r["trajectory"]:
            continue
        peers = [b for b in results if b["source"] == "baseline" and b["window_set"] == r["window_set"]
                 and b["trajectory"] and b["decoding"] == "deterministic"]
        line = f"{r['window_set']}: model ADE {r['trajectory']['ADE']:.1f} px"
        if peers:
            best = min(peers, key=lambda b: b["trajectory"]["ADE"])
            line += f", {best['method']} {best['trajectory']['ADE']:.1f} px (best baseline)"
        lines.append(f"{line}, {r['n_windows']} windows")
    return lines


def disk_estimate(config: DemoConfig) -> tuple[float, float]:
    """(shard bytes, checkpoint bytes) the demo writes: shards from :data:`SHARD_BYTES_PER_CLIP_FRAME`,
    checkpoints from the network's size (``best.pt`` and ``last.pt``, each the float32 weights and
    Adam's two moments)."""
    import data_manifest

    from .network import PTINet

    arch = {k: v for k, v in config.model().__dict__.items() if not k.endswith("_columns")}
    net = PTINet(config=ModelConfig.for_manifest(data_manifest.load("jaad"), **{**arch, "use_frames": True,
                                                                              "use_flow": True}))
    params = sum(p.numel() for p in net.parameters())
    return config.clips * config.frames * SHARD_BYTES_PER_CLIP_FRAME, 2 * 3 * 4 * params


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
         f"({shard_bytes / 1e6:.0f} MB of shards with frames and flow, {checkpoint_bytes / 1e6:.0f} MB for best.pt "
         f"and last.pt); {shutil.disk_usage(probe).free / 1e9:.1f} GB are free there; fewer `--clips` or `--frames` make "
         "the shards smaller (the flow ResNet-18 is most of each checkpoint)")

    write_sample(SampleConfig(out=data_root, clips=config.clips, frames=config.frames, width=config.width,
                              height=config.height, seed=config.seed))
    note(f"sample: {config.clips} synthetic clips of {config.frames} frames ({config.width}x{config.height}) in {data_root}")
    extract = run_extract(ExtractConfig(dataset="jaad", root=data_root, out=shards, frames=True, verbose=config.progress))
    if not extract.ok:
        raise RuntimeError("extract failed:\n" + extract.summary())
    note("extract: " + extract.summary().splitlines()[0])
    method, why = choose_flow()
    note(why)
    flow = run_flow(FlowConfig(out=shards, method=method, model=RAFT_MODEL, threads=config.threads,
                               progress=config.progress))
    if not flow.ok:
        raise RuntimeError("flow failed:\n" + flow.summary())
    note(flow.summary().splitlines()[0])
    train_config = TrainConfig(shards=str(shards), out=str(run), epochs=config.epochs, batch_size=8, lr=1e-3,
                               seed=config.seed, threads=config.threads, progress=config.progress,
                               resume=(run / "last.pt").exists(), model=config.model())
    trained = run_train(train_config)
    note(f"train: {trained.epochs_done} epochs on {trained.train_windows} windows (val {trained.val_windows}), "
         f"best {trained.best_by} {trained.best_score:.4f}")
    result = run_evaluate(EvaluateConfig(shards=shards, checkpoint=trained.best, split="test", samples=config.samples,
                                         progress=config.progress, threads=config.threads))
    eval_json, eval_md = out / "evaluation.json", out / "evaluation.md"
    write_json(result, eval_json)
    write_markdown(result, eval_md)
    note("evaluate (test split, ptinet protocol, synthetic sample: no published figure applies): "
         + "; ".join(beside_best_baseline(result.results)))
    figure, video, curves = out / "figure.png", out / "figure.mp4", out / "curves.png"
    rendered = run_render(RenderConfig(shards=shards, out=figure, video=video, checkpoint=trained.best,
                                       threads=config.threads))
    plot_training_curves(run / "metrics.jsonl", curves)
    note(f"render: {rendered.clip} pedestrian {rendered.ped_id} from frame {rendered.first_frame}"
         f" on the {'stored frame' if rendered.on_frames else 'plain canvas'}")
    return DemoResult(out=out, data_root=data_root, shards=shards, run=run, checkpoint=trained.best, flow_method=method,
                      evaluation_json=eval_json, evaluation_md=eval_md, figure=figure, video=video, curves=curves,
                      lines=lines)
