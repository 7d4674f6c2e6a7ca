"""experiments/make_cards.py: the zoo's cards are what the lab's reports give, and their study figures are the
ones benchmarks.md tabulates for the same study."""
from __future__ import annotations

import pytest

from model import zoo
from pipeline.resume import sha256_file
from labkit import REPO, load_script

make_cards = load_script("experiments/make_cards.py")
benchmarks = load_script("experiments/jaad/benchmarks.py")
BENCHMARKS_MD = REPO / "experiments" / "jaad" / "benchmarks.md"
SECTIONS = {"pie": "## pie protocol", "ptinet": "## ptinet protocol", "pcpa": "## PCPA crossing benchmark"}


@pytest.fixture(scope="module")
def cards():
    return {e.name: make_cards.card(e) for e in make_cards.ENTRIES}


def test_every_zoo_model_has_an_entry_and_every_entry_a_model():
    assert sorted(zoo.models()) == sorted(e.name for e in make_cards.ENTRIES)


def test_the_committed_cards_are_what_the_reports_give(cards):
    for name, card in cards.items():
        committed = (zoo.ZOO / f"{name}.json").read_text(encoding="utf-8")
        assert committed == make_cards.text(card), (
            f"zoo/{name}.json is not what the reports give: run python experiments/make_cards.py")


def test_a_card_names_its_file_and_the_report_that_scored_it(cards):
    for name, card in cards.items():
        assert card["sha256"] == sha256_file(zoo.ZOO / card["file"])
        own = make_cards.study_reports(next(e for e in make_cards.ENTRIES if e.name == name))[card["seed"]][1]
        assert own["checkpoint"]["sha256"] == card["sha256"]
        assert card["split"]["scored_on"] == own["data"]["split"] == "test"
        for metric in card["metrics"]:
            assert metric["study"]["min"] <= metric["file"] <= metric["study"]["max"], (name, metric["name"])


def _table(section: str) -> list[dict[str, str]]:
    """The rows of benchmarks.md's table under ``section``'s heading, as {column: cell}."""
    lines = BENCHMARKS_MD.read_text(encoding="utf-8").split("\n")
    start = lines.index(next(line for line in lines if line.startswith(section)))
    rows = [line for line in lines[start:] if line.startswith("|")]
    end = next((i for i in range(1, len(rows)) if rows[i].startswith("| method")), len(rows))
    cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows[:end]]
    return [dict(zip(cells[0], r)) for r in cells[2:]]


def test_each_cards_study_figures_are_its_row_of_benchmarks_md(cards):
    for name, card in cards.items():
        study = card["study"]["name"]
        label = f"ours, trained on {benchmarks.TRAINED_ON[study]} ("
        rows = [r for r in _table(SECTIONS[card["protocol"]])
                if r["method"].startswith(label) and r["inputs"] == card["inputs"]]
        assert len(rows) == 1, f"{name}: {len(rows)} rows of study {study!r} in benchmarks.md"
        n = len(card["study"]["seeds"])
        assert rows[0]["method"].endswith(f"({n} run{'s' * (n > 1)})"), (name, rows[0]["method"])
        for metric in card["metrics"]:
            assert rows[0][metric["name"]] == zoo.spread(metric, n), (name, metric["name"])
