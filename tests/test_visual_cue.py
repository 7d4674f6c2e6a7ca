"""The proof that the visual path learns (slow, ~15-25 min): on the signal sample, where only the frames show
who will start to cross, the lean visual model beats the annotation-only model trained by the same command,
and its predicted path moves where the first step is in the future."""
import pytest
from scriptkit import load_script


def _bench():
    return load_script("bench/bench_visual_cue.py")


@pytest.mark.slow
def test_the_visual_model_beats_the_annotation_only_model_at_two_seeds(tmp_path):
    bench = _bench()
    shards = bench.build_shards(tmp_path, clips=12, frames=150, flow="none")
    rows = bench.compare(shards, tmp_path, seeds=(0, 1), epochs=12, threads=1)
    print(bench.table(rows))  # the bench row: `pytest -m slow -s tests/test_visual_cue.py` shows it
    assert [(r["visual"], r["crop"], r["flow_stats"]) for r in rows] == [((), False, False), (("crop",), True, False)] * 2
    assert len({r["windows"] for r in rows}) == 1  # every model scored on the same test windows
    assert bench.met(bench.gains(rows)), (bench.gains(rows), rows)  # ADE or crossing F1, >= 20 %, each seed
    # the path follows the crossing the crop foretells: onset ADE <= half constant velocity's, each seed
    assert bench.onset_met(rows, ("crop",))["onset"], rows
