"""experiments/tables.py: the README's headline tables are what the committed reports give, and a row cannot
claim more than its reports."""
import json
import re

import pytest
from labkit import REPO, load_script

tables = load_script("experiments/tables.py")


def test_the_readmes_headline_tables_are_the_ones_the_committed_reports_give():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert tables.differing(readme) == [], "run python experiments/tables.py --write"
    for t in tables.TABLES:  # every table is in the README once, so none is checked against nothing
        assert readme.count(tables.markers(t.name)[0]) == 1


def test_check_and_write_round_trip_through_a_readme(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# Top\n\n" + "".join(f"{a}\nold figures\n{b}\n\nprose kept\n"
                                            for a, b in map(tables.markers, tables.NAMES)),
                      encoding="utf-8")
    assert tables.main(["--check", "--readme", str(readme)]) == 1
    assert tables.main(["--write", "--readme", str(readme)]) == 0
    text = readme.read_text(encoding="utf-8")
    assert "old figures" not in text and text.count("prose kept") == len(tables.NAMES)
    assert tables.main(["--check", "--readme", str(readme)]) == 0


def test_a_readme_without_a_tables_markers_is_refused():
    with pytest.raises(tables.TableError, match="table:pie"):
        tables.put("# Top\n", "pie", ["| a |"])


def _report(path, *, inputs="observable", ade=10.0, n=100, scheme="default", protocol="ptinet"):
    results = []
    for s in ("0.5s", "1.0s", "1.5s"):
        results += [{"source": "checkpoint", "method": "ptinet[x]", "inputs": inputs, "decoding": "deterministic",
                     "window_set": s, "trajectory": {"ADE": ade, "FDE": 2 * ade}, "intention": None},
                    {"source": "baseline", "method": "constant_velocity", "inputs": "observable",
                     "decoding": "deterministic", "window_set": s, "trajectory": {"ADE": 20.0, "FDE": 40.0},
                     "intention": None}]
    path.write_text(json.dumps({
        "protocol": {"name": protocol}, "data": {"split": "test", "split_scheme": scheme}, "results": results,
        "window_sets": [{"label": s, "n_windows": {"test": n}, "index_hash": {"test": f"h{n}"}}
                        for s in ("0.5s", "1.0s", "1.5s")]}), encoding="utf-8")


def _table(*rows):
    return tables.Table("t", "ptinet", "default", "Caption.", tables._ptinet_columns(), rows,
                        ("constant_velocity",), 2)


def test_a_row_is_the_mean_min_and_max_of_its_seeds_beside_the_baseline(tmp_path):
    _report(tmp_path / "a_s0.json", ade=10.0)
    _report(tmp_path / "a_s1.json", ade=14.0)
    lines = tables.render(_table(tables.Row("ours", "observable", ("a_s*.json",))), tmp_path)
    assert "| ours | observable | 2 | 12.00 [10.00, 14.00] |" in "\n".join(lines)
    assert "| constant_velocity | observable | - | 20.00 |" in "\n".join(lines)
    assert not any(line.startswith("| published") for line in lines)  # PTINet's figures are on ptinet70
    assert "Published on another split, so not shown: PTINet (split: ptinet70" in lines[0]


def test_a_row_whose_report_read_other_inputs_than_it_says_is_refused(tmp_path):
    _report(tmp_path / "a.json", inputs="annotated")
    with pytest.raises(tables.TableError, match="says observable inputs.*read annotated"):
        tables.render(_table(tables.Row("ours", "observable", ("a.json",))), tmp_path)


@pytest.mark.parametrize("other", [{"n": 99}, {"scheme": "ptinet70"}, {"protocol": "pie"}])
def test_reports_on_other_windows_splits_or_protocols_are_refused(tmp_path, other):
    _report(tmp_path / "a.json")
    _report(tmp_path / "b.json", **other)
    with pytest.raises(tables.TableError, match="b.json"):
        tables.render(_table(tables.Row("ours", "observable", ("a.json",)),
                             tables.Row("other", "observable", ("b.json",))), tmp_path)


def test_a_report_on_windows_of_our_own_cut_is_never_put_beside_the_published_figures(tmp_path):
    _report(tmp_path / "a.json")
    report = json.loads((tmp_path / "a.json").read_text(encoding="utf-8"))
    report["protocol"]["published"] = False
    (tmp_path / "a.json").write_text(json.dumps(report), encoding="utf-8")
    with pytest.raises(tables.TableError, match="not the published protocol's cut"):
        tables.render(_table(tables.Row("ours", "observable", ("a.json",))), tmp_path)


def test_a_row_without_reports_says_which(tmp_path):
    with pytest.raises(tables.TableError, match="no report for the row 'ours'"):
        tables.render(_table(tables.Row("ours", "observable", ("gone_s*.json",))), tmp_path)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation but - and _ dropped, spaces to -."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    return {_slug(m[1]) for m in re.finditer(r"^#+ (.*)$", text, flags=re.M)}


DOCS = ["README.md", "docs/pipeline.md", "docs/training.md", "docs/evaluation.md", "docs/serving.md",
        "docs/faults.md", "docs/benchmarks.md", "experiments/jaad/RESULTS.md", "bench/README.md"]


@pytest.mark.parametrize("doc", DOCS)
def test_every_relative_link_resolves_to_a_file_and_heading(doc):
    path = REPO / doc
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    bad = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        linked = (path.parent / file).resolve() if file else path
        if not linked.exists():
            bad.append(f"{target}: no such file")
        elif anchor and linked.suffix == ".md" and anchor not in _anchors(linked):
            bad.append(f"{target}: no heading with that anchor")
    assert bad == [], f"{doc}: " + "; ".join(bad)
