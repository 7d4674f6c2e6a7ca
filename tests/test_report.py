"""Reports: strict JSON with provenance, Markdown tables, published figures kept per protocol."""
import json
import math

import numpy as np
import pytest

from model.evaluation.evaluate import EvaluateConfig, run_evaluate
from model.evaluation.report import PUBLISHED, comparison_table, markdown, results_table, write_json, write_markdown
from pipeline import schema
from pipeline.record import PER_FRAME_GROUPS, TrackSegment


def write_track(root, *, clip, ped, t, split, crossing_from, source=""):
    x = (100 + 2.0 * np.arange(t)).astype(np.float32)
    crossing = (np.arange(t) >= crossing_from).astype(np.int8)
    seg = TrackSegment(
        dataset="jaad", clip=clip, ped_id=ped, segment=0, label="pedestrian", behavioural=True, fps=30.0,
        image_size=(1920, 1080), frames=np.arange(t, dtype=np.int32),
        boxes=np.stack([x, x * 0 + 300, x + 40, x * 0 + 400], 1), occlusion=np.zeros(t, np.int8),
        crossing=crossing, groups={g: np.zeros((t, 1), np.float32) for g in PER_FRAME_GROUPS},
        attributes=np.zeros(1, np.float32), intention=math.nan, splits={"default": split},
    )
    schema.write_shard(root / schema.shard_relpath("jaad", clip, ped, 0), seg, columns={}, manifest_version=1,
                       source=source)


@pytest.fixture
def result(tmp_path):
    for i, split in enumerate(("train", "test")):
        write_track(tmp_path / "shards", clip=f"video_{i + 1:04d}", ped="1b", t=96, split=split, crossing_from=80)
        write_track(tmp_path / "shards", clip=f"video_{i + 1:04d}", ped="2b", t=96, split=split, crossing_from=96)
    return run_evaluate(EvaluateConfig(shards=tmp_path / "shards", baselines=("stationary", "majority_class")))


def test_json_is_strict_and_carries_provenance(result, tmp_path):
    path = tmp_path / "out" / "eval.json"
    write_json(result, path)
    text = path.read_text()
    assert "NaN" not in text
    d = json.loads(text)
    assert d["protocol"]["name"] == "ptinet" and d["protocol"]["obs_len"] == 16
    assert d["data"]["split"] == "test" and d["data"]["n_shards"] == 4
    assert [w["n_windows"]["test"] for w in d["window_sets"]] == [10, 8, 6]
    assert all(len(w["index_hash"]["test"]) == 16 for w in d["window_sets"])
    assert d["checkpoint"] is None
    # stationary has no intention; majority on a mostly non-crossing train split predicts 0: recall 0
    rows = {(r["method"], r["window_set"]): r for r in d["results"]}
    assert rows[("stationary", "0.5s")]["intention"] is None
    assert rows[("stationary", "0.5s")]["inputs"] == "observable"
    assert rows[("majority_class", "1.5s")]["inputs"] == "observable"
    assert rows[("majority_class", "1.5s")]["intention"]["per_step"]["recall"] == 0.0
    assert not list(tmp_path.glob("out/.*"))  # no temporary left behind


def test_markdown_tables(result, tmp_path):
    table = results_table(result)
    header = table.splitlines()[2]
    assert header.startswith("| method | inputs | decoding | window set | N | ADE | FDE | threshold | f1 (step)")
    assert sum(line.startswith("| stationary |") for line in table.splitlines()) == 3
    comparison = comparison_table(result)
    assert "| published: PTINet | annotated + frames + flow | ptinet |" in comparison and "11.25" in comparison
    assert "published: SGNet" not in comparison  # a `pie`-protocol figure is never placed beside `ptinet` numbers
    assert "| ours: stationary | observable | ptinet | deterministic | test of `default` |" in comparison
    write_markdown(result, tmp_path / "eval.md")
    text = (tmp_path / "eval.md").read_text()
    assert text == markdown(result) and "no clip is in two splits" in text


def test_published_figures_name_their_protocol():
    for dataset, rows in PUBLISHED.items():
        for method, row in rows.items():
            assert row["protocol"] in ("ptinet", "pie", "pcpa"), (dataset, method)
            assert row["inputs"], (dataset, method)
            assert row["decoding"] == ("best_of_20" if method == "BiTraP-NP" else "deterministic"), (dataset, method)
    assert PUBLISHED["pie"]["BiTraP-NP"]["metrics"] == {"MSE@15": 23, "MSE@30": 48, "MSE@45": 102, "CF_MSE": 261}


def test_tables_carry_a_legend_of_units_and_definitions(result):
    table = results_table(result)
    legend = table.split("\n\n")[-1]
    assert "ADE: mean Euclidean distance" in legend and "(px)" in legend and "FDE:" in legend
    assert "(step) pooled over every future step" in legend and "(window) one target per window" in legend
    assert "Units: ADE and FDE in px" in comparison_table(result)


def test_a_report_on_synthetic_shards_says_so_and_carries_no_published_rows(tmp_path):
    from pipeline.sample import SOURCE

    for i, split in enumerate(("train", "test")):
        write_track(tmp_path / "shards", clip=f"video_{i + 1:04d}", ped="1b", t=96, split=split, crossing_from=80,
                    source=SOURCE)
    res = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", baselines=("stationary",), progress=False))
    assert res.data["source"] == [SOURCE]
    text = markdown(res)
    head = text.splitlines()[:4]
    assert head[0] == "# Evaluation (synthetic sample)" and "**Synthetic data, not JAAD.**" in head[2]
    assert "published:" not in text and "Beside the published figures" not in text


def test_a_report_on_the_datasets_own_shards_is_not_marked_synthetic(result):
    assert result.data["source"] == []
    text = markdown(result)
    assert "ynthetic" not in text and "## Beside the published figures" in text


def test_an_unpublished_protocol_gets_no_published_figures_beside_it(tmp_path):
    for i, split in enumerate(("train", "test")):
        write_track(tmp_path / "shards", clip=f"video_{i + 1:04d}", ped="1b", t=96, split=split, crossing_from=80)
    for name, published in (("pie", True), ("pie_segments", False)):
        r = run_evaluate(EvaluateConfig(shards=tmp_path / "shards", protocol=name, baselines=("stationary",),
                                        progress=False))
        table = comparison_table(r)
        assert r.protocol["published"] is published and r.protocol["family"] == "pie"
        assert ("published: SGNet-ED" in table) is published
        assert ("not a published protocol" in results_table(r)) is not published
        assert any("not a published protocol" in n for n in r.notes) is not published
