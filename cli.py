"""Command line: ``ptinet-prep`` (offline pipeline stages) and ``ptinet`` (train, evaluate, demo).

This module only parses options into the stages' frozen config dataclasses and
prints their results; the stages know nothing of click.
"""
from __future__ import annotations

import functools
import signal
import sys
import time
from dataclasses import MISSING
from dataclasses import fields as dataclass_fields
from pathlib import Path

import click
from click.core import ParameterSource

from model.config import (BEST_BY, BOX_INPUTS, CONTEXT_GROUPS, CROSSING_HEADS, CROSSING_TARGETS, DECODER_FEATURES, FLOW_BACKBONES,
                          FLOW_TEMPORALS, INPUT_SETS, PRESETS, TRAIN_PROTOCOLS, TRAJECTORY_LOSSES, TRAJECTORY_OUTPUTS,
                          LossConfig, ModelConfig, TrainConfig, config_from_fields, preset_values)
from model.protocols import PROTOCOLS


def _manifest_choices() -> tuple[list[str], list[str]]:
    """Every split scheme of every dataset's manifest, and the split names, for the options' choices."""
    import data_manifest

    schemes = sorted({s for d in data_manifest.DATASETS for s in data_manifest.load(d).split_schemes})
    return schemes, list(data_manifest.SPLITS)


SPLIT_SCHEMES, SPLIT_NAMES = _manifest_choices()
SCHEME_HELP = "Split scheme of the data manifest (data_manifest/<dataset>.json)"


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def prep():
    """Offline pipeline: dataset annotations and videos -> per-track HDF5 shards.

    \b
    Typical run:
      ptinet-prep extract --dataset jaad     # data/JAAD -> shards/
      ptinet-prep flow --method dis          # optical flow into shards/ (no weights needed;
                                             #   --method raft reads torchvision's RAFT weights)
      ptinet-prep status                     # what is done, failed, pending
    """


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """PTINet: train on shards, evaluate on stated protocols, run the demo."""


def plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


# Units of the trainer's metrics.jsonl keys as printed (losses and F1 have none).
METRIC_UNITS = {"val_ade": "px", "val_fde": "px", "time_s": "s", "samples_per_s": "samples/s"}


def unit_of(key: str) -> str:
    return f" {METRIC_UNITS[key]}" if key in METRIC_UNITS else ""


def fail(message: str, code: int = 2) -> None:
    click.secho(f"error: {message}", fg="red", err=True)
    sys.exit(code)


# pipeline.device.DEFAULT_THREADS, measured by bench/bench_threads.py (README, "Threads").
THREADS_HELP = ("Torch CPU threads; 0 = the default, 1 (on a shared 2-core machine 2 threads ran 5-10x slower; "
                "README, Threads).")


def interruptible(what):
    """Ctrl-C (SIGINT) ends the decorated command with exit status 130, no traceback, and one line on
    stderr: ``what(params)``, what was finished and how a rerun goes on. Goes under the click options."""
    def wrap(fn):
        @functools.wraps(fn)
        def run(**params):
            try:
                return fn(**params)
            except KeyboardInterrupt:
                # A second Ctrl-C (or the one the terminal sends every process of the group) must not
                # break the interpreter's shutdown (joblib's and tqdm's finalisers) with a traceback.
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                click.echo(f"\ninterrupted: {what(params)}", err=True)
                sys.exit(130)
        return run
    return wrap


def _stage_interrupted(stage: str, out) -> str:
    """What an interrupted extract or flow run leaves: its clips done so far (resume records)."""
    from pipeline.resume import ResumeLog

    done = sum(r.status == "done" for r in ResumeLog(Path(out), stage).records())
    return (f"{plural(done, 'clip')} done in {out} so far (each one's shards complete); rerunning the same "
            f"command resumes with the clips not done")


# --- prep: extract, status, verify -------------------------------------------------------------

def _part(ctx, param, value: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in value.split("/"))
    except ValueError:
        raise click.BadParameter(f"expected K/N such as 1/4, got {value!r}") from None
    if not (n >= 1 and 1 <= k <= n):
        raise click.BadParameter(f"expected 1 <= K <= N, got {value!r}")
    return k, n


@prep.command("extract")
@click.option("--dataset", type=click.Choice(["jaad", "pie", "titan"]), required=True, help="Which dataset.")
@click.option("--root", type=click.Path(file_okay=False), default=None,
              help="Dataset folder [default: data/JAAD, data/PIE or data/TITAN, or $PTINET_<DATASET>_ROOT].")
@click.option("--out", type=click.Path(file_okay=False), default="shards", show_default=True,
              help="Output folder for the shards and the resume records.")
@click.option("--split", "splits", multiple=True, type=click.Choice(["train", "val", "test", "none"]),
              help="Keep clips of this split (repeatable) [default: every clip].")
@click.option("--split-scheme", type=click.Choice(SPLIT_SCHEMES), default="default", show_default=True,
              help=f"{SCHEME_HELP} that --split refers to.")
@click.option("--clips", multiple=True, help="Only these clips (repeatable or comma-separated).")
@click.option("--all-pedestrians/--behavioural-only", default=False, show_default=True,
              help="Also write bystanders (JAAD 'ped'), with unknown behaviour codes.")
@click.option("--titan-crossing-rule", type=click.Choice(["simple_context", "ptinet"]), default=None,
              help="TITAN only: crossing from 'Simple Context' (default) or the PTINet code's reading "
                   "(walking or running counts as crossing). See data_manifest/titan.json.")
@click.option("--frames/--no-frames", default=True, show_default=True,
              help="Store the 240x420 RGB frames when videos are present.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Parallel workers, one video each.")
@click.option("--backend", type=click.Choice(["loky", "threading", "multiprocessing", "dask"]), default="loky",
              show_default=True, help="joblib backend (dask needs: pip install 'ptinet[dask]').")
@click.option("--part", default="1/1", show_default=True, callback=_part,
              help="Do part K of N: clip i of the sorted selection goes to part i % N + 1.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Plan summary and progress bars.")
@click.option("--shard-delay", type=float, default=0.0, hidden=True)  # test aid: sleep after each shard
@interruptible(lambda p: _stage_interrupted("extract", p["out"]))
def extract_cmd(dataset, root, out, splits, split_scheme, clips, all_pedestrians, titan_crossing_rule, frames, jobs,
                backend, part, progress, shard_delay):
    """Write one HDF5 shard per track segment, with frames when videos are present.

    Resumable: a rerun skips clips whose inputs are unchanged and whose shards
    verify, and redoes failed, changed or missing ones. Exit code 1 when any
    clip failed (the others are still written), 2 on bad usage or missing data.
    """
    from pipeline.extract import DatasetNotFound, ExtractConfig, run_extract
    from pipeline.resume import StageBusy

    clip_list = tuple(c for item in clips for c in item.split(",") if c)
    try:
        config = ExtractConfig(dataset=dataset, root=root, out=out, splits=splits, split_scheme=split_scheme,
                               clips=clip_list, all_pedestrians=all_pedestrians,
                               crossing_rule=titan_crossing_rule, frames=frames, jobs=jobs,
                               backend=backend, part=part, verbose=progress, shard_delay_s=shard_delay)
        result = run_extract(config)
    except (DatasetNotFound, StageBusy, ValueError) as e:
        fail(str(e))
    if not progress:  # with progress the stage has printed its plan and these notes already
        for note in result.plan.notes:
            click.echo(f"note: {note}")
    click.echo(result.summary())
    sys.exit(0 if result.ok else 1)


@prep.command("status")
@click.argument("out", type=click.Path(file_okay=False), default="shards")
@click.option("--json", "as_json", is_flag=True, help="Print the same as JSON, for scripts.")
@click.option("--tracks", is_flag=True,
              help="List every pedestrian segment instead: clip, ped_id, first and last annotated frame, split "
                   "(default scheme) and behavioural; the rows a `ptinet predict --windows` file may name.")
def status_cmd(out, as_json, tracks):
    """Show what each stage has done in OUT, and what the shards hold.

    Per stage: done, failed (with the error) and pending clips; per split of
    the default scheme: clips, pedestrians, segments and frames. OUT defaults
    to shards/. A missing OUT is an error (exit 2); one that holds neither
    shards nor stage records says so and exits 1.
    """
    import json

    from pipeline.status import format_status, format_tracks, stage_status, track_table

    if not Path(out).is_dir():
        fail(f"{out}: no such folder (expected the output of `ptinet-prep extract`; give its folder as OUT)")
    if tracks:
        rows = track_table(Path(out))
        if not rows:
            fail(f"{out}: no shards (*.h5)", code=1)
        click.echo(json.dumps(rows, indent=1) if as_json else format_tracks(rows))
        return
    st = stage_status(out)
    click.echo(json.dumps(st, indent=1) if as_json else format_status(st))
    if not st["shards"] and not st["stages"]:
        click.echo(f"{out}: nothing here yet: `ptinet-prep extract --out {out}` writes shards", err=True)
        sys.exit(1)


@prep.command("verify")
@click.argument("out", type=click.Path(file_okay=False), default="shards")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over the shards.")
def verify_cmd(out, progress):
    """Check every shard in OUT against its checksum, and the stages' records for clips not finished.

    Names the corrupt or truncated shards, and the clips an interrupted or
    failed extract or flow run left pending or failed (shards never written
    cannot fail a checksum); exit code 1 when any is bad or unfinished. OUT
    defaults to shards/.
    """
    from pipeline.status import verify_shards

    try:
        report = verify_shards(out, progress=progress)
    except FileNotFoundError as e:
        fail(str(e))
    click.echo(report.summary())
    sys.exit(0 if report.ok else 1)



# --- prep: flow --------------------------------------------------------------------------------

@prep.command("flow")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path), default="shards")
@click.option("--method", type=click.Choice(["raft", "farneback", "dis"]), default="raft", show_default=True,
              help="RAFT (torchvision, needs weights) or OpenCV Farneback / DIS (no weights).")
@click.option("--model", type=click.Choice(["raft_large", "raft_small"]), default="raft_large", show_default=True,
              help="Which RAFT (with --method raft).")
@click.option("--weights", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="A torchvision RAFT state dict [default: torchvision's cached file under $TORCH_HOME/hub/"
                   "checkpoints]. Nothing is downloaded.")
@click.option("--device", default="auto", show_default=True, help="Where RAFT runs: cpu, cuda, cuda:N or auto.")
@click.option("--batch-size", type=click.IntRange(min=1), default=4, show_default=True, help="Frame pairs per RAFT call.")
@click.option("--num-flow-updates", type=click.IntRange(min=1), default=12, show_default=True,
              help="RAFT refinement iterations (12 as in torchvision; fewer is faster and coarser).")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True,
              help="CPU threads for torch and OpenCV (0: leave their defaults).")
@click.option("--part", default="1/1", show_default=True, callback=_part,
              help="Do part K of N: clip i of the sorted clips with frames goes to part i % N + 1.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar.")
@interruptible(lambda p: _stage_interrupted("flow", p["out"]))
def flow_cmd(out, method, model, weights, device, batch_size, num_flow_updates, threads, part, progress):
    """Optical flow between consecutive frames into every shard with frames in OUT [default: shards/].

    flow[t] is the (dx, dy) pixel flow from frame t-1 to frame t of the 240x420
    frames; flow[0] is zero. Each frame pair is computed once per clip and
    written to every track that holds it; each shard records the method, model,
    weights hash and parameters. Resumable per clip; shards are replaced whole,
    never half-written. Exit code 1 when any clip failed (the others are still
    written), 2 on bad usage or missing weights.
    """
    from pipeline.flow import FlowConfig, run_flow
    from pipeline.resume import StageBusy

    try:
        config = FlowConfig(out=out, method=method, model=model, weights=weights, device=device,
                            batch_size=batch_size, num_flow_updates=num_flow_updates, threads=threads,
                            part=part, progress=progress)
        result = run_flow(config)
    except (StageBusy, ValueError) as e:
        fail(str(e))
    click.echo(result.summary())
    sys.exit(0 if result.ok else 1)

@prep.command("visual")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path), default="shards")
@click.option("--part", default="1/1", show_default=True, callback=_part,
              help="Do part K of N: shard i of the sorted shards goes to part i % N + 1.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar.")
def visual_cmd(out, part, progress):
    """Compact visual inputs for the lean encoders into every shard with frames in OUT [default: shards/].

    crop: a 32x32 RGB crop centred on the pedestrian per frame; flow_stats (where
    the shard has flow, so run `flow` first): mean flow over the image's quadrants
    (ego-motion), the box and the ring around it. Shards are replaced whole; a
    rerun skips shards already done. Exit code 1 when any shard failed.
    """
    from pipeline.resume import StageBusy
    from pipeline.visual import VisualConfig, run_visual

    try:
        result = run_visual(VisualConfig(out=out, part=part, progress=progress))
    except (StageBusy, ValueError) as e:
        fail(str(e))
    click.echo(result.summary())
    sys.exit(0 if result.ok else 1)


# --- prep: sample ------------------------------------------------------------------------------

def _size(ctx, param, value: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 1920x1080, got {value!r}") from None
    return w, h


@prep.command("sample")
@click.argument("out", type=click.Path(file_okay=False))
@click.option("--clips", type=click.IntRange(min=1), default=4, show_default=True, help="Number of clips.")
@click.option("--frames", type=click.IntRange(min=1), default=150, show_default=True, help="Frames per clip (30 fps).")
@click.option("--size", default="1920x1080", show_default=True, callback=_size, help="Frame size WIDTHxHEIGHT.")
@click.option("--seed", type=int, default=0, show_default=True, help="Same seed, same annotation bytes.")
@click.option("--visual-cue", type=click.Choice(["none", "signal"]), default="none", show_default=True,
              help="signal: six pedestrians wait on the curbs; those who will cross raise a yellow sign 1.5 s "
                   "before they start, which only the frames show (tests that the visual path learns).")
def sample_cmd(out, clips, frames, size, seed, visual_cue):
    """Write a small synthetic dataset into OUT in JAAD's exact layout: annotations, split_ids
    and rendered JAAD_clips/*.mp4 whose figures move as their boxes say.

    OUT becomes a JAAD root (e.g. data/JAAD, the default `extract --dataset jaad` reads). It must
    be empty or an earlier sample; clip names are real JAAD names so the manifest's splits apply.
    """
    from pathlib import Path

    from pipeline.sample import SampleConfig, describe, write_sample

    try:
        root = write_sample(SampleConfig(out=Path(out), clips=clips, frames=frames, width=size[0], height=size[1], seed=seed,
                                         visual_cue="" if visual_cue == "none" else visual_cue))
    except (OSError, ValueError) as e:
        fail(str(e))
    click.echo(describe(root))


# --- ptinet: train -----------------------------------------------------------------------------
# Every `ptinet train` option is one field of TrainConfig, LossConfig or ModelConfig (model/config.py):
# the parameter is named as the field and takes the field's default, so the two cannot disagree
# (tests/test_cli.py checks it). An option is spelt as its field (`use_` dropped, `-` for `_`) unless
# TRAIN_OPTION_NAMES spells it otherwise; fields with no option are in TRAIN_FIELDS_NOT_OPTIONS.

TRAIN_OPTION_NAMES = {
    "scheme": "--split-scheme",  # as every other command names it
    "horizon_s": "--horizon",  # seconds, as every horizon on the command line
    "train_min_horizon_s": "--train-min-horizon",
    "horizons_s": "--loss-horizon",  # repeatable: one horizon per use
    "trajectory": "--trajectory-loss",  # LossConfig.trajectory alone would not say it is a loss
}
TRAIN_FIELDS_NOT_OPTIONS = {
    "shards": "the SHARDS argument",
    "use_frames": "set from --frames/--no-frames and what the shards hold",
    "use_flow": "set from --flow/--no-flow and what the shards hold",
    "use_crop": "set from --crop/--no-crop and what the shards hold",
    "use_flow_stats": "set from --flow-stats/--no-flow-stats and what the shards hold",
    **{name: "the lean visual encoders' size, kept fixed" for name in ("crop_feature", "flow_stats_feature")},
    **{f"{g}_columns": "from the data manifest" for g in CONTEXT_GROUPS},
    **{name: "the paper's size, kept fixed" for name in ("attributes_hidden", "conv_filters", "conv_kernel",
                                                           "frame_feature", "flow_feature", "flow_scale")},
}
_TRAIN_CLASSES = (TrainConfig, LossConfig, ModelConfig)


def _field(name: str):
    for cls in _TRAIN_CLASSES:
        for f in dataclass_fields(cls):
            if f.name == name:
                return f
    raise KeyError(f"no config field {name!r}")


def _field_default(name: str):
    f = _field(name)
    return f.default_factory() if f.default is MISSING else f.default


def train_option_name(name: str) -> str:
    """The option that sets config field ``name``: ``--hidden``, ``--vae`` (for ``use_vae``), or as renamed."""
    return TRAIN_OPTION_NAMES.get(name, "--" + name.removeprefix("use_").replace("_", "-"))


def field_option(name: str, *aliases: str, off: str | None = None, **kwargs):
    """``click.option`` for config field ``name``: named as the field, with its default. A bool
    field is an on/off pair, ``--x/--no-x`` unless ``off`` names the off switch; ``aliases`` are
    older spellings that still work. Where ``--preset lean`` sets the field, the help shows both
    presets' values."""
    flag = train_option_name(name)
    default = _field_default(name)
    if "bool" in str(_field(name).type) and not kwargs.get("is_flag"):  # bool | None: None (neither) = decide
        flag = f"{flag}/{off or '--no-' + flag[2:]}"
    if default == () and "multiple" not in kwargs:
        kwargs["multiple"] = True
    if not isinstance(default, bool) and default is not None and "type" not in kwargs:
        kwargs["type"] = type(default if default != () else 0.0)
    presets = _preset_defaults(name, default)
    if name in LEAN_IDLE:
        kwargs["help"] = f"{kwargs.get('help', '')} Not used by --preset lean ({LEAN_IDLE[name]})."
    if presets:  # click would bracket a string default in parentheses
        kwargs["help"] = f"{kwargs.get('help', '')}  [default: {presets}]"
    shown = not presets and default not in (None, ())
    return click.option(flag, *aliases, name, default=default, show_default=shown, **kwargs)


# Fields whose 0 means "the protocol's", as their help says.
_ZERO_IS_PROTOCOLS = ("obs_len", "train_stride", "val_stride", "horizon_s")
# Options the lean preset has no use for (it sets what makes them idle), said in their help.
LEAN_IDLE = {"latent": "the lean preset has no VAE", "flow_backbone": "the lean preset reads no full flow",
             "flow_temporal": "the lean preset reads no full flow", "flow_downsample": "the lean preset reads no full flow",
             "frame_downsample": "the lean preset reads no full frames"}


def _preset_defaults(name: str, paper) -> str | None:
    """``--preset lean: 128; --preset realtime: 64; --preset paper: 512`` (realtime only where it differs from
    lean), each preset's per-protocol values where they differ (``10 for ptinet, 20 for pie and pcpa``), for a
    field a preset sets; None for one they leave alone."""
    lean, realtime = ({p: preset_values(preset, p).get(name, paper) for p in TRAIN_PROTOCOLS}
                      for preset in ("lean", "realtime"))
    if all(v == paper for v in (*lean.values(), *realtime.values())):
        return None

    def words(v) -> str:
        if v is None:
            return "when every shard has it" if name in ("frames", "flow") else "the protocol's"
        if v == 0 and name in _ZERO_IS_PROTOCOLS:
            return "the protocol's"
        return str(v).lower() if isinstance(v, bool) else str(v)

    def shown(values: dict) -> str:
        by_value: dict[str, list[str]] = {}
        for p, v in values.items():
            by_value.setdefault(words(v), []).append(p)
        if len(by_value) == 1:
            return next(iter(by_value))
        return ", ".join(f"{v} for {' and '.join(ps)}" for v, ps in by_value.items())

    parts = [f"--preset lean: {shown(lean)}"] + ([f"--preset realtime: {shown(realtime)}"] if realtime != lean else [])
    return "; ".join(parts + [f"--preset paper: {words(paper)}"])


def train_config(ctx: click.Context) -> TrainConfig:
    """The run ``ptinet train``'s options ask for: each option not given takes ``--preset``'s value."""
    values = dict(ctx.params)
    for name, value in preset_values(values.pop("preset"), values["protocol"]).items():
        if ctx.get_parameter_source(name) in (ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP):
            values[name] = value
    return config_from_fields(values)


def _choice(values) -> click.Choice:
    return click.Choice(list(values))




@main.command("train")
@click.argument("shards", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Run folder, e.g. runs/NAME.")
@click.option("--preset", type=_choice(PRESETS), default="lean", show_default=True,
              help="Values for the options not given. lean: the set-up measured best on JAAD for the protocol "
                   "(128 units, no VAE, 10 epochs, 20 for pie and pcpa: 10-40 min a JAAD run on a CPU core; the lean "
                   "visual encoders, never the full frames or flow); realtime: lean with 64 units and one layer per "
                   "encoder, for online prediction of many pedestrians on one CPU thread; paper: the paper's (512 "
                   "units, VAEs, batch 4, 200 epochs, frames and flow when the shards have them: hours to days on a "
                   "CPU, for GPUs). Each option's help gives their values.")
@field_option("resume", is_flag=True, help="Continue the run in --out from its last.pt (same configuration).")
@field_option("init_from", type=click.Path(exists=True, dir_okay=False),
              help="Start from this checkpoint's weights instead of random ones (fine-tuning: e.g. a JAAD_beh "
                   "model from a JAAD_all one); its model options must be this run's. The optimiser and the "
                   "learning-rate schedule start anew.")
@field_option("freeze_encoders", help="With --init-from: keep its input encoders as they are and train the decoders "
                                      "and heads alone (e.g. a crossing head on a trajectory model's features).")
@field_option("scheme", "--scheme", type=click.Choice(SPLIT_SCHEMES), help=f"{SCHEME_HELP} (--scheme: its old name).")
@field_option("train_split", type=click.Choice(SPLIT_NAMES), help="Split to train on.")
@field_option("val_split", type=click.Choice(SPLIT_NAMES), help="Split for validation loss, best.pt and metrics.")
@field_option("protocol", type=_choice(TRAIN_PROTOCOLS),
              help="The benchmark to train for (docs/PROTOCOLS.md): its windows cut the validation set, and "
                   "--horizon, --obs-len, --train-stride, --drop-crossing-in-obs, --train-all-pedestrians and "
                   "--class-weights default to its (ptinet: 1.5 s, 16, 16, drop, behavioural only, no; pie: 1.5 s, "
                   "15, 7, keep, all pedestrians, no; the lean preset trains ptinet at stride 2, keeping windows "
                   "already crossing). pcpa trains and validates on the benchmark's own samples "
                   "(2 s, 16 frames or --obs-len, JAAD_all; --no-train-all-pedestrians for JAAD_beh) with class "
                   "weights.")
@field_option("horizon_s", help="Prediction horizon in seconds (e.g. 0.5/1.0/1.5), turned into frames by the "
                                "dataset's fps; 0 = the protocol's.")
@field_option("obs_len", type=click.IntRange(min=0), help="Observed frames per window; 0 = the protocol's.")
@field_option("train_stride", type=click.IntRange(min=0),
              help="Frames between training window starts; 0 = the protocol's (--protocol pcpa: the benchmark's "
                   "step between samples, 3 frames on JAAD at 16 observed; validation keeps the benchmark's).")
@field_option("train_max_time_to_event", type=click.IntRange(min=0),
              help="--protocol pcpa only: the earliest training sample's observation ends up to this many frames "
                   "before the event (the benchmark's samples: 30-60); above 60 it also trains on earlier samples "
                   "of the same tracks. Validation and evaluation keep the benchmark's. 0 = the benchmark's 60.")
@field_option("val_stride", type=click.IntRange(min=0), help="Validation stride; 0 = the protocol's.")
@field_option("train_min_horizon_s", type=click.FloatRange(min=0),
              help="Multi-horizon training: also train on windows with only this many seconds "
                   "of future left (scored on the steps they have); 0 = --horizon.")
@field_option("best_by", type=_choice(BEST_BY), help="Validation metric (lower is better) that picks best.pt.")
@field_option("mirror", help="Mirror half of the training windows left to right (each batch drawn anew).")
@field_option("drop_crossing_in_obs", "--drop-crossing-obs/--keep-crossing-obs", off="--keep-crossing-in-obs",
              help="Drop training windows whose observation already contains crossing (the protocol's: ptinet "
                   "drops them, pie keeps them).")
@field_option("inputs", type=_choice(INPUT_SETS),
              help="Input set. observable: boxes, the ego vehicle's motion, frames/flow when the shards have them "
                   "(what a car has online); annotated: also the annotated behaviour, scene, attributes and "
                   "appearance groups (which --behaviour/--scene/... then select). Labels are in neither.")
@field_option("train_all_pedestrians", help="Also train on bystanders (shards from `ptinet-prep extract "
              "--all-pedestrians`): their trajectories, unknown context, no crossing labels [default: as the "
              "protocol scores: ptinet behavioural only, pie everyone].")
@field_option("epochs", type=click.IntRange(min=1), help="Passes over the training windows.")
@field_option("batch_size", type=click.IntRange(min=1), help="Training windows per optimiser step.")
@field_option("lr", help="Adam learning rate, decayed lr*(1-epoch/epochs)^power.")
@field_option("lr_power", help="Power of the polynomial decay.")
@field_option("eps", help="Adam epsilon.")
@field_option("weight_decay", help="Adam's L2 weight decay.")
@field_option("lambda_traj", help="Weight of beta*KL + trajectory loss + recon.")
@field_option("trajectory", type=_choice(TRAJECTORY_LOSSES),
              help="RMSE of image-normalised boxes (the paper's), or mean centre + size displacement "
                   "in image heights (what ADE scores).")
@field_option("horizons_s", type=click.FloatRange(min=0, min_open=True),
              help="Seconds (repeatable, each < --horizon): the trajectory loss becomes the mean of its values "
                   "over the first steps up to each of these and up to --horizon, weighing short horizons as "
                   "the results table does (e.g. --loss-horizon 0.5 --loss-horizon 1.0).")
@field_option("lambda_int", help="Weight of the intention BCE.")
@field_option("class_weights", help="Weigh crossing targets by the training windows' negatives/positives "
              "(replaces --pos-weight) [default: as the protocol does: pcpa yes, ptinet and pie no].")
@field_option("pos_weight", type=click.FloatRange(min=0, min_open=True),
              help="BCE weight of crossing targets (e.g. negatives/positives of the training steps).")
@field_option("onset_only", off="--all-windows-bce",
              help="Leave windows already crossing during observation out of the intention BCE "
                   "(the protocols score crossing onset only).")
@field_option("crossing_target", type=_choice(CROSSING_TARGETS),
              help="steps: the intention BCE of every future step against its crossing state (the paper's); "
                   "window: one BCE a window, of its highest step logit against crossing anywhere in the "
                   "horizon, the score and target the per-window metrics judge (its lower step probabilities are not "
                   "trained: `ptinet evaluate` picks the ptinet protocol's threshold on val's per-step F1, so "
                   "compare such a model by AUC or pass --threshold).")
@field_option("beta", help="Weight of the VAE KL terms.")
@field_option("lambda_recon", help="Weight of the VAE reconstruction NLL.")
@field_option("frames", help="Use the paper's frame ConvLSTM on the shards' full frames.")
@field_option("flow", help="Use the paper's flow ResNet on the shards' full flow fields.")
@field_option("crop", help="Use the lean crop encoder on `ptinet-prep visual`'s pedestrian crops "
                           "[default: when every shard has them].")
@field_option("flow_stats", help="Use the lean encoder of `ptinet-prep visual`'s pooled flow statistics "
                                 "[default: when every shard has them].")
@field_option("use_vae", help="LSTM-VAE encoders, or plain LSTMs (ablation).")
@field_option("use_behaviour", help="Per-frame behaviour context.")
@field_option("use_scene", help="Per-frame scene context.")
@field_option("use_attributes", help="Static pedestrian attributes.")
@field_option("use_ego", help="Per-frame ego-vehicle state (beyond the paper).")
@field_option("use_appearance", help="JAAD's per-frame appearance flags: facing left/right/front/back, clothes, "
              "bags, phone (beyond the paper; --mirror swaps the left and right ones).")
@field_option("hidden", type=click.IntRange(min=1), help="Encoder LSTM units.")
@field_option("layers", type=click.IntRange(min=1), help="Layers of each encoder LSTM.")
@field_option("latent", type=click.IntRange(min=1), help="VAE latent size.")
@field_option("decoder_hidden", type=click.IntRange(min=1), help="Decoder LSTM units.")
@field_option("flow_backbone", type=_choice(FLOW_BACKBONES),
              help="ResNet that encodes each flow frame (2 input channels, no pretrained weights).")
@field_option("flow_temporal", type=_choice(FLOW_TEMPORALS), help="How per-frame flow features are aggregated over time.")
@field_option("frame_downsample", type=click.IntRange(min=1),
              help="Average-pool frames by this factor before the ConvLSTM (1 = full 240x420).")
@field_option("flow_downsample", type=click.IntRange(min=1), help="Average-pool flow by this factor before the ResNet.")
@field_option("media_bf16", "--bf16-encoders/--fp32-encoders", off="--media-fp32",
              help="bf16 autocast for the frame and flow encoders only (CPUs with AVX512-BF16/AMX, GPUs).")
@field_option("channels_last", help="Channels-last convolutions in the frame and flow encoders.")
@field_option("dropout", type=click.FloatRange(min=0, max=1, max_open=True),
              help="Dropout on the concatenated features before the decoders (training only).")
@field_option("box_input", type=_choice(BOX_INPUTS),
              help="Encoder sees boxes in image-normalised coordinates, or relative to the last observed box.")
@field_option("trajectory_output", type=_choice(TRAJECTORY_OUTPUTS),
              help="Decoder predicts velocities, or a correction to constant velocity (residual_cv).")
@field_option("decoder_feature", type=_choice(DECODER_FEATURES),
              help="The encoders' features set the decoders' initial state (the paper's), or also join "
                   "their input at every step.")
@field_option("crossing_reads_trajectory",
              help="The intention decoder also reads the box and velocity the trajectory decoder has just "
                   "predicted, at each step (the joint model: where the box goes says whether it crosses).")
@field_option("crossing_head", type=_choice(CROSSING_HEADS),
              help="steps: the intention decoder's crossing logit at every future step (the paper's); sample: "
                   "one logit per window from the features (and, with --crossing-reads-trajectory, the "
                   "trajectory decoder's last state), the same at every step: for PCPA's one label a sample.")
@field_option("crossing_wide",
              help="Add to the crossing logit a linear one from the last observed step's context, motion and "
                   "box (a logistic regression inside the network, trained with it).")
@field_option("seed", help="Same seed, same parameters.")
@field_option("device", help="auto (CUDA when present), cpu, cuda or cuda:N.")
@field_option("threads", type=click.IntRange(min=0), help=THREADS_HELP)
@field_option("workers", type=click.IntRange(min=0), help="DataLoader worker processes.")
@field_option("max_batches", type=click.IntRange(min=0),
              help="Stop each epoch after this many batches (smoke runs); 0 = all.")
@field_option("progress", help="Progress bar.")
@interruptible(lambda p: _train_interrupted(p["out"]))
def train_cmd(**options):
    """Train PTINet on the shards in SHARDS; writes last.pt, best.pt and metrics.jsonl into --out.

    Several GPUs or nodes: run under torchrun (one process per GPU, each
    reading its own part of the windows), e.g.
    `torchrun --nproc_per_node 4 -m cli train shards --out runs/x`.
    Exit code 1 when the loss became NaN/infinite or a checkpoint could not
    be written, e.g. on a full disk (the last good checkpoint is kept), 2 on
    bad usage or bad input.
    """
    from model.checkpoint import CheckpointError, CheckpointWriteError
    from model.train import TrainingDiverged, run_train
    from pipeline.schema import ShardError

    try:
        result = run_train(train_config(click.get_current_context()))
    except (TrainingDiverged, CheckpointWriteError) as e:
        fail(str(e), code=1)
    except (CheckpointError, ShardError, ValueError) as e:
        fail(str(e))
    last = result.history[-1] if result.history else {}
    click.echo(f"trained {plural(result.epochs_done, 'epoch')} on {result.train_windows} windows "
               f"(val {result.val_windows}); best {result.best_by} {result.best_score:.4f}{unit_of(result.best_by)}")
    if last:
        click.echo("last epoch: " + ", ".join(f"{k} {v:.4g}{unit_of(k)}" for k, v in sorted(last.items())
                                              if isinstance(v, float)))
    click.echo(f"checkpoints: {result.last}, {result.best}")
    click.echo(f"best.pt: {result.calibration}")


@main.command("calibrate")
@click.argument("checkpoint", type=click.Path(dir_okay=False, exists=True))
@click.argument("shards", type=click.Path(exists=True, file_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Write the calibrated checkpoint here [default: CHECKPOINT itself, replaced atomically].")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar while reading shards.")
def calibrate_cmd(checkpoint, shards, out, progress):
    """Fit CHECKPOINT's crossing calibration on the val windows it was validated on (cut from SHARDS as
    its run cut them) and store it in the checkpoint.

    The calibration is Platt scaling of the crossing logit (scale x logit + shift,
    scale > 0), fitted on each val window's highest crossing probability against
    "crossing anywhere in the horizon", so that a probability of 0.5 means even
    odds. It is monotone: AUC is unchanged. `ptinet train` fits it at the end of
    every run; this command fits it for a checkpoint written before, or again.
    evaluate, predict, stream and export then apply it. Only the val split is
    read for the fit: the test split never is.
    """
    from model.checkpoint import CheckpointError, CheckpointWriteError
    from model.train import calibrate_checkpoint
    from pipeline.schema import ShardError

    try:
        click.echo(calibrate_checkpoint(Path(checkpoint), shards, out=Path(out) if out else None, progress=progress))
    except CheckpointWriteError as e:
        fail(str(e), code=1)
    except (CheckpointError, ShardError, ValueError) as e:
        fail(str(e))


def _train_interrupted(out: str) -> str:
    """The epochs an interrupted run saved (its metrics.jsonl lines; last.pt is written after each)."""
    run = Path(out)
    log = run / "metrics.jsonl"
    epochs = sum(1 for line in log.read_text(encoding="utf-8").splitlines() if line.strip()) if log.exists() else 0
    if not (run / "last.pt").exists():
        return f"no epoch finished, nothing to resume in {out}; rerun the same command to start again"
    return (f"{plural(epochs, 'epoch')} finished and saved in {run / 'last.pt'}; rerun the same command with "
            "--resume to continue from there")


# --- ptinet: evaluate --------------------------------------------------------------------------

def _threshold(text: str) -> float | None:
    """``--threshold``: a probability, or ``val`` (None: chosen on the val split)."""
    if text == "val":
        return None
    try:
        return float(text)
    except ValueError:
        raise click.BadParameter(f"expected a probability in (0, 1) or 'val', got {text!r}",
                                 param_hint="--threshold") from None


@main.command("evaluate")
@click.argument("shards", type=click.Path(file_okay=False, exists=True))
@click.option("--checkpoint", type=click.Path(dir_okay=False, exists=True), default=None,
              help="A trained model (best.pt / last.pt of `ptinet train`).")
@click.option("--baseline", "baselines", multiple=True,
              type=click.Choice(["constant_velocity", "linear_regression", "stationary", "majority_class",
                                 "logistic_regression", "logistic_regression_observable"]),
              help="Baselines to score beside the model (repeatable) [default: all].")
@click.option("--no-baselines", is_flag=True, help="Score the checkpoint alone.")
@click.option("--protocol", type=click.Choice(list(PROTOCOLS)), default="ptinet", show_default=True,
              help="ptinet: obs 16, 0.5/1.0/1.5 s, ADE/FDE + intention; pie: obs 15, 45 frames, MSE; pcpa: PCPA's "
                   "crossing samples, JAAD_beh and JAAD_all (docs/PROTOCOLS.md).")
@click.option("--split", type=click.Choice(["train", "val", "test"]), default="test", show_default=True,
              help="The split scored (the train split fits the baselines; val chooses --threshold val).")
@click.option("--split-scheme", type=click.Choice(SPLIT_SCHEMES), default="default", show_default=True,
              help=f"{SCHEME_HELP}.")
@click.option("--samples", type=click.IntRange(min=0), default=20, show_default=True,
              help="K for the model's best-of-K (0: deterministic only).")
@click.option("--batch-size", type=click.IntRange(min=1), default=256, show_default=True,
              help="Windows per forward pass of the checkpoint (results do not depend on it).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the model's samples.")
@click.option("--threshold", default="0.5", show_default=True, metavar="P|val",
              help="Crossing probability at which a step counts as crossing, or `val`: each method's "
                   "threshold of best F1 on the val split (same window set; per step, under pcpa per sample), "
                   "then applied as is.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="Write every number here.")
@click.option("--markdown", "md_out", type=click.Path(dir_okay=False), default=None, help="Write the tables here.")
@click.option("--device", default="auto", show_default=True, help="Where the checkpoint runs: cpu, cuda, cuda:N or auto.")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True, help=THREADS_HELP)
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Progress bar counting the methods scored on each window set.")
@click.option("--unknown", "unknown_columns", multiple=True, metavar="GROUP.COLUMN",
              help="Ablation: set this input column to unknown in every window before any method sees it "
                   "(repeatable), e.g. attributes.motion_direction; the report's notes name it.")
@interruptible(lambda p: "nothing was written (the reports are written when the evaluation ends); rerun the "
               "same command to evaluate again")
def evaluate_cmd(shards, checkpoint, baselines, no_baselines, protocol, split, split_scheme, samples, batch_size, seed,
                 threshold, json_out, md_out, device, threads, progress, unknown_columns):
    """Score a checkpoint and/or baselines on SHARDS under a named protocol.

    Every method runs on the same windows; every metric is pooled over the
    whole split. The run audits the splits (no clip in two splits) and reports
    window counts, index hashes and the windows already crossing during their
    observation. Baselines need no frames, so annotation-only shards suffice.
    """
    from pathlib import Path

    from model.evaluate import EvaluateConfig, run_evaluate
    from model.report import markdown, write_json, write_markdown

    try:
        config = EvaluateConfig(shards=Path(shards), protocol=protocol, split=split, split_scheme=split_scheme,
                                checkpoint=Path(checkpoint) if checkpoint else None,
                                baselines=() if no_baselines else (tuple(baselines) or None),
                                samples=samples, batch_size=batch_size, seed=seed, progress=progress,
                                device=device, threshold=_threshold(threshold), threads=threads,
                                unknown_columns=unknown_columns)
        result = run_evaluate(config)
    except ValueError as e:
        fail(str(e))
    if json_out:
        write_json(result, Path(json_out))
    if md_out:
        write_markdown(result, Path(md_out))
    click.echo(markdown(result))


# --- ptinet: predict, render -------------------------------------------------------------------

@main.command("predict")
@click.argument("checkpoint", type=click.Path(dir_okay=False, exists=True))
@click.argument("shards", nargs=-1, required=True, type=click.Path(exists=True))
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="Output file: .h5 (datasets) or .jsonl (one JSON object per window).")
@click.option("--cut", type=click.Choice(["protocol", "training"]), default="protocol", show_default=True,
              help="Which windows: the checkpoint's protocol's, as `ptinet evaluate` cuts them (ptinet: no window "
                   "already crossing during its observation), or as its training windows were cut. pcpa: every "
                   "start of its pedestrians either way (its samples lie at events, not on a grid), the training "
                   "cut every --train-stride frames where the run set one.")
@click.option("--stride", type=click.IntRange(min=0), default=0, show_default=True,
              help="Frames between window starts (0: the --cut's own stride).")
@click.option("--split", type=click.Choice(["train", "val", "test"]), default=None,
              help="Only windows of this split [default: every window].")
@click.option("--split-scheme", type=click.Choice(SPLIT_SCHEMES), default="default", show_default=True,
              help=f"{SCHEME_HELP} that --split refers to.")
@click.option("--batch-size", type=click.IntRange(min=1), default=256, show_default=True,
              help="Windows per forward pass (results do not depend on it).")
@click.option("--device", default="auto", show_default=True, help="Where the model runs: cpu, cuda, cuda:N or auto.")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True, help=THREADS_HELP)
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar counting windows.")
@click.option("--windows", "windows_file", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Predict the windows this .jsonl lists (row format above), in its order, instead of cutting "
                   "every window; not with --stride or --split.")
@click.option("--skip-bad", is_flag=True,
              help="With --windows: report each bad row (line and reason) on stderr and predict the good rows, "
                   "instead of stopping at the first bad row.")
@interruptible(lambda p: f"nothing was written to {p['out']} (it is written when every window is predicted); "
               "rerun the same command")
def predict_cmd(checkpoint, shards, out, cut, stride, split, split_scheme, batch_size, device, threads, progress,
                windows_file, skip_bad):
    """Predicted boxes and crossing probabilities for every window of SHARDS (folders or shard
    files), keyed by clip, pedestrian id and frame numbers. Boxes are [x1, y1, x2, y2] in pixels of
    the original image, one per future step; each .jsonl row says so in its box_format key.

    With --windows FILE.jsonl, only the windows that FILE lists: one JSON
    object a line with exactly these keys (blank lines are skipped):

    \b
      {"clip": "video_0001", "ped_id": "0_1_3b", "current_frame": 120}

    clip and ped_id are the dataset's own ids (strings); current_frame is the
    dataset's own number of the last observed frame. The model observes its
    own obs_len frames ending there (inclusive) and predicts its horizon after
    it; the future may run past the end of the track. Any pedestrian in SHARDS
    may be named (behavioural or not, crossing during the observation or not).
    The output has one row per input row, in input order, duplicates included:
    the row's three keys, obs_first_frame, first_future_frame, boxes and
    crossing_prob. A row that is not such an object (malformed JSON, other or
    missing keys, other types), or names a clip, pedestrian or frame not
    in SHARDS, or has fewer than obs_len contiguous annotated frames ending at
    current_frame, stops the run (exit 2, naming the file, line and reason)
    unless --skip-bad is given: then the good rows are written, each bad one
    is named on stderr, and the exit status is 1 when any row was skipped.
    """
    from pathlib import Path

    from model.serving.predict import PredictConfig, run_predict

    try:
        result = run_predict(PredictConfig(checkpoint=Path(checkpoint), shards=tuple(map(Path, shards)), out=Path(out),
                                           stride=stride, split=split, split_scheme=split_scheme, batch_size=batch_size,
                                           device=device, windows=Path(windows_file) if windows_file else None,
                                           skip_bad=skip_bad, threads=threads, progress=progress, cut=cut))
    except ValueError as e:
        fail(str(e))
    for b in result.skipped:
        click.echo(f"skipped {windows_file} line {b.line}: {b.reason}", err=True)
    skipped = f"; {len(result.skipped)} bad row(s) skipped" if windows_file else ""
    click.echo(f"{result.windows} windows (observe {result.obs_len}, predict {result.horizon} frames) -> {result.out}"
               f"{skipped}")
    if result.skipped:
        sys.exit(1)


# --- ptinet: stream, export ---------------------------------------------------------------------

def _image_size(ctx, param, value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        w, h = (int(x) for x in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 1920x1080, got {value!r}") from None
    if w < 1 or h < 1:
        raise click.BadParameter(f"expected a positive width and height, got {value!r}")
    return w, h


def _stream_interrupted(params) -> str:
    return "the stream stopped; every line answered so far was written (answers are not buffered)"


@main.command("stream")
@click.argument("checkpoint", type=click.Path(dir_okay=False, exists=True))
@click.option("--device", default="auto", show_default=True, help="Where the model runs: cpu, cuda, cuda:N or auto.")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True, help=THREADS_HELP)
@click.option("--max-gap", type=click.IntRange(min=0), default=0, show_default=True,
              help="Frames a track may miss and go on (filled in); a longer gap restarts it (model/serving/online.py).")
@click.option("--image-size", callback=_image_size, default=None, metavar="WxH",
              help="The camera's image size in pixels [default: the checkpoint's dataset's].")
@click.option("--exported", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Run this `ptinet export` file of the checkpoint instead of the eager model.")
@click.option("--max-line-bytes", type=click.IntRange(min=1), default=1 << 20, show_default=True,
              help="Refuse a longer input line (its length and the limit in the error) without reading it whole.")
@click.option("--max-tracks", type=click.IntRange(min=1), default=1000, show_default=True,
              help="Refuse a frame of more tracks (or context entries) than this, whole.")
@interruptible(_stream_interrupted)
def stream_cmd(checkpoint, device, threads, max_gap, image_size, exported, max_line_bytes, max_tracks):
    """Online prediction: one JSON object a line on stdin per camera frame, one a line on stdout.

    \b
    in:  {"frame": 120, "tracks": {"7": [x1, y1, x2, y2], ...},
          "ego": [codes], "context": {"7": {"behaviour": [...], ...}}}
    out: {"frame": 120, "predictions": {"7": {"boxes": [[x1, y1, x2, y2], ...],
          "crossing_prob": [...]}}}

    Frames must increase; "ego" and "context" are needed only where the
    checkpoint reads them (its input set; ego codes are the dataset's
    vocabulary, for JAAD 0 stopped, 1 moving slow, 2 moving fast, 3
    decelerating, 4 accelerating, -1 unknown). Each track with enough
    history gets its future boxes (original pixels, the frames after "frame")
    and crossing probabilities (calibrated on val where the checkpoint says
    so: `ptinet calibrate`).

    A bad track (a box that is not 4 numbers, lies outside the image, a bad
    code) is rejected alone: the line answers the other tracks and adds
    "errors": {"7": "..."}; the rejected track's state is as if it was not
    seen. A box whose centre jumps more than its height a frame is accepted
    with "warnings", as is an unknown field ("warnings": {"/timestamp": ...}) or
    a context group the model does not read. An unreadable line (not UTF-8,
    not JSON, nested over 64 deep, a duplicate key, over --max-line-bytes), a
    frame over --max-tracks, or a bad frame number or ego, gets
    {"line": N, "frame": ..., "error": "input line N: ..."} and changes
    nothing (docs/input.md). The exit status is 1 when any line had an error (a count goes
    to stderr) or no line came, 130 on Ctrl-C.
    """
    from model.serving.online import Predictor, serve
    from pipeline.device import set_threads

    set_threads(threads)
    try:
        predictor = Predictor.from_checkpoint(Path(checkpoint), device=device, image_size=image_size, max_gap=max_gap)
        if exported:
            from model.serving.export import load_exported
            from pipeline.resume import sha256_file

            forward, about = load_exported(Path(exported), device=str(predictor.device))
            predictor.run_exported(forward)
            if about.get("checkpoint_sha256") != sha256_file(Path(checkpoint)):
                fail(f"{exported}: exported from another checkpoint than {checkpoint} (or from this one before it "
                     "was calibrated); export it again")
            if (about["obs_len"], about["horizon"]) != (predictor.obs_len, predictor.horizon):
                fail(f"{exported}: observes {about['obs_len']} and predicts {about['horizon']} frames; the stream "
                     f"runs {predictor.obs_len} and {predictor.horizon}")
    except ValueError as e:
        fail(str(e))

    def emit(text: str) -> None:
        click.echo(text)
        sys.stdout.flush()

    summary = serve(predictor, click.get_binary_stream("stdin"), emit, max_line_bytes=max_line_bytes,
                    max_tracks=max_tracks)
    if not summary.lines:
        fail("no input: expected one JSON object a line on stdin (ptinet stream --help)", code=1)
    if summary.with_errors:
        click.echo(f"stream: {summary.with_errors} of {plural(summary.lines, 'line')} had errors ({summary.failed} "
                   f"whole-line, {summary.with_rejected} with rejected tracks)", err=True)
        sys.exit(1)


@main.command("export")
@click.argument("checkpoint", type=click.Path(dir_okay=False, exists=True))
@click.option("--format", "fmt", type=click.Choice(["export", "aoti", "torchscript", "onnx"]), required=True,
              help="export: a torch.export program (.pt2); aoti: an AOTInductor package (.pt2, compiled C++ "
                   "without Python's per-operator overhead; needs gcc, and minutes, to build); torchscript "
                   "(deprecated by torch 2.14 in favour of torch.export, kept while torch ships it); onnx "
                   "(needs pip install 'ptinet[onnx]').")
@click.option("--out", type=click.Path(dir_okay=False), required=True,
              help="The file to write: .pt2 (export, aoti), .pt (torchscript) or .onnx.")
@click.option("--horizon-frames", type=click.IntRange(min=1), default=None,
              help="Future frames the graph predicts [default: the checkpoint's training horizon].")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True, help=THREADS_HELP)
def export_cmd(checkpoint, fmt, out, horizon_frames, threads):
    """Write the checkpoint's network as a torch.export program, an AOTInductor package, a TorchScript or
    an ONNX graph: tensors in (boxes, image size, the context groups it reads), future boxes in pixels
    and crossing probabilities out (calibrated as the checkpoint says). `ptinet stream --exported`
    runs any of them.

    The batch size is free; the observation length and horizon are fixed. A
    model reading frames or flow does not export, nor do sampled (VAE) passes:
    the graph is the deterministic prediction (model/serving/export.py says why).
    """
    from pathlib import Path

    from model.serving.export import export_checkpoint
    from pipeline.device import set_threads

    set_threads(threads)
    started = time.perf_counter()
    try:
        about = export_checkpoint(Path(checkpoint), Path(out), fmt=fmt, horizon=horizon_frames)
    except ValueError as e:
        fail(str(e))
    click.echo(f"{fmt}: inputs {', '.join(about['inputs'])}; observe {about['obs_len']}, predict {about['horizon']} "
               f"frames -> {out} ({time.perf_counter() - started:.1f} s)")  # aoti: the compilation, done once here


@main.group("render", context_settings={"help_option_names": ["-h", "--help"]})
def render_grp():
    """Figures: one window's prediction (PNG / MP4), the training curves and the reliability diagram of
    crossing probabilities (PNG)."""


@render_grp.command("window")
@click.argument("shards", type=click.Path(file_okay=False, exists=True))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The PNG to write.")
@click.option("--video", type=click.Path(dir_okay=False), default=None,
              help="Also an MP4 of the window's frames with the moving box.")
@click.option("--checkpoint", type=click.Path(dir_okay=False, exists=True), default=None,
              help="The model to draw [default: the --baseline's trajectory, no crossing bar].")
@click.option("--baseline", type=click.Choice(["constant_velocity", "linear_regression", "stationary"]),
              default="constant_velocity", show_default=True, help="Trajectory drawn when no checkpoint is given.")
@click.option("--clip", default=None, help="Only windows of this clip.")
@click.option("--ped", "ped_id", default=None, help="Only windows of this pedestrian id.")
@click.option("--index", type=click.IntRange(min=0), default=0, show_default=True,
              help="Which of the matching windows (in shard order).")
@click.option("--horizon", "horizon_s", type=click.Choice(["0.5", "1.0", "1.5"]), default="1.5", show_default=True,
              help="Prediction horizon in seconds.")
@click.option("--threshold", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=0.5,
              show_default=True, help="Crossing threshold drawn on the probability scale.")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True, help=THREADS_HELP)
def render_window_cmd(shards, out, video, checkpoint, baseline, clip, ped_id, index, horizon_s, threshold, threads):
    """The paper's qualitative figure: a title (clip, pedestrian, current frame), the observed
    past box centres (blue), the current box (white), the true (green) and predicted (red) future
    box centres, a key, and (with a checkpoint) the crossing probability per future step on a
    labelled 0-1 scale with the threshold.

    Drawn on the shard's stored frame (240x420, upscaled 3x, boxes scaled) when it has frames,
    else on a plain canvas of the original image's aspect ratio.
    """
    from pathlib import Path

    from model.render import RenderConfig, run_render

    try:
        res = run_render(RenderConfig(shards=Path(shards), out=Path(out), video=Path(video) if video else None,
                                      checkpoint=Path(checkpoint) if checkpoint else None, baseline=baseline,
                                      clip=clip, ped_id=ped_id, index=index, horizon_s=float(horizon_s),
                                      threshold=threshold, threads=threads))
    except ValueError as e:
        fail(str(e))
    where = "stored frame" if res.on_frames else "plain canvas (the shard has no frames)"
    click.echo(f"{res.method}: {res.clip} pedestrian {res.ped_id} from frame {res.first_frame}, on the {where} -> "
               f"{res.png}" + (f", {res.video}" if res.video else ""))


@render_grp.command("curves")
@click.argument("log", type=click.Path(dir_okay=False, exists=True))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The PNG to write.")
def render_curves_cmd(log, out):
    """Training curves from LOG, the trainer's metrics.jsonl (loss, ADE/FDE, F1, learning rate)."""
    from pathlib import Path

    from model.render import plot_training_curves

    try:
        keys = plot_training_curves(Path(log), Path(out))
    except ValueError as e:
        fail(str(e))
    click.echo(f"{', '.join(keys)} -> {out}")


@render_grp.command("calibration")
@click.argument("report", type=click.Path(dir_okay=False, exists=True))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The PNG to write.")
@click.option("--method", default=None, help="The method drawn [default: the report's checkpoint].")
def render_calibration_cmd(report, out, method):
    """The reliability diagram of crossing probabilities from REPORT, a `ptinet evaluate --json` file:
    per window set, observed crossing frequency against predicted probability in 15 equal-width bins,
    with the windows per bin, ECE, Brier and F1 at 0.5."""
    from model.render import plot_calibration

    try:
        sets = plot_calibration(Path(report), Path(out), method=method)
    except ValueError as e:
        fail(str(e))
    click.echo(f"{', '.join(sets)} -> {out}")


# --- ptinet: demo ------------------------------------------------------------------------------

@main.command("demo")
@click.option("--out", type=click.Path(file_okay=False), default="demo_out", show_default=True,
              help="Folder for everything the demo writes (a rerun resumes each stage).")
@click.option("--epochs", type=click.IntRange(min=0), default=0, show_default=True,
              help="Training epochs (0: the lean preset's, 10).")
@click.option("--clips", type=click.IntRange(min=3), default=6, show_default=True,
              help="Synthetic clips (spread over train, val and test).")
@click.option("--frames", type=click.IntRange(min=61), default=150, show_default=True, help="Frames per clip (30 fps).")
@click.option("--samples", type=click.IntRange(min=0), default=0, show_default=True,
              help="K of the model's best-of-K in the evaluation (0: deterministic only; each sample "
                   "costs one more pass of the network).")
@click.option("--tiny/--no-tiny", default=False, show_default=True,
              help="A smaller network than the lean preset's (fastest; for tests).")
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True,
              help="Torch threads for training, evaluation and the figure, and OpenCV's for the flow; 0 = the "
                   "default (torch: 1, see README, Threads; OpenCV: its own).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars.")
@interruptible(lambda p: f"the stages finished so far are kept in {p['out']}; rerunning the same command resumes "
               "each stage (training from its last.pt)")
def demo_cmd(out, epochs, clips, frames, samples, tiny, threads, progress):
    """The whole job on a built-in synthetic sample, in a few minutes on a CPU, with no download:
    sample dataset -> extract (frames) -> optical flow (RAFT when its weights are on disk,
    otherwise Farneback) -> visual inputs (crops, flow statistics) -> train the lean preset
    -> evaluate beside the baselines -> figures.

    In the sample, pedestrians who will cross raise a yellow sign 1.5 s before
    their first step. The baselines read boxes (and annotations), the model
    also the pedestrian's crop: the summary says what each read and how they
    compare on crossing and on the trajectory.
    """
    from pathlib import Path

    from model.demo import DemoConfig, run_demo

    try:
        result = run_demo(DemoConfig(out=Path(out), epochs=epochs, clips=clips, frames=frames, samples=samples,
                                     tiny=tiny, threads=threads, progress=progress), say=click.echo)
    except (RuntimeError, ValueError) as e:
        fail(str(e), code=1)
    click.echo(result.summary().split("\n\n", 1)[1])


if __name__ == "__main__":
    main()
