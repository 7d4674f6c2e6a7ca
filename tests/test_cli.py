"""cli.py: every `ptinet train` option is a config field, named and defaulted as the field; --preset fills the rest."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import MISSING, fields

import click
import pytest

import cli
import data_manifest
from model.config import (BEST_BY, BOX_INPUTS, CROSSING_HEADS, CROSSING_TARGETS, DECODER_FEATURES, FLOW_BACKBONES, FLOW_TEMPORALS,
                          INPUT_SETS, PRESETS, TRAIN_PROTOCOLS, TRAJECTORY_LOSSES, TRAJECTORY_OUTPUTS, LossConfig, ModelConfig,
                          TrainConfig, preset_values)

CLASSES = (TrainConfig, LossConfig, ModelConfig)
FIELDS = {f.name: f for cls in CLASSES for f in fields(cls) if f.name not in ("loss", "model")}


def default(f):
    return f.default_factory() if f.default is MISSING else f.default


def options():
    """The options that set a config field: all but --preset, which picks the values of those not given."""
    return [p for p in cli.train_cmd.params if isinstance(p, click.Option) and p.name != "preset"]


@pytest.fixture
def parse(tmp_path):
    def parse(*args: str) -> TrainConfig:
        ctx = cli.train_cmd.make_context("train", [str(tmp_path), "--out", "run", *args])
        return cli.train_config(ctx)
    return parse


def test_config_module_imports_no_torch():
    code = "import sys, cli, model.config; assert 'torch' not in sys.modules, 'torch was imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_every_option_is_a_field_with_its_name_and_default():
    for p in options():
        assert p.name in FIELDS, f"--{p.name}: no config field of that name"
        f = FIELDS[p.name]
        expected = cli.TRAIN_OPTION_NAMES.get(p.name, "--" + p.name.removeprefix("use_").replace("_", "-"))
        assert p.opts[0] == expected, f"{p.name}: option {p.opts[0]}, expected {expected}"
        if p.name == "out":
            assert p.required and f.default is MISSING
            continue
        want = default(f)
        got = tuple(p.default) if p.multiple else p.default
        assert got == want, f"{p.opts[0]}: default {got!r}, field {p.name} has {want!r}"


def test_every_field_is_an_option_or_says_why_not():
    names = {p.name for p in cli.train_cmd.params}
    missing = sorted(set(FIELDS) - names - set(cli.TRAIN_FIELDS_NOT_OPTIONS))
    assert not missing, f"fields without an option: {missing}"
    assert set(cli.TRAIN_FIELDS_NOT_OPTIONS) <= set(FIELDS)
    assert not set(cli.TRAIN_FIELDS_NOT_OPTIONS) & {p.name for p in options()}


def _config(preset: str, protocol: str, **fields) -> TrainConfig:
    """TrainConfig of ``preset`` on ``protocol``, built from the preset table directly (not through click)."""
    values = {"shards": fields.pop("shards"), "out": "run", "protocol": protocol, **preset_values(preset, protocol),
              **fields}
    return cli.config_from_fields(values)


@pytest.mark.parametrize("protocol", TRAIN_PROTOCOLS)
def test_no_options_give_the_lean_preset_and_paper_the_classes_defaults(parse, tmp_path, protocol):
    lean = parse("--protocol", protocol)
    assert lean == _config("lean", protocol, shards=str(tmp_path))
    assert (lean.model.hidden, lean.model.use_vae, lean.mirror, lean.frames) == (128, False, True, False)
    assert parse("--protocol", protocol, "--preset", "paper") == TrainConfig(shards=str(tmp_path), out="run",
                                                                           protocol=protocol)


def test_an_option_given_beats_the_preset_even_at_the_classes_default(parse):
    config = parse("--hidden", "512", "--no-mirror", "--epochs", "200", "--best-by", "val_loss")
    assert (config.model.hidden, config.mirror, config.epochs, config.best_by) == (512, False, 200, "val_loss")
    assert config.model.decoder_hidden == 128  # the rest is still the preset's
    assert parse("--preset", "paper", "--hidden", "64").model.hidden == 64


def test_lean_follows_the_protocol():
    ptinet, pcpa = preset_values("lean", "ptinet"), preset_values("lean", "pcpa")
    assert ptinet["train_stride"] == 2 and "train_stride" not in pcpa  # pcpa's samples have no stride
    assert pcpa["best_by"] == "val_bce"  # pcpa has no trajectory to score on val
    assert preset_values("paper", "pie") == {}


def test_every_preset_value_is_an_option_of_its_type():
    by_name = {p.name: p for p in options()}
    for preset in PRESETS:
        for protocol in TRAIN_PROTOCOLS:
            for name, value in preset_values(preset, protocol).items():
                assert name in by_name, f"{preset}/{protocol}: {name} is no option"
                field_default = by_name[name].default
                want = bool if field_default is None else type(field_default)  # None: a bool | None field
                assert isinstance(value, want), f"{preset}/{protocol}: {name}={value!r}, expected a {want.__name__}"


def test_realtime_is_lean_narrower_with_one_encoder_layer_and_help_shows_it():
    for protocol in TRAIN_PROTOCOLS:
        lean, realtime = preset_values("lean", protocol), preset_values("realtime", protocol)
        changed = {k for k in realtime if realtime[k] != lean.get(k)}
        assert changed == {"hidden", "decoder_hidden", "layers"}
        assert realtime["hidden"] < lean["hidden"] and realtime["layers"] == 1
    by_name = {p.name: p for p in options()}
    assert "--preset lean: 2; --preset realtime: 1; --preset paper: 2" in by_name["layers"].help
    assert "realtime" not in by_name["epochs"].help  # shown only where it differs from lean


def test_help_gives_the_presets_values():
    by_name = {p.name: p for p in options()}
    assert "--preset lean: 128; --preset realtime: 64; --preset paper: 512" in by_name["hidden"].help
    assert "--preset lean: 10 for ptinet, 20 for pie and pcpa; --preset paper: 200" in by_name["epochs"].help
    assert "--preset lean: val_ade for ptinet and pie, val_bce for pcpa; --preset paper: val_loss" in by_name["best_by"].help
    # a person can read what "unset" means, and which options the lean preset leaves idle
    assert ("--preset lean: false for ptinet, the protocol's for pie and pcpa; --preset paper: the protocol's"
            in by_name["drop_crossing_in_obs"].help)
    assert "Not used by --preset lean (the lean preset has no VAE)" in by_name["latent"].help
    with pytest.raises(ValueError, match="expected one of"):
        preset_values("fast", "ptinet")


def test_choices_are_the_configs():
    choices = {p.name: tuple(p.type.choices) for p in options() if isinstance(p.type, click.Choice)}
    assert choices == {"best_by": BEST_BY, "trajectory": TRAJECTORY_LOSSES, "box_input": BOX_INPUTS,
                       "trajectory_output": TRAJECTORY_OUTPUTS, "decoder_feature": DECODER_FEATURES,
                       "crossing_head": CROSSING_HEADS, "crossing_target": CROSSING_TARGETS,
                       "flow_backbone": FLOW_BACKBONES, "flow_temporal": FLOW_TEMPORALS, "inputs": tuple(INPUT_SETS),
                       "protocol": TRAIN_PROTOCOLS, "scheme": tuple(cli.SPLIT_SCHEMES),
                       "train_split": data_manifest.SPLITS, "val_split": data_manifest.SPLITS}
    # the schemes are the manifests' own, so a typo is refused before any shard is read
    assert set(data_manifest.load("jaad").split_schemes) <= set(cli.SPLIT_SCHEMES)


@pytest.mark.parametrize("args, field, value", [
    (("--keep-crossing-obs",), "drop_crossing_in_obs", False),
    (("--keep-crossing-in-obs",), "drop_crossing_in_obs", False),
    (("--bf16-encoders",), "media_bf16", True),
    (("--media-bf16",), "media_bf16", True),
    (("--no-vae",), "use_vae", False),
    (("--no-frames",), "frames", False),
    (("--loss-horizon", "0.5", "--loss-horizon", "1.0"), "horizons_s", (0.5, 1.0)),
    (("--trajectory-loss", "displacement"), "trajectory", "displacement"),
    (("--hidden", "128"), "hidden", 128),
    (("--inputs", "observable"), "inputs", "observable"),
    (("--protocol", "pie"), "obs_len", 15),
    (("--protocol", "pie"), "train_all_pedestrians", True),
    (("--protocol", "pie", "--obs-len", "12"), "obs_len", 12),
    (("--protocol", "pie", "--drop-crossing-in-obs"), "drop_crossing_in_obs", True),
])
def test_options_reach_their_field(parse, args, field, value):
    config = parse(*args)
    owner = config.model if hasattr(config.model, field) else config.loss if hasattr(config.loss, field) else config
    assert getattr(owner, field) == value


def _interrupt(args: list[str], started, *, cwd, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``python -c 'import cli; cli.<group>()' ARGS`` in its own process group, wait until
    ``started()``, send SIGINT to the whole group (as Ctrl-C in a terminal does) and collect it."""
    import os
    import signal
    import time

    # SIGINT back to its default in the child, as in a terminal: a pytest started in the background by a
    # non-interactive shell inherits SIGINT ignored, and so would the command, which then never sees the Ctrl-C.
    p = subprocess.Popen([sys.executable, "-c", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, cwd=cwd,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.time()
    while not started() and p.poll() is None and time.time() - t0 < timeout:
        time.sleep(0.1)
    assert p.poll() is None, "the command ended before it could be interrupted"
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=60)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


REPO = __import__("pathlib").Path(cli.__file__).resolve().parent


def test_ctrl_c_during_extract_exits_130_and_says_a_rerun_resumes(tmp_path):
    from pipeline.sample import SampleConfig, write_sample

    root = write_sample(SampleConfig(out=tmp_path / "JAAD", clips=3, frames=48, width=320, height=180))
    out = tmp_path / "shards"
    res = _interrupt(["import cli; cli.prep()", "extract", "--dataset", "jaad", "--root", str(root), "--out", str(out),
                      "--shard-delay", "2", "--no-progress"], lambda: any(out.rglob("*.h5")), cwd=REPO)
    assert res.returncode == 130, res.stderr
    assert "Traceback" not in res.stderr and "Aborted!" not in res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("interrupted: ") and "clips done in" in last and "rerunning the same command resumes" in last


@pytest.mark.slow
def test_ctrl_c_during_train_exits_130_and_names_resume(tmp_path):
    from model_shards import make_shards

    make_shards(tmp_path / "shards", tracks=6, length=200, val=1)
    run = tmp_path / "run"
    res = _interrupt(["import cli; cli.main()", "train", str(tmp_path / "shards"), "--out", str(run), "--epochs", "500",
                      "--batch-size", "1", "--hidden", "8", "--latent", "4", "--decoder-hidden", "8", "--no-progress"],
                     lambda: (run / "last.pt").exists(), cwd=REPO)
    assert res.returncode == 130, res.stderr
    assert "Traceback" not in res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert "finished and saved in" in last and "--resume" in last


def test_every_option_has_help():
    def commands(group, prefix):
        for name, cmd in group.commands.items():
            if isinstance(cmd, click.Group):
                yield from commands(cmd, f"{prefix} {name}")
            else:
                yield f"{prefix} {name}", cmd

    missing = [f"{name} {p.opts[0]}" for g, n in ((cli.prep, "ptinet-prep"), (cli.main, "ptinet"))
               for name, cmd in commands(g, n) for p in cmd.params
               if isinstance(p, click.Option) and not p.hidden and not p.help]
    assert not missing, f"options without help: {missing}"


@pytest.mark.parametrize("command", ["train", "evaluate", "predict", "demo", ("render", "window")])
def test_every_command_that_runs_the_model_takes_threads(command):
    cmd = cli.main.commands[command] if isinstance(command, str) else cli.main.commands[command[0]].commands[command[1]]
    threads = next((p for p in cmd.params if p.name == "threads"), None)
    assert threads is not None, f"{command}: no --threads"
    assert threads.default == 0 and "0 = the default" in threads.help
