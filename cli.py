"""Command line: ``ptinet-prep`` (offline pipeline stages) and ``ptinet`` (train, evaluate, demo).

This module only parses options into the stages' frozen config dataclasses and
prints their results; the stages know nothing of click.
"""
from __future__ import annotations

import functools
import os
import re
import signal
import sys
import time
from pathlib import Path

import click
from click.core import ParameterSource

from model.network.config import (PRESETS, TRAIN_PROTOCOLS, TrainConfig, config_fields, config_from_fields, field_default,
                          ignored_fields, parse_value, preset_values, fields_from_file)
from model.windows.protocols import PROTOCOLS


def _manifest_choices() -> tuple[list[str], list[str]]:
    """Every split scheme of every dataset's manifest, and the split names, for the options' choices."""
    import data_manifest

    schemes = sorted({s for d in data_manifest.DATASETS for s in data_manifest.load(d).split_schemes})
    return schemes, list(data_manifest.SPLITS)


SPLIT_SCHEMES, SPLIT_NAMES = _manifest_choices()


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


class CheckpointParam(click.ParamType):
    """A checkpoint file or the name of a zoo model (`ptinet models`), passed on as the file's path; a name
    that is neither, or a zoo file whose sha256 is not its card's, is a usage error (exit 2)."""

    name = "checkpoint"

    def convert(self, value, param, ctx):
        from model.zoo import ZooError, resolve

        try:
            return str(resolve(value))
        except ZooError as e:
            self.fail(str(e), param, ctx)


CHECKPOINT = CheckpointParam()


# --- options shared by the commands: each declared once here, with one meaning everywhere ----------

def field_help(name: str) -> str:
    """Field ``name``'s help with its unit: what every option that sets it shows."""
    meta = config_fields()[name].metadata
    return meta["help"] + (f" [{meta['unit']}]" if meta["unit"] else "")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _threads(ctx, param, value: int) -> int:
    if value > _cores():
        click.echo(f"warning: --threads {value} is above this machine's {plural(_cores(), 'core')}: threads beyond "
                   "the cores only wait on each other", err=True)
    return value


class DeviceType(click.ParamType):
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N``; whether CUDA is there is checked where the network is built."""

    name = "device"

    def get_metavar(self, param, ctx=None):
        return "auto|cpu|cuda[:N]"

    def convert(self, value, param, ctx):
        if value in ("auto", "cpu", "cuda") or re.fullmatch(r"cuda:\d+", str(value)):
            return value
        self.fail(f"expected auto, cpu, cuda or cuda:N, got {value!r}", param, ctx)


def threads_option(dest: str = "threads"):
    return click.option("--threads", dest, type=click.IntRange(min=0), default=0, show_default=True, callback=_threads,
                        help=field_help("threads"))


def device_option(dest: str = "device"):
    return click.option("--device", dest, type=DeviceType(), default="auto", show_default=True,
                        help=field_help("device"))


def progress_option(dest: str = "progress"):
    return click.option("--progress/--no-progress", dest, default=True, show_default=True, help=field_help("progress"))


def split_scheme_option(dest: str = "split_scheme"):
    return click.option("--split-scheme", dest, type=click.Choice(SPLIT_SCHEMES), default="default", show_default=True,
                        help=field_help("scheme"))


def _part(ctx, param, value: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in value.split("/"))
    except ValueError:
        raise click.BadParameter(f"expected K/N such as 1/4, got {value!r}") from None
    if not (n >= 1 and 1 <= k <= n):
        raise click.BadParameter(f"expected 1 <= K <= N, got {value!r}")
    return k, n


def part_option(dest: str = "part"):
    return click.option("--part", dest, default="1/1", show_default=True, callback=_part, metavar="K/N",
                        help="Do part K of N: item i of the sorted work (clips; shards for visual) goes to part "
                             "i % N + 1, so N array jobs together do everything once.")


# Train's fields that are shared options: declared once above, reused by `ptinet train` as by every command.
SHARED_OPTIONS = {"threads": threads_option, "device": device_option, "progress": progress_option,
                  "scheme": split_scheme_option}


def resolve_threads(threads: int) -> int:
    """``--threads`` as a count: 0 is pipeline.device.DEFAULT_THREADS, one thread (README, Threads)."""
    from pipeline.device import DEFAULT_THREADS

    return threads or DEFAULT_THREADS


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

@prep.command("extract")
@click.option("--dataset", type=click.Choice(["jaad", "pie", "titan"]), required=True, help="Which dataset.")
@click.option("--root", type=click.Path(file_okay=False), default=None,
              help="Dataset folder [default: data/JAAD, data/PIE or data/TITAN, or $PTINET_<DATASET>_ROOT].")
@click.option("--out", type=click.Path(file_okay=False), default="shards", show_default=True,
              help="Output folder for the shards and the resume records.")
@click.option("--split", "splits", multiple=True, type=click.Choice(["train", "val", "test", "none"]),
              help="Keep clips of this split (repeatable) [default: every clip].")
@split_scheme_option()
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
@part_option()
@progress_option()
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
@click.argument("shards", type=click.Path(file_okay=False), default="shards")
@click.option("--json", "as_json", is_flag=True, help="Print the same as JSON, for scripts.")
@click.option("--tracks", is_flag=True,
              help="List every pedestrian segment instead: clip, ped_id, first and last annotated frame, split "
                   "(of --split-scheme) and behavioural; the rows a `ptinet predict --windows` file may name.")
@split_scheme_option()
def status_cmd(shards, as_json, tracks, split_scheme):
    """Show what each stage has done in SHARDS, and what the shards hold.

    Per stage: done, failed (with the error) and pending clips; per split of
    the default scheme: clips, pedestrians, segments and frames. SHARDS
    defaults to shards/. A missing SHARDS is an error (exit 2); one that
    holds neither shards nor stage records says so and exits 1.
    """
    import json

    from pipeline.status import format_status, format_tracks, stage_status, track_table

    out = shards
    if not Path(out).is_dir():
        fail(f"{out}: no such folder (expected the output of `ptinet-prep extract`; give its folder as SHARDS)")
    if tracks:
        rows = track_table(Path(out), scheme=split_scheme)
        if not rows:
            fail(f"{out}: no shards (*.h5)", code=1)
        click.echo(json.dumps(rows, indent=1) if as_json else format_tracks(rows, scheme=split_scheme))
        return
    st = stage_status(out)
    click.echo(json.dumps(st, indent=1) if as_json else format_status(st))
    if not st["shards"] and not st["stages"]:
        click.echo(f"{out}: nothing here yet: `ptinet-prep extract --out {out}` writes shards", err=True)
        sys.exit(1)


@prep.command("verify")
@click.argument("shards", type=click.Path(file_okay=False), default="shards")
@progress_option()
def verify_cmd(shards, progress):
    """Check every shard in SHARDS against its checksum, and the stages' records for clips not finished.

    Names the corrupt or truncated shards, and the clips an interrupted or
    failed extract or flow run left pending or failed (shards never written
    cannot fail a checksum); exit code 1 when any is bad or unfinished.
    SHARDS defaults to shards/.
    """
    from pipeline.status import verify_shards

    try:
        report = verify_shards(shards, progress=progress)
    except FileNotFoundError as e:
        fail(str(e))
    click.echo(report.summary())
    sys.exit(0 if report.ok else 1)



# --- prep: flow --------------------------------------------------------------------------------

@prep.command("flow")
@click.argument("shards", type=click.Path(file_okay=False, path_type=Path), default="shards")
@click.option("--method", type=click.Choice(["raft", "farneback", "dis"]), default="raft", show_default=True,
              help="RAFT (torchvision, needs weights) or OpenCV Farneback / DIS (no weights).")
@click.option("--model", type=click.Choice(["raft_large", "raft_small"]), default="raft_large", show_default=True,
              help="Which RAFT (with --method raft).")
@click.option("--weights", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="A torchvision RAFT state dict [default: torchvision's cached file under $TORCH_HOME/hub/"
                   "checkpoints]. Nothing is downloaded.")
@device_option()
@click.option("--batch-size", type=click.IntRange(min=1), default=4, show_default=True, help="Frame pairs per RAFT call.")
@click.option("--num-flow-updates", type=click.IntRange(min=1), default=12, show_default=True,
              help="RAFT refinement iterations (12 as in torchvision; fewer is faster and coarser).")
@threads_option()
@part_option()
@progress_option()
@interruptible(lambda p: _stage_interrupted("flow", p["shards"]))
def flow_cmd(shards, method, model, weights, device, batch_size, num_flow_updates, threads, part, progress):
    """Optical flow between consecutive frames into every shard with frames in SHARDS [default: shards/].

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
        config = FlowConfig(out=shards, method=method, model=model, weights=weights, device=device,
                            batch_size=batch_size, num_flow_updates=num_flow_updates,
                            threads=resolve_threads(threads),
                            part=part, progress=progress)
        result = run_flow(config)
    except (StageBusy, ValueError) as e:
        fail(str(e))
    click.echo(result.summary())
    sys.exit(0 if result.ok else 1)

@prep.command("visual")
@click.argument("shards", type=click.Path(file_okay=False, path_type=Path), default="shards")
@part_option()
@progress_option()
def visual_cmd(shards, part, progress):
    """Compact visual inputs for the lean encoders into every shard with frames in SHARDS [default: shards/].

    crop: a 32x32 RGB crop centred on the pedestrian per frame; flow_stats (where
    the shard has flow, so run `flow` first): mean flow over the image's quadrants
    (ego-motion), the box and the ring around it. Shards are replaced whole; a
    rerun skips shards already done. Exit code 1 when any shard failed.
    """
    from pipeline.resume import StageBusy
    from pipeline.visual import VisualConfig, run_visual

    try:
        result = run_visual(VisualConfig(out=shards, part=part, progress=progress))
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
# `ptinet train`'s options are generated from the config fields' metadata (model/network/config.py: help, unit,
# choices), so the help cannot drift from the classes. TRAIN_FLAGS are the fields that a preset or the README's
# walkthrough sets, each a first-class flag; every other field is `--set FIELD=VALUE` or a key of a --config
# file, parsed and checked by the same metadata.

TRAIN_FLAGS = ("protocol", "inputs", "scheme", "train_all_pedestrians", "epochs", "batch_size", "lr", "seed",
               "train_stride", "horizon_s", "hidden", "use_vae", "frames", "flow", "crop", "flow_stats", "init_from",
               "resume", "device", "threads", "progress")
TRAIN_OPTION_NAMES = {"scheme": "--split-scheme", "horizon_s": "--horizon"}  # as the other commands spell them


def train_option_name(name: str) -> str:
    """The flag of config field ``name``: ``--hidden``, ``--vae`` (for ``use_vae``), or as renamed."""
    return TRAIN_OPTION_NAMES.get(name, "--" + name.removeprefix("use_").replace("_", "-"))


# Flags of earlier versions whose field is now set with --set, where the old spelling is not the field's own
# (`--no-ego` is `--set use_ego=false` by the rule in retired_flag); each maps to FIELD=VALUE, VALUE None: given.
RETIRED_FLAGS = {"--scheme": ("scheme", None), "--loss-horizon": ("horizons_s", None),
                 "--trajectory-loss": ("trajectory", None), "--train-min-horizon": ("train_min_horizon_s", None),
                 "--keep-crossing-obs": ("drop_crossing_in_obs", False),
                 "--keep-crossing-in-obs": ("drop_crossing_in_obs", False),
                 "--drop-crossing-obs": ("drop_crossing_in_obs", True),
                 "--bf16-encoders": ("media_bf16", True), "--fp32-encoders": ("media_bf16", False),
                 "--media-fp32": ("media_bf16", False), "--all-windows-bce": ("onset_only", False)}


def retired_flag(flag: str) -> str | None:
    """What replaces ``flag``, a flag of an earlier version (``--decoder-hidden``): ``--set decoder_hidden=VALUE``."""
    if flag in RETIRED_FLAGS:
        name, value = RETIRED_FLAGS[flag]
    else:
        stem = flag.removeprefix("--").replace("-", "_")
        value = None
        if stem.startswith("no_"):
            stem, value = stem[3:], False
        known = config_fields()
        name = next((n for n in (stem, f"use_{stem}") if n in known), None)
        if name is None:
            return None
        if value is None and str(known[name].type).startswith("bool"):
            value = True
    if name == "scheme":
        return "--split-scheme VALUE"
    return f"--set {name}={'VALUE' if value is None else str(value).lower()}"


class Command(click.Command):
    """A click command that answers a flag of an earlier version with its new spelling (``retired``)."""

    def __init__(self, *args, retired=lambda flag: None, **kwargs):
        super().__init__(*args, **kwargs)
        self.retired = retired

    def parse_args(self, ctx, args):
        try:
            return super().parse_args(ctx, args)
        except click.NoSuchOption as e:
            new = self.retired(e.option_name)
            if new:
                raise click.UsageError(f"{e.option_name} is no longer a flag of {ctx.info_name}: use {new} "
                                       "(docs/config.md)", ctx) from None
            raise


def _preset_defaults(name: str, paper) -> str | None:
    """``lean: 128; realtime: 64; paper: 512`` (realtime only where it differs from lean; each protocol's value
    where they differ, ``10 for ptinet, 20 for pie and pcpa``) for a field a preset sets; None otherwise."""
    lean, realtime = ({p: preset_values(preset, p).get(name, paper) for p in TRAIN_PROTOCOLS}
                      for preset in ("lean", "realtime"))
    if all(v == paper for v in (*lean.values(), *realtime.values())):
        return None

    def words(v) -> str:
        if v is None or (v == 0 and name in ("train_stride", "horizon_s")):
            return "unset"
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


def field_option(name: str):
    """``click.option`` for config field ``name`` from its metadata: its type, choices, default and help (with
    the presets' values where one sets it). A bool field is ``--x/--no-x``, or a plain flag where it is off
    unless given (``--resume``); a shared option (:data:`SHARED_OPTIONS`) is declared once, there."""
    if name in SHARED_OPTIONS:
        return SHARED_OPTIONS[name](name)
    f = config_fields()[name]
    flag, default, kind, kwargs = train_option_name(name), field_default(name), str(f.type), {}
    presets = _preset_defaults(name, default)
    if kind.startswith("bool"):
        if default is False and presets is None:
            kwargs["is_flag"] = True
        else:
            flag = f"{flag}/--no-{flag[2:]}"
    elif f.metadata["choices"]:
        kwargs["type"] = click.Choice(f.metadata["choices"])
    elif name == "init_from":
        kwargs["type"] = CHECKPOINT
    else:
        kwargs["type"] = {"int": int, "float": float}.get(kind, str)
    text = field_help(name) + (f"  [default: {presets}]" if presets else "")
    return click.option(flag, name, default=default, show_default=presets is None and default is not None,
                        help=text, **kwargs)


def _set_item(ctx, param, items: tuple[str, ...]) -> dict:
    values = {}
    for item in items:
        name, eq, value = item.partition("=")
        name = name.strip().removeprefix("loss.").removeprefix("model.")
        if not eq:
            raise click.BadParameter(f"expected FIELD=VALUE, got {item!r}")
        try:
            values[name] = parse_value(name, value)
        except ValueError as e:
            raise click.BadParameter(str(e)) from None
    return values


def _run_folder() -> str:
    return time.strftime("runs/%Y%m%d-%H%M%S")


def train_config(ctx: click.Context) -> TrainConfig:
    """The run ``ptinet train``'s options ask for: the preset's values, then the --config file's, then the
    flags given, then --set. A flag or --set naming a field that this run never reads is refused."""
    p = ctx.params
    from_file = fields_from_file(p["config"]) if p["config"] else {}
    flags = {n: p[n] for n in TRAIN_FLAGS if ctx.get_parameter_source(n) not in (ParameterSource.DEFAULT,
                                                                              ParameterSource.DEFAULT_MAP)}
    if "out" in p["set"]:
        raise click.UsageError("out is given with --out, not --set", ctx)
    both = sorted(set(flags) & set(p["set"]))
    if both:
        raise click.UsageError(f"{', '.join(both)} given both as a flag and with --set", ctx)
    given = {**flags, **p["set"]}
    protocol = {**from_file, **given}.get("protocol", "ptinet")
    values = {**preset_values(p["preset"], protocol), **from_file, **given, "shards": p["shards"], "out": p["out"]}
    config = config_from_fields(values)
    ignored = ignored_fields(config)
    refused = [f"{train_option_name(n) if n in flags else n} ({ignored[n]})" for n in given if n in ignored]
    if refused:
        raise click.UsageError(f"this run never reads {'; '.join(refused)}: leave it out", ctx)
    return config


def _train_header(preset: str, config_file: str | None):
    """The line ``ptinet train`` opens with, once the windows are cut: what runs, on what, where."""
    def say(config: TrainConfig, facts: dict) -> None:
        source = f"preset {preset}" + (f" + {config_file}" if config_file else "")
        click.echo(f"train: {source}, protocol {config.protocol}, inputs {config.model.inputs_label}, split scheme "
                   f"{config.scheme}, {plural(facts['shards'], 'shard')}, {facts['train_windows']} training windows "
                   f"(val {facts['val_windows']}), {plural(config.epochs, 'epoch')}, device {facts['device']}, "
                   f"{plural(facts['threads'], 'thread')} -> {config.out}")
    return say


def _train_options(fn):
    for name in reversed(TRAIN_FLAGS):
        fn = field_option(name)(fn)
    return fn


@main.command("train", cls=Command, retired=retired_flag)
@click.argument("shards", type=click.Path(exists=True, file_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help=f"{field_help('out')} [default: runs/<date>-<time>, printed]")
@click.option("--preset", type=click.Choice(PRESETS), default="lean", show_default=True,
              help="Values for the fields not given. lean: the CPU set-up validation chose on JAAD for the "
                   "protocol (no VAE, the lean visual encoders, never the full frames or flow); realtime: lean "
                   "narrower, for online prediction of many pedestrians on one CPU thread; paper: the paper's "
                   "(hours to days on a CPU). Each flag's help gives their values.")
@click.option("--config", "config", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A TOML or JSON file of fields (as --set names them), e.g. a run's config.json to train it "
                   "again; flags and --set given beside it win.")
@click.option("--set", "set", multiple=True, callback=_set_item, metavar="FIELD=VALUE",
              help="Set any other config field (repeatable), e.g. --set decoder_hidden=64 --set use_ego=false; "
                   "`ptinet fields` lists them.")
@_train_options
@interruptible(lambda p: _train_interrupted(p["out"]))
def train_cmd(**options):
    """Train PTINet on the shards in SHARDS; writes config.json, last.pt, best.pt and metrics.jsonl into --out.

    Several GPUs or nodes: run under torchrun (one process per GPU, each
    reading its own part of the windows), e.g.
    `torchrun --nproc_per_node 4 -m cli train shards --out runs/x`.
    Exit code 1 when the loss became NaN/infinite or a checkpoint could not
    be written, e.g. on a full disk (the last good checkpoint is kept), 2 on
    bad usage or bad input.
    """
    from model.network.checkpoint import CheckpointError, CheckpointWriteError
    from model.training.train import TrainingDiverged, run_train
    from pipeline.schema import ShardError

    ctx = click.get_current_context()
    if options["out"] is None:
        if options["resume"]:
            fail("--resume needs --out, the run folder to continue")
        ctx.params["out"] = options["out"] = _run_folder()
    try:
        config = train_config(ctx)
        result = run_train(config, announce=_train_header(options["preset"], options["config"]))
    except (TrainingDiverged, CheckpointWriteError) as e:
        fail(str(e), code=1)
    except CheckpointError as e:
        fail(_resume_hint(str(e), options) if options["resume"] else str(e))
    except (ShardError, ValueError) as e:
        fail(str(e))
    last = result.history[-1] if result.history else {}
    click.echo(f"trained {plural(result.epochs_done, 'epoch')} on {result.train_windows} windows "
               f"(val {result.val_windows}); best {result.best_by} {result.best_score:.4f}{unit_of(result.best_by)}")
    if last:
        click.echo("last epoch: " + ", ".join(f"{k} {v:.4g}{unit_of(k)}" for k, v in sorted(last.items())
                                              if isinstance(v, float)))
    click.echo(f"checkpoints: {result.last}, {result.best}")
    click.echo(f"best.pt: {result.calibration}")


def _resume_hint(error: str, options: dict) -> str:
    """A --resume that cannot read last.pt: the reader's error and the two ways on."""
    out = Path(options["out"])
    best = out / "best.pt"
    hint = (f"resume from the best epoch instead with --init-from {best} and another --out, " if best.exists()
            else "")
    return (f"{error}\n{hint}or start over: remove {out / 'last.pt'} and rerun without --resume")


@main.command("fields")
@click.option("--markdown", "as_markdown", is_flag=True, help="A markdown table, as docs/config.md holds.")
def fields_cmd(as_markdown):
    """Every config field `ptinet train --set` and --config take: name, type, default, unit, help."""
    click.echo(field_table(markdown=as_markdown))


def field_table(*, markdown: bool = False) -> str:
    """The fields of :func:`model.network.config.config_fields` a person sets, one a row (flags named where one sets it)."""
    rows = []
    for name, f in config_fields().items():
        if f.metadata["derived"]:
            continue
        default = field_default(name)
        if name == "out":
            default = "runs/<date>-<time>"
        shown = str(default).lower() if isinstance(default, bool) or default is None else str(default)
        flag = train_option_name(name) if name in (*TRAIN_FLAGS, "out") else ""
        kind = str(f.type).replace(" | None", " or none")
        choices = ", ".join(f.metadata["choices"])
        rows.append((name, flag, kind + (f": {choices}" if choices else ""), shown, f.metadata["unit"],
                     f.metadata["help"]))
    if markdown:
        head = "| field | flag | type | default | unit | help |\n|---|---|---|---|---|---|\n"
        return head + "\n".join("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows)
    return "\n".join(f"{r[0]:<26} {r[2]:<40} {r[3]:<10} {r[5]}" for r in rows)


@main.command("calibrate")
@click.argument("checkpoint", type=CHECKPOINT)
@click.argument("shards", type=click.Path(exists=True, file_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Write the calibrated checkpoint here [default: CHECKPOINT itself, replaced atomically].")
@device_option()
@threads_option()
@progress_option()
def calibrate_cmd(checkpoint, shards, out, device, threads, progress):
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
    from model.network.checkpoint import CheckpointError, CheckpointWriteError
    from model.training.train import calibrate_checkpoint
    from pipeline.device import set_threads
    from model.zoo import zoo_model_at
    from pipeline.schema import ShardError

    if out is None and zoo_model_at(Path(checkpoint)):
        fail(f"{checkpoint} is a zoo model, which stays as its card describes it: write the calibrated copy "
             "elsewhere with --out")
    try:
        set_threads(threads)
        click.echo(calibrate_checkpoint(Path(checkpoint), shards, out=Path(out) if out else None, progress=progress,
                                        device=device))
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


def _threshold_reason(text: str, split: str) -> str:
    """Which crossing threshold evaluate applies, and why, in words."""
    if text != "val":
        return f"{text} for every method (--threshold {text})"
    why = "the default, as the README's tables are scored"
    if split == "val":
        why += "; chosen on the split it scores, so optimistic"
    return f"each method's threshold of best F1 on the val split ({why}; --threshold P fixes one)"


@main.command("evaluate", cls=Command,
              retired={"--json": "--out FILE.json", "--markdown": "--out FILE.md"}.get)
@click.argument("shards", type=click.Path(file_okay=False, exists=True))
@click.option("--checkpoint", type=CHECKPOINT, default=None,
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
@split_scheme_option()
@click.option("--samples", type=click.IntRange(min=0), default=20, show_default=True,
              help="K for the model's best-of-K (0: deterministic only): K futures drawn from its VAE encoders or "
                   "its future latent (--set future_latent=Z); a model with neither gets no best-of-K row.")
@click.option("--batch-size", type=click.IntRange(min=1), default=256, show_default=True,
              help="Windows per forward pass of the checkpoint (results do not depend on it).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the model's samples.")
@click.option("--threshold", default="val", show_default=True, metavar="P|val",
              help="val: each method's threshold of best F1 on the val split (same window set; per step, under "
                   "pcpa per sample), then applied as is, as the README's tables are scored; or a crossing "
                   "probability at which a step counts as crossing.")
@click.option("--out", "outs", multiple=True, type=click.Path(dir_okay=False),
              help="Write the report here, its format by the name: .json (every number) or .md (the tables); "
                   "repeatable. The tables go to stdout either way.")
@device_option()
@threads_option()
@progress_option()
@click.option("--unknown", "unknown_columns", multiple=True, metavar="GROUP.COLUMN",
              help="Ablation: set this input column to unknown in every window before any method sees it "
                   "(repeatable), e.g. attributes.motion_direction; the report's notes name it.")
@interruptible(lambda p: "nothing was written (the reports are written when the evaluation ends); rerun the "
               "same command to evaluate again")
def evaluate_cmd(shards, checkpoint, baselines, no_baselines, protocol, split, split_scheme, samples, batch_size, seed,
                 threshold, outs, device, threads, progress, unknown_columns):
    """Score a checkpoint and/or baselines on SHARDS under a named protocol.

    Every method runs on the same windows; every metric is pooled over the
    whole split. The run audits the splits (no clip in two splits) and reports
    window counts, index hashes and the windows already crossing during their
    observation. Baselines need no frames, so annotation-only shards suffice.
    """
    from pathlib import Path

    from model.evaluation.evaluate import EvaluateConfig, run_evaluate
    from model.evaluation.report import markdown, write_json, write_markdown

    writers = {".json": write_json, ".md": write_markdown}
    bad = [o for o in outs if Path(o).suffix not in writers]
    if bad:
        fail(f"--out {bad[0]}: expected a name ending in .json or .md")
    click.echo(f"threshold: {_threshold_reason(threshold, split)}", err=True)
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
    for o in outs:
        writers[Path(o).suffix](result, Path(o))
    click.echo(markdown(result))


# --- ptinet: predict, render -------------------------------------------------------------------

@main.command("predict")
@click.argument("checkpoint", type=CHECKPOINT)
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
@split_scheme_option()
@click.option("--batch-size", type=click.IntRange(min=1), default=256, show_default=True,
              help="Windows per forward pass (results do not depend on it).")
@device_option()
@threads_option()
@progress_option()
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
@click.argument("checkpoint", type=CHECKPOINT)
@device_option()
@threads_option()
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
@click.argument("checkpoint", type=CHECKPOINT)
@click.option("--format", "fmt", type=click.Choice(["export", "aoti", "torchscript", "onnx"]), required=True,
              help="export: a torch.export program (.pt2); aoti: an AOTInductor package (.pt2, compiled C++ "
                   "without Python's per-operator overhead; needs gcc, and minutes, to build); torchscript "
                   "(deprecated by torch 2.14 in favour of torch.export, kept while torch ships it); onnx "
                   "(needs pip install 'ptinet[onnx]').")
@click.option("--out", type=click.Path(dir_okay=False), required=True,
              help="The file to write: .pt2 (export, aoti), .pt (torchscript) or .onnx.")
@click.option("--horizon-frames", type=click.IntRange(min=1), default=None,
              help="Future frames the graph predicts [default: the checkpoint's training horizon].")
@device_option()
@threads_option()
def export_cmd(checkpoint, fmt, out, horizon_frames, device, threads):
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
        about = export_checkpoint(Path(checkpoint), Path(out), fmt=fmt, horizon=horizon_frames, device=device)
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
@click.option("--checkpoint", type=CHECKPOINT, default=None,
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
@device_option()
@threads_option()
def render_window_cmd(shards, out, video, checkpoint, baseline, clip, ped_id, index, horizon_s, threshold, device,
                      threads):
    """The paper's qualitative figure: a title (clip, pedestrian, current frame), the observed
    past box centres (blue), the current box (white), the true (green) and predicted (red) future
    box centres, a key, and (with a checkpoint) the crossing probability per future step on a
    labelled 0-1 scale with the threshold.

    Drawn on the shard's stored frame (240x420, upscaled 3x, boxes scaled) when it has frames,
    else on a plain canvas of the original image's aspect ratio.
    """
    from pathlib import Path

    from model.evaluation.render import RenderConfig, run_render

    try:
        res = run_render(RenderConfig(shards=Path(shards), out=Path(out), video=Path(video) if video else None,
                                      checkpoint=Path(checkpoint) if checkpoint else None, baseline=baseline,
                                      clip=clip, ped_id=ped_id, index=index, horizon_s=float(horizon_s),
                                      threshold=threshold, threads=threads, device=device))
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

    from model.evaluation.render import plot_training_curves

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
    """The reliability diagram of crossing probabilities from REPORT, a `ptinet evaluate --out FILE.json` report:
    per window set, observed crossing frequency against predicted probability in 15 equal-width bins,
    with the windows per bin, ECE, Brier and F1 at 0.5."""
    from model.evaluation.render import plot_calibration

    try:
        sets = plot_calibration(Path(report), Path(out), method=method)
    except ValueError as e:
        fail(str(e))
    click.echo(f"{', '.join(sets)} -> {out}")


@main.command("models")
@click.option("--json", "as_json", is_flag=True, help="Print every model's card as JSON, for scripts.")
def models_cmd(as_json):
    """List the model zoo: the named checkpoints installed with ptinet, one per role, each with its task,
    protocol, input set and JAAD test figures (this file's, and its study's mean [min, max] over seeds).

    Any command that takes a CHECKPOINT (evaluate, predict, stream, export, calibrate --out, render window,
    train --init-from) also takes a zoo name, e.g. `ptinet stream realtime-observable`.
    """
    import json

    from model.zoo import ZooError, models, table

    try:
        found = models()
    except ZooError as e:
        fail(str(e), code=1)
    if not found:
        fail("no zoo models installed", code=1)
    click.echo(json.dumps([m.card for m in found.values()], indent=1, ensure_ascii=False) if as_json else table(found))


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
@device_option()
@threads_option()
@progress_option()
@interruptible(lambda p: f"the stages finished so far are kept in {p['out']}; rerunning the same command resumes "
               "each stage (training from its last.pt)")
def demo_cmd(out, epochs, clips, frames, samples, tiny, device, threads, progress):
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
                                     tiny=tiny, threads=resolve_threads(threads), device=device,
                                     progress=progress), say=click.echo)
    except (RuntimeError, ValueError) as e:
        fail(str(e), code=1)
    click.echo(result.summary().split("\n\n", 1)[1])


if __name__ == "__main__":
    main()
