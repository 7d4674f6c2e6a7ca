"""experiments/run_study.py: every study trains and scores what the retired run.sh did for its row (its record,
data/run_sh.jsonl), the runner's options reach `ptinet train` as the fields they name, and test looks are refused
where a study may not make them and logged where it may."""
import importlib.util
import json
import subprocess
import sys

import pytest

from labkit import REPO


def _module(relpath: str, name: str):
    """A lab script as a module, registered under ``name`` (its dataclasses look their module up)."""
    spec = importlib.util.spec_from_file_location(name, REPO / relpath)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


study = _module("experiments/run_study.py", "run_study")
record = _module("experiments/tests/run_sh_record.py", "run_sh_record")

# run.sh trained some set-ups under two names: main_runs' seed-0 runs, which `seeds` and `horizons` retrain as
# <name>_s0, and the tries that pcpa_row / ptinet_row train as a benchmark row (the row's val reports are the tries').
RUNS = "experiments/jaad/work/runs"
ALIAS = {f"{RUNS}/{m}": f"{RUNS}/{m}_s0"
         for m in ("default", "ptinet70", "default_h05", "ptinet70_h05", "default_lh", "ptinet70_lh")}
for _try, _row in (("pcpa-all_observable_epochs20_joint_unweighted", "pcpa-all-e20ju_observable"),
                   ("pcpa-all_observable_epochs20_joint_unweighted_sample", "pcpa-all-e20jus_observable"),
                   ("ptinet_observable_epochs20_every_step_joint", "ptinet-e20esj_observable"),
                   ("ptinet_annotated_all", "ptinet-all_annotated")):
    for _seed, _suffix in ((0, ""), (1, "_seed1")):
        ALIAS[f"{RUNS}/try_{_try}{_suffix}"] = f"{RUNS}/{_row}_s{_seed}"
# ...and scored such a try from its own run where the study scores the row's kept checkpoint (the same weights)
CKPT_ALIAS = {f"{a}/best.pt": f"results/jaad/benchmarks/best_{b.rsplit('/', 1)[1]}.pt"
              for a, b in ALIAS.items() if "/try_" in a}


@pytest.fixture(scope="module")
def run_sh():
    rows = [json.loads(line) for line in record.FIXTURE.read_text(encoding="utf-8").splitlines()]
    return rows


AFTER_RUN_SH = {"seed_spread", "tries_pie", "reads_crossing"}  # groups of studies written after run.sh retired: nothing to hold them to


@pytest.fixture(scope="module")
def planned():
    dirs = study.Dirs()
    studies = [study.load(name) for name in study.all_studies()]
    return [run for s in studies if s.spec.get("group") not in AFTER_RUN_SH for run in study.runs_of(s, dirs)]


def _out(run) -> str:
    return run.train[run.train.index("--out") + 1]


def test_every_run_sh_training_is_one_study_run_with_its_configuration(run_sh, planned):
    trained = {}
    for row in run_sh:
        if row["kind"] == "train":
            out = ALIAS.get(row["out"], row["out"])
            config = dict(row["config"], out=out)
            assert trained.setdefault(out, config) == config, f"{row['out']}: two configurations under one name"
    runs = {_out(r): r for r in planned}
    assert len(runs) == len(planned), "two study runs share a run folder"
    assert sorted(runs) == sorted(trained), "study runs and run.sh's trainings differ"
    for out, run in runs.items():
        if run.study.retired:  # its option is gone: nothing parses its command any more
            assert "crossing_wide=true" in run.train, f"{run.study.name}: retired, yet not for the wide head"
            continue
        assert record.train_config(run.train[2:]) == trained[out], f"{run.study.name}: {out}"


def test_every_run_sh_evaluation_is_one_study_score(run_sh, planned):
    dirs = study.Dirs()
    scored = set()
    for row in run_sh:
        if row["kind"] == "evaluate":
            ckpt, *rest = row["argv"]
            scored.add((CKPT_ALIAS.get(ckpt, ckpt), *rest))
    ours = []
    for run in planned:
        for score in run.scores:
            argv = study.evaluate_args(score, dirs)
            value = {k: argv[argv.index(k) + 1] for k in ("--checkpoint", "--split-scheme", "--protocol", "--split",
                                                           "--out")}
            md = [score["markdown"]] if score["markdown"] else []
            ours.append((*value.values(), *md))
    assert len(ours) == len(set(ours)), "a report is written by two scores"
    assert sorted(ours) == sorted(scored)


def test_studies_read_as_written():
    names = study.all_studies()
    assert len(names) > 100
    for name in names:
        s = study.load(name)
        assert s.spec["note"], f"{name}: no note"
        assert s.spec["protocol"] in ("ptinet", "pie", "pcpa") and s.spec["inputs"] in ("annotated", "observable")
        assert s.may_look_at_test == any(e["split"] == "test" for e in s.spec.get("score", [])), name
        for need in s.spec.get("needs", []):
            study.load(need)


def test_train_args_set_each_field_as_ptinet_train_reads_it():
    fields = {"train_stride": 8, "use_vae": False, "mirror": True, "drop_crossing_in_obs": False,
              "horizons_s": [0.5, 1.0], "scheme": "ptinet70", "trajectory": "displacement"}
    config = record.train_config(["shards", "--out", "o", *study.train_args(fields)])
    assert {k: config.get(k) for k in ("train_stride", "scheme")} == {"train_stride": 8, "scheme": "ptinet70"}
    assert config["model"]["use_vae"] is False and config["loss"]["trajectory"] == "displacement"
    assert config["mirror"] is True and config["drop_crossing_in_obs"] is False
    assert config["loss"]["horizons_s"] == [0.5, 1.0]


def _studies_in(tmp_path, monkeypatch, text: str):
    (tmp_path / "bases.toml").write_text((study.STUDIES / "bases.toml").read_text())
    (tmp_path / "tables.toml").write_text('[tries]\ncommands = [["true"]]\n')
    (tmp_path / "s.toml").write_text(text)
    monkeypatch.setattr(study, "STUDIES", tmp_path)


def test_a_study_that_may_not_look_at_test_cannot_score_it(tmp_path, monkeypatch):
    _studies_in(tmp_path, monkeypatch, 'note = "x"\nextends = "main"\nprotocol = "ptinet"\ninputs = "annotated"\n'
                '[[score]]\nsplit = "test"\nreport = "{res}/eval.json"\n')
    with pytest.raises(study.StudyError, match="may not look at test"):
        study.load("s")


def test_an_unknown_key_is_an_error_naming_the_file(tmp_path, monkeypatch):
    _studies_in(tmp_path, monkeypatch, 'note = "x"\nseed = 1\n')
    with pytest.raises(study.StudyError, match=r"s\.toml: unknown keys \['seed'\]"):
        study.load("s")


def test_dry_run_prints_the_commands_and_runs_none(tmp_path, capsys):
    res = tmp_path / "res"
    study.main(["--dry-run", "--redo", "--res", str(res), "--work", str(tmp_path / "work"),
                "pcpa-all-e20ju_observable"])
    out = capsys.readouterr().out.splitlines()
    trains = [line for line in out if line.startswith("ptinet train ")]
    assert len(trains) == 2 and all("class_weights=false" in t and "protocol=pcpa" in t for t in trains)
    assert sum(line.startswith("# test look: ") for line in out) == 2
    assert any("benchmarks.py" in line for line in out)
    assert not res.exists() and not (tmp_path / "work").exists()


def test_a_test_look_is_logged_and_a_finished_study_left_alone(tmp_path, monkeypatch):
    called = []
    monkeypatch.setattr(study.Runner, "call", lambda self, argv, stdout=None: called.append(argv))
    ckpt = tmp_path / "ckpt" / "benchmarks" / "best_pcpa-all-e20ju_observable_s0.pt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"weights")
    dirs = study.Dirs(res=str(tmp_path / "res"), work=str(tmp_path / "work"), ckpt=str(tmp_path / "ckpt"))
    runner = study.Runner(dirs, dry_run=False, nice=False)
    s = study.load("pcpa-all-e20ju_observable")
    s.seeds = [0]
    runner.study(s, redo=False, score_only=True, calibrate=False, split="test", protocol=None)
    assert [a[:2] for a in called] == [["ptinet", "evaluate"]]
    (line,) = (tmp_path / "res" / "test_log.jsonl").read_text().splitlines()
    look = json.loads(line)
    assert look["study"] == "pcpa-all-e20ju_observable" and look["split"] == "test" and look["protocol"] == "pcpa"
    assert look["checkpoint"] == ckpt.name and look["report"].endswith("eval_pcpa_observable_pcpa-all-e20ju-s0.json")
    assert look["report"] == "experiments/jaad/benchmarks/eval_pcpa_observable_pcpa-all-e20ju-s0.json"  # no machine path
    for score in study.runs_of(s, dirs)[0].scores:  # every report there: nothing is trained or scored again
        (tmp_path / score["report"]).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / score["report"]).write_text("{}")
    called.clear()
    runner.study(s, redo=False, score_only=False, calibrate=False, split=None, protocol=None)
    assert called == []
    val = next(sc["report"] for sc in study.runs_of(s, dirs)[0].scores if sc["split"] == "val")
    (tmp_path / val).unlink()  # one report gone: the run is kept (done) and only that report is made again
    (tmp_path / "work" / "runs" / "pcpa-all-e20ju_observable_s0").mkdir(parents=True)
    (tmp_path / "work" / "runs" / "pcpa-all-e20ju_observable_s0" / "done").touch()
    runner.study(s, redo=False, score_only=False, calibrate=False, split=None, protocol=None)
    evaluated = [a for a in called if a[:2] == ["ptinet", "evaluate"]]
    assert [a[a.index("--out") + 1] for a in evaluated] == [val]
    assert not any(a[:2] == ["ptinet", "train"] for a in called)


@pytest.mark.slow
def test_the_record_is_what_run_sh_runs():
    """data/run_sh.jsonl remade from run.sh in the git history (absent from a shallow clone)."""
    try:
        text = record.run_sh_text()
    except subprocess.CalledProcessError:
        pytest.skip(f"needs run.sh as of {record.RUN_SH_COMMIT} in the git history (a full clone)")
    rows = record.calls(text)
    expected = [json.loads(line) for line in record.FIXTURE.read_text(encoding="utf-8").splitlines()]
    assert record.record(rows) == expected
