"""cli.py: `ptinet train`'s options are generated from the config fields; --set and --config take the rest;
the shared options mean one thing on every command."""
from __future__ import annotations

import json
import subprocess
import sys

import click
import pytest
import torch
from click.testing import CliRunner

import cli
from model.network.config import (PRESETS, TRAIN_PROTOCOLS, TrainConfig, config_fields, field_default, ignored_fields, resolve,
                          parse_value, preset_values)

FIELDS = config_fields()
SPECIAL = ("out", "preset", "config", "set")  # the train options that are not one field each


def options():
    """The options that set one config field: all but those of SPECIAL."""
    return [p for p in cli.train_cmd.params if isinstance(p, click.Option) and p.name not in SPECIAL]


@pytest.fixture
def parse(tmp_path):
    def parse(*args: str) -> TrainConfig:
        ctx = cli.train_cmd.make_context("train", [str(tmp_path), "--out", "run", *args])
        return cli.train_config(ctx)
    return parse


def invoke(*args: str, group=None) -> click.testing.Result:
    return CliRunner().invoke(group or cli.main, list(args))


def test_config_module_imports_no_torch():
    code = "import sys, cli, model.network.config; assert 'torch' not in sys.modules, 'torch was imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_every_field_has_help_and_every_flag_is_a_field_with_its_name_default_and_help():
    assert not [n for n, f in FIELDS.items() if not f.metadata.get("help")], "fields without help"
    for p in options():
        assert p.name in FIELDS, f"{p.opts[0]}: no config field of that name"
        assert p.name in cli.TRAIN_FLAGS
        assert p.opts[0] == cli.train_option_name(p.name)
        assert p.default == field_default(p.name), f"{p.opts[0]}: default {p.default!r}"
        assert p.help.startswith(cli.field_help(p.name)), f"{p.opts[0]}: help is not the field's"
        if FIELDS[p.name].metadata["choices"]:
            assert tuple(p.type.choices) == FIELDS[p.name].metadata["choices"]
    assert {p.name for p in options()} == set(cli.TRAIN_FLAGS)


def test_at_most_25_flags_and_every_other_field_is_settable_or_derived():
    flags = [p for p in cli.train_cmd.params if isinstance(p, click.Option)]
    assert len(flags) <= 25, [p.opts[0] for p in flags]
    for name, f in FIELDS.items():
        if name in cli.TRAIN_FLAGS or name == "out":
            continue
        if f.metadata["derived"]:
            with pytest.raises(ValueError, match="not set by hand"):
                parse_value(name, "1")
        else:
            parse_value(name, field_default(name) if field_default(name) is not None else "none")


def test_generated_help_shows_every_flag_and_the_presets_values():
    out = invoke("train", "--help").output
    for p in options():
        assert p.opts[0] in out
    by_name = {p.name: p for p in options()}
    assert "--preset lean: 128; --preset realtime: 64; --preset paper: 512" in by_name["hidden"].help
    assert "--preset lean: 10 for ptinet, 20 for pie and pcpa; --preset paper: 200" in by_name["epochs"].help
    assert "realtime" not in by_name["epochs"].help  # shown only where it differs from lean
    assert "[s]" in by_name["horizon_s"].help  # the unit from the field's metadata


@pytest.mark.parametrize("protocol", TRAIN_PROTOCOLS)
def test_no_options_give_the_lean_preset_and_paper_the_classes_defaults(parse, tmp_path, protocol):
    lean = parse("--protocol", protocol)
    want = cli.config_from_fields({**preset_values("lean", protocol), "protocol": protocol, "shards": str(tmp_path),
                                   "out": "run"})
    assert lean == want
    assert (lean.model.hidden, lean.model.use_vae, lean.mirror, lean.frames) == (128, False, True, False)
    assert parse("--protocol", protocol, "--preset", "paper") == resolve(TrainConfig(shards=str(tmp_path), out="run",
                                                                                   protocol=protocol))


def test_a_flag_or_set_given_beats_the_preset_even_at_the_classes_default(parse):
    config = parse("--hidden", "512", "--set", "mirror=false", "--epochs", "200", "--set", "best_by=val_loss")
    assert (config.model.hidden, config.mirror, config.epochs, config.best_by) == (512, False, 200, "val_loss")
    assert config.model.decoder_hidden == 128  # the rest is still the preset's
    assert parse("--preset", "paper", "--hidden", "64").model.hidden == 64


def test_every_preset_value_is_a_field_of_its_type():
    for preset in PRESETS:
        for protocol in TRAIN_PROTOCOLS:
            for name, value in preset_values(preset, protocol).items():
                assert parse_value(name, value) == value, f"{preset}/{protocol}: {name}={value!r}"
    with pytest.raises(ValueError, match="expected one of"):
        preset_values("fast", "ptinet")


@pytest.mark.parametrize("item, field, value", [
    ("decoder_hidden=64", "decoder_hidden", 64),
    ("horizons_s=0.5,1.0", "horizons_s", (0.5, 1.0)),
    ("use_ego=false", "use_ego", False),
    ("use_appearance=yes", "use_appearance", True),
    ("drop_crossing_in_obs=none", "drop_crossing_in_obs", True),  # unset: the protocol's
    ("model.dropout=0.25", "dropout", 0.25),
    ("trajectory=rmse", "trajectory", "rmse"),
])
def test_set_is_typed_from_the_dataclass(parse, item, field, value):
    config = parse("--set", item)
    owner = config.model if hasattr(config.model, field) else config.loss if hasattr(config.loss, field) else config
    assert getattr(owner, field) == value


@pytest.mark.parametrize("item, message", [
    ("hiden=64", "no config field 'hiden'; closest: hidden"),
    ("hidden=many", "hidden: expected int, got 'many'"),
    ("trajectory=l2", "trajectory: expected one of rmse, displacement"),
    ("use_frames=true", "use_frames is not set by hand"),
    ("hidden", "expected FIELD=VALUE"),
    ("out=elsewhere", "out is given with --out"),
])
def test_set_of_an_unknown_or_mistyped_field_exits_2_naming_it(tmp_path, item, message):
    res = invoke("train", str(tmp_path), "--set", item)
    assert res.exit_code == 2 and message in res.output, res.output
    assert "Traceback" not in res.output


@pytest.mark.parametrize("args, refused", [
    (("--set", "latent=8"), "never reads latent (use_vae is off: no VAE)"),  # the lean preset has no VAE
    (("--inputs", "observable", "--set", "use_scene=false"), "never reads use_scene (inputs observable"),
    (("--set", "train_max_time_to_event=90"), "train_max_time_to_event applies to protocol pcpa's samples only"),
    (("--protocol", "pcpa", "--set", "drop_crossing_in_obs=true"), "never reads drop_crossing_in_obs (protocol pcpa"),
    (("--set", "flow_backbone=resnet18"), "never reads flow_backbone (flow is off)"),
])
def test_a_field_the_run_never_reads_is_refused(tmp_path, args, refused):
    res = invoke("train", str(tmp_path), *args)
    assert res.exit_code == 2 and refused in res.output, res.output


def test_the_same_fields_are_read_once_their_switch_is_on(parse):
    assert parse("--vae", "--set", "latent=8").model.latent == 8
    assert parse("--protocol", "pcpa", "--set", "train_max_time_to_event=90").train_max_time_to_event == 90
    assert "latent" in ignored_fields(parse()) and "latent" not in ignored_fields(parse("--preset", "paper"))


@pytest.mark.parametrize("old, new", [
    ("--decoder-hidden", "--set decoder_hidden=VALUE"), ("--no-ego", "--set use_ego=false"),
    ("--mirror", "--set mirror=true"), ("--keep-crossing-obs", "--set drop_crossing_in_obs=false"),
    ("--loss-horizon", "--set horizons_s=VALUE"), ("--scheme", "--split-scheme VALUE"),
])
def test_a_retired_flag_names_its_new_spelling(tmp_path, old, new):
    res = invoke("train", str(tmp_path), old, "1")
    assert res.exit_code == 2 and f"{old} is no longer a flag of train: use {new}" in res.output, res.output


def test_config_files_toml_and_json_give_fields_and_flags_win(parse, tmp_path):
    toml = tmp_path / "x.toml"
    toml.write_text('hidden = 64\nepochs = 3\n[model]\ndecoder_hidden = 32\n[loss]\nhorizons_s = [0.5]\n')
    c = parse("--config", str(toml), "--epochs", "5")
    assert (c.model.hidden, c.model.decoder_hidden, c.loss.horizons_s, c.epochs) == (64, 32, (0.5,), 5)
    flat = tmp_path / "x.json"
    flat.write_text(json.dumps({"hidden": 16, "use_ego": False}))
    assert parse("--config", str(flat)).model.use_ego is False
    flat.write_text(json.dumps({"hiden": 16}))
    res = invoke("train", str(tmp_path), "--config", str(flat))
    assert res.exit_code == 2 and "x.json: no config field 'hiden'; closest: hidden" in res.output, res.output


def test_config_json_of_a_run_trains_it_again_to_the_same_weights(tmp_path, monkeypatch):
    from model_shards import make_shards

    make_shards(tmp_path / "shards", tracks=4, length=80, val=1)
    monkeypatch.chdir(tmp_path)
    first = invoke("train", "shards", "--epochs", "1", "--hidden", "8", "--set", "decoder_hidden=8", "--seed", "3",
                   "--threads", "1", "--no-progress")
    assert first.exit_code == 0, first.output
    run = next((tmp_path / "runs").iterdir())  # --out defaults to runs/<date>-<time>, and says so
    assert first.output.startswith("train: preset lean, protocol ptinet, inputs annotated, split scheme default, "
                                   "4 shards, ") and f"-> runs/{run.name}" in first.output
    again = invoke("train", "shards", "--config", str(run / "config.json"), "--out", "again", "--no-progress")
    assert again.exit_code == 0, again.output
    a, b = (torch.load(p / "last.pt", weights_only=True)["model"] for p in (run, tmp_path / "again"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    other = invoke("train", "shards", "--config", str(run / "config.json"), "--out", "other", "--seed", "4",
                   "--no-progress")
    assert other.exit_code == 0
    c = torch.load(tmp_path / "other" / "last.pt", weights_only=True)["model"]
    assert not all(torch.equal(a[k], c[k]) for k in a)  # the flag beside --config is what changed


def test_resume_needs_out_and_a_truncated_last_pt_names_both_ways_on(tmp_path):
    from model_shards import make_shards

    assert "--resume needs --out" in invoke("train", str(tmp_path), "--resume").output
    make_shards(tmp_path / "shards", tracks=3, length=61, val=1)
    run = tmp_path / "run"
    run.mkdir()
    (run / "last.pt").write_bytes(b"PK\x03\x04 truncated")
    (run / "best.pt").write_bytes(b"")
    res = invoke("train", str(tmp_path / "shards"), "--out", str(run), "--resume", "--no-progress")
    assert res.exit_code == 2, res.output
    assert f"--init-from {run / 'best.pt'}" in res.output and f"remove {run / 'last.pt'}" in res.output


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
                      "--batch-size", "1", "--hidden", "8", "--set", "decoder_hidden=8", "--no-progress"],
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




# --- the shared options: one declaration, one meaning, on every command --------------------------

def command(name: str) -> click.Command:
    group, *path = name.split()
    cmd = cli.prep if group == "ptinet-prep" else cli.main
    for part in path:
        cmd = cmd.commands[part]
    return cmd


def option(name: str, dest: str) -> click.Option:
    found = [p for p in command(name).params if p.name == dest]
    assert found, f"{name}: no --{dest.replace('_', '-')}"
    return found[0]


NETWORK = ["ptinet train", "ptinet evaluate", "ptinet predict", "ptinet calibrate", "ptinet stream", "ptinet export",
           "ptinet demo", "ptinet render window"]


@pytest.mark.parametrize("name", [*NETWORK, "ptinet-prep flow"])
def test_every_command_that_runs_a_network_takes_threads_and_device_meaning_the_same(name):
    threads, device = option(name, "threads"), option(name, "device")
    assert (threads.default, threads.help, threads.type.min) == (0, cli.field_help("threads"), 0)
    assert "0: one thread everywhere" in threads.help
    assert (device.default, device.help, type(device.type)) == ("auto", cli.field_help("device"), cli.DeviceType)


@pytest.mark.parametrize("name, dest", [(n, "progress") for n in (
    "ptinet-prep extract", "ptinet-prep verify", "ptinet-prep flow", "ptinet-prep visual", "ptinet train",
    "ptinet evaluate", "ptinet predict", "ptinet calibrate", "ptinet demo")] + [(n, "part") for n in (
    "ptinet-prep extract", "ptinet-prep flow", "ptinet-prep visual")] + [(n, "split_scheme") for n in (
    "ptinet-prep extract", "ptinet-prep status", "ptinet evaluate", "ptinet predict")] + [("ptinet train", "scheme")])
def test_progress_part_and_split_scheme_are_one_declaration(name, dest):
    reference = {"progress": option("ptinet train", "progress"), "part": option("ptinet-prep extract", "part"),
                 "split_scheme": option("ptinet evaluate", "split_scheme"), "scheme": option("ptinet evaluate",
                                                                                            "split_scheme")}[dest]
    got = option(name, dest)
    assert (got.opts, got.secondary_opts, got.default, got.help) == (reference.opts, reference.secondary_opts,
                                                                    reference.default, reference.help)
    if dest in ("split_scheme", "scheme"):
        assert tuple(got.type.choices) == tuple(cli.SPLIT_SCHEMES)


@pytest.fixture
def captured(monkeypatch):
    """The config each stage would run with, the stage itself replaced."""
    import model.demo
    import pipeline.flow

    seen = {}

    class Done:
        ok, summary = True, staticmethod(lambda: "done")

    def keep(name):
        def stage(config, **kw):
            seen[name] = config
            raise SystemExit(0)
        return stage

    monkeypatch.setattr(pipeline.flow, "run_flow", keep("flow"))
    monkeypatch.setattr(model.demo, "run_demo", keep("demo"))
    return seen


def test_threads_0_is_one_thread_for_flow_and_the_demo_too(tmp_path, captured):
    invoke("flow", str(tmp_path), "--method", "dis", group=cli.prep)
    invoke("demo", "--out", str(tmp_path / "d"))
    assert captured["flow"].threads == 1 and captured["demo"].threads == 1
    invoke("flow", str(tmp_path), "--method", "dis", "--threads", "2", group=cli.prep)
    assert captured["flow"].threads == 2


def test_threads_above_the_core_count_warn_and_a_bad_device_is_refused(tmp_path, captured):
    res = invoke("flow", str(tmp_path), "--method", "dis", "--threads", "4096", group=cli.prep)
    assert f"warning: --threads 4096 is above this machine's {cli._cores()} core" in res.output
    assert "warning" not in invoke("flow", str(tmp_path), "--method", "dis", "--threads", "1", group=cli.prep).output
    bad = invoke("evaluate", str(tmp_path), "--device", "gpu")
    assert bad.exit_code == 2 and "expected auto, cpu, cuda or cuda:N, got 'gpu'" in bad.output


@pytest.mark.parametrize("name", ["ptinet-prep flow", "ptinet-prep visual", "ptinet-prep status", "ptinet-prep verify"])
def test_the_folder_they_read_is_named_shards(name):
    out = invoke(*name.split()[1:], "--help", group=cli.prep).output
    assert "[SHARDS]" in out.splitlines()[0] and "SHARDS" in out.split("Options:")[0].split("\n", 1)[1]


def test_status_tracks_takes_the_split_scheme(tmp_path):
    from model_shards import make_shards

    make_shards(tmp_path / "s", tracks=2, length=40, val=1)
    res = invoke("status", str(tmp_path / "s"), "--tracks", "--split-scheme", "ptinet70", group=cli.prep)
    assert res.exit_code == 0 and "ptinet70 split" in res.output, res.output
    rows = json.loads(invoke("status", str(tmp_path / "s"), "--tracks", "--json", group=cli.prep).output)
    assert {r["split"] for r in rows} <= {"train", "val", "test", "none"} and len(rows) == 2


def test_evaluate_writes_one_report_per_out_by_its_suffix(tmp_path):
    res = invoke("evaluate", str(tmp_path), "--out", str(tmp_path / "e.csv"))
    assert res.exit_code == 2 and "--out" in res.output and ".json or .md" in res.output
    assert "--json is no longer a flag of evaluate: use --out FILE.json" in invoke(
        "evaluate", str(tmp_path), "--json", "e.json").output


# --- the first hour's messages -----------------------------------------------------------------

def test_flow_and_visual_on_annotation_only_shards_say_so_first_and_exit_2(tmp_path):
    from model_shards import make_shards

    make_shards(tmp_path / "s", tracks=2, length=40, val=1)  # annotation-only: no frames
    for args in (["flow", str(tmp_path / "s"), "--weights", str(tmp_path / "missing.pth")],  # raft, no weights
                 ["visual", str(tmp_path / "s")]):
        res = invoke(*args, "--no-progress", group=cli.prep)
        assert res.exit_code == 2, res.output
        assert "none of its 2 shards has frames (annotation-only shards)" in res.output, res.output
        assert "weights" not in res.output.lower()


def test_evaluate_says_which_threshold_and_why(tmp_path, monkeypatch):
    import model.evaluation.evaluate

    def stop(config):
        raise ValueError("stopped")

    monkeypatch.setattr(model.evaluation.evaluate, "run_evaluate", stop)
    res = invoke("evaluate", str(tmp_path))
    assert "threshold: each method's threshold of best F1 on the val split (the default, as the README's tables" \
        in res.output
    assert option("ptinet evaluate", "threshold").default == "val"
    assert "threshold: 0.5 for every method (--threshold 0.5)" in invoke("evaluate", str(tmp_path), "--threshold",
                                                                         "0.5").output
    assert "optimistic" in invoke("evaluate", str(tmp_path), "--split", "val").output


def test_the_expected_cuda_home_note_is_silenced_and_other_notes_are_kept():
    code = ("import logging; from model.serving.export import _quiet_cuda_home; _quiet_cuda_home(); "
            "log = logging.getLogger('torch.utils.cpp_extension'); "
            "log.warning(\"No CUDA runtime is found, using CUDA_HOME='/usr/local'\"); log.warning('another note')")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert "No CUDA runtime" not in res.stderr and "another note" in res.stderr


def test_docs_config_md_holds_the_generated_field_table():
    text = (REPO / "docs" / "config.md").read_text(encoding="utf-8")
    table = cli.field_table(markdown=True)
    assert text.rstrip().endswith(table), "docs/config.md: regenerate its table with `ptinet fields --markdown`"


def test_only_trains_retired_flags_point_at_set():
    res = invoke("evaluate", ".", "--hidden", "8")
    assert res.exit_code == 2 and "--set" not in res.output and "No such option" in res.output


@pytest.mark.parametrize("given", ["data", "data/JAAD/annotations"])
def test_a_root_one_level_off_names_the_folder_that_holds_the_annotations(tmp_path, given):
    from pipeline.sample import SampleConfig, write_sample

    write_sample(SampleConfig(out=tmp_path / "data" / "JAAD", clips=3, frames=48, width=320, height=180))
    res = invoke("extract", "--dataset", "jaad", "--root", str(tmp_path / given), "--out", str(tmp_path / "s"),
                 group=cli.prep)
    assert res.exit_code == 2, res.output
    assert f"has no JAAD annotations; {tmp_path / 'data' / 'JAAD'} does: use --root {tmp_path / 'data' / 'JAAD'}" \
        in res.output, res.output
