"""model/zoo.py and `ptinet models`: the installed zoo lists and resolves by name, every command that takes a
CHECKPOINT takes a zoo name, an unknown name is a usage error listing the zoo, a changed zoo file is refused,
and the wheel carries the zoo."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cli import main
from model import zoo
from pipeline.resume import sha256_file

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed():
    found = zoo.models()
    assert found, f"no zoo cards in {zoo.ZOO}"
    return found


def test_every_card_has_its_keys_and_names_an_unchanged_file(installed):
    for name, m in installed.items():
        assert set(zoo.CARD_KEYS) <= set(m.card), name
        assert m.path == zoo.ZOO / f"{name}.pt"
        assert sha256_file(m.path) == m.card["sha256"], f"{m.path} differs from its card"
        assert set(m.card["headline"]) <= {metric["name"] for metric in m.card["metrics"]}
    assert sum(m.path.stat().st_size for m in installed.values()) <= 30e6  # the zoo stays small enough to install


def test_models_prints_a_line_per_model_with_its_headline_figures(installed):
    res = CliRunner().invoke(main, ["models"])
    assert res.exit_code == 0, res.output
    lines = res.output.strip().split("\n")
    assert lines[0].split()[:4] == ["name", "task", "protocol", "inputs"]
    assert [line.split()[0] for line in lines[1:]] == list(installed)
    for line, m in zip(lines[1:], installed.values()):
        assert m.card["protocol"] in line and m.card["inputs"] in line and zoo.headline(m.card) in line


def test_models_json_is_the_cards(installed):
    res = CliRunner().invoke(main, ["models", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output) == [m.card for m in installed.values()]


def test_a_name_resolves_to_its_file_and_a_path_stays_a_path(installed, tmp_path):
    for name, m in installed.items():
        assert zoo.resolve(name) == m.path
        assert zoo.resolve(m.path) == m.path  # a zoo file named by its path is checked as well
    other = tmp_path / "mine.pt"
    other.write_bytes(b"not checked here")
    assert zoo.resolve(str(other)) == other


def test_a_command_runs_a_zoo_model_by_name(installed):
    name = next(n for n, m in installed.items() if m.card["inputs"] == "observable")
    res = CliRunner().invoke(main, ["stream", name], input='{"frame": 1, "tracks": {}, "ego": [0]}\n')
    assert res.exit_code == 0, res.output
    assert json.loads(res.output.split("\n")[0])["frame"] == 1


def _commands(tmp_path: Path, value: str) -> dict[str, list[str]]:
    """Every command that takes a CHECKPOINT, given ``value`` for it (the other arguments exist)."""
    shards = str(tmp_path)
    return {"stream": ["stream", value], "export": ["export", value, "--out", str(tmp_path / "m.pt2")],
            "predict": ["predict", value, shards, "--out", str(tmp_path / "p.json")],
            "calibrate": ["calibrate", value, shards], "evaluate": ["evaluate", shards, "--checkpoint", value],
            "render window": ["render", "window", shards, "--out", str(tmp_path / "w.png"), "--checkpoint", value],
            "train --init-from": ["train", shards, "--out", str(tmp_path / "run"), "--init-from", value]}


@pytest.mark.parametrize("command", list(_commands(Path("."), "x")))
def test_an_unknown_name_is_a_usage_error_that_lists_the_zoo(installed, tmp_path, command):
    res = CliRunner().invoke(main, _commands(tmp_path, "no-such-model")[command])
    assert res.exit_code == 2, res.output
    assert isinstance(res.exception, SystemExit)  # no traceback
    assert "no-such-model: no such checkpoint file, and not a zoo model" in res.output
    assert all(name in res.output for name in installed)


def _changed_copy(installed, tmp_path: Path) -> zoo.ZooModel:
    """A copy of one zoo model (card and file) in ``tmp_path`` whose file has one byte flipped."""
    m = next(iter(installed.values()))
    shutil.copy(m.path.with_suffix(".json"), tmp_path)
    data = bytearray(m.path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / m.path.name).write_bytes(bytes(data))
    return zoo.models(tmp_path)[m.name]


def test_a_zoo_file_that_differs_from_its_card_is_refused(installed, tmp_path):
    changed = _changed_copy(installed, tmp_path)
    with pytest.raises(zoo.ZooError, match=f"zoo model '{changed.name}': .* has sha256 .*, its card says"):
        zoo.resolve(changed.name, tmp_path)
    with pytest.raises(zoo.ZooError, match="its card says"):
        zoo.resolve(changed.path, tmp_path)


def test_the_command_line_refuses_a_changed_zoo_file_without_a_traceback(installed, tmp_path, monkeypatch):
    changed = _changed_copy(installed, tmp_path)
    monkeypatch.setattr(zoo, "ZOO", tmp_path)
    res = CliRunner().invoke(main, ["stream", changed.name], input="")
    assert res.exit_code == 2 and isinstance(res.exception, SystemExit), res.output
    assert "its card says" in res.output


def test_calibrate_does_not_write_over_a_zoo_model(installed, tmp_path):
    m = next(iter(installed.values()))
    res = CliRunner().invoke(main, ["calibrate", m.name, str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert "is a zoo model" in res.output and "--out" in res.output
    assert sha256_file(m.path) == m.card["sha256"]


def test_a_card_that_names_another_model_is_an_error(installed, tmp_path):
    m = next(iter(installed.values()))
    card = {**m.card, "name": "other"}
    (tmp_path / f"{m.name}.json").write_text(json.dumps(card), encoding="utf-8")
    with pytest.raises(zoo.ZooError, match="the card names 'other'"):
        zoo.models(tmp_path)


@pytest.mark.slow
def test_the_wheel_carries_the_zoo_and_finds_it_installed(installed, tmp_path):
    """A plain (non-editable) install has the zoo: the wheel holds every card and file, and model/zoo.py
    unpacked from it finds and verifies them there."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path)], cwd=REPO, check=True)
    wheel = next(tmp_path.glob("ptinet-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for name, m in installed.items():
            assert {f"zoo/{name}.json", f"zoo/{name}.pt"} <= names, name
        z.extractall(tmp_path / "site")
    code = ("from model import zoo; import sys; found = zoo.models(); "
            "assert zoo.ZOO.parent == __import__('pathlib').Path(sys.argv[1]), zoo.ZOO; "
            "print(' '.join(n for n in found if zoo.resolve(n)))")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "site")], cwd=tmp_path, capture_output=True,
                          text=True, env={"PATH": "", "PYTHONPATH": str(tmp_path / "site")})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == list(installed)


@pytest.fixture(scope="module")
def jaad_shards(jaad_root, tmp_path_factory) -> Path:
    """Annotation-only shards of every pedestrian of the real JAAD annotations (what the zoo was scored on)."""
    from pipeline.extract import ExtractConfig, run_extract

    out = tmp_path_factory.mktemp("jaad_all") / "shards"
    assert run_extract(ExtractConfig(dataset="jaad", root=jaad_root, out=out, all_pedestrians=True, frames=False,
                                     verbose=False)).ok
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pcpa-all-observable", "pie-observable"])
def test_a_zoo_model_scores_its_cards_figures_on_the_real_annotations(name, installed, jaad_shards, tmp_path):
    """The card's test figures, to the digits it prints, are what `ptinet evaluate` gives the file today on the
    same windows (the card's window counts and index hashes): a change of code that moves a figure fails here."""
    card = installed[name].card
    report_path = tmp_path / "report.json"
    res = CliRunner().invoke(main, ["evaluate", str(jaad_shards), "--checkpoint", name, "--split-scheme",
                                    card["split"]["scheme"], "--protocol", card["protocol"], "--split", "test",
                                    "--threads", "1", "--no-progress", "--out", str(report_path)])
    assert res.exit_code == 0, res.output
    report = json.loads(report_path.read_text(encoding="utf-8"))
    windows = {w["label"]: {"n": w["n_windows"]["test"], "index_hash": w["index_hash"]["test"]}
               for w in report["window_sets"]}
    assert windows == card["test"]["windows"]
    for metric in card["metrics"]:
        (row,) = [r for r in report["results"] if r["source"] == "checkpoint" and r["decoding"] == "deterministic"
                  and r["window_set"] == metric["window_set"]]
        value = row["trajectory"][metric["key"]] if metric["where"] == "trajectory" else \
            row["intention"][metric["where"]][metric["key"]]
        assert f"{value:.{metric['digits']}f}" == f"{metric['file']:.{metric['digits']}f}", metric["name"]


@pytest.mark.slow
def test_predict_cuts_the_windows_the_protocol_scores(installed, jaad_shards, tmp_path):
    """`ptinet predict` on the pie model's test split gives one row per window of the protocol's scored set
    (the published loaders' windows, read across a track's gaps), as its card counts them."""
    out = tmp_path / "pred.jsonl"
    res = CliRunner().invoke(main, ["predict", "pie-observable", str(jaad_shards), "--split", "test",
                                    "--split-scheme", "default", "--threads", "1", "--no-progress", "--out", str(out)])
    assert res.exit_code == 0, res.output
    (scored,) = installed["pie-observable"].card["test"]["windows"].values()
    assert len(out.read_text(encoding="utf-8").splitlines()) == scored["n"]


PINNED = REPO / "tests" / "data" / "zoo_predictions.jsonl"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pie-observable", "pcpa-all-observable"])
def test_predict_gives_the_pinned_predictions_on_the_real_annotations(name, installed, jaad_shards, tmp_path):
    """`ptinet predict` of two zoo models on the real test split: the row count and a spread of rows recorded
    by an earlier build (``tests/data/zoo_predictions.jsonl``, every so many rows of the whole output), equal
    to the printed digit (boxes to 0.001 px, one unit of rounding apart at most): moving or recomposing model
    code must not move a prediction."""
    pinned = [r for r in map(json.loads, PINNED.read_text(encoding="utf-8").splitlines()) if r["model"] == name]
    out = tmp_path / "pred.jsonl"
    res = CliRunner().invoke(main, ["predict", name, str(jaad_shards), "--split", "test", "--split-scheme",
                                    "default", "--threads", "1", "--no-progress", "--out", str(out)])
    assert res.exit_code == 0, res.output
    rows = out.read_text(encoding="utf-8").splitlines()
    assert len(rows) == pinned[0]["of"]
    for p in pinned:
        got, want = json.loads(rows[p["row"]]), p["prediction"]
        assert {k: v for k, v in got.items() if k not in ("boxes", "crossing_prob")} == \
            {k: v for k, v in want.items() if k not in ("boxes", "crossing_prob")}, p["row"]
        for key in ("boxes", "crossing_prob"):
            assert got[key] is None or want[key] is None or \
                abs(np.asarray(got[key], float) - np.asarray(want[key], float)).max() <= 1.5e-3, (p["row"], key)
            assert (got[key] is None) == (want[key] is None), (p["row"], key)
