"""Mutated real-format input: every parser either parses it or raises AnnotationError naming the file.

Mutations of the fixture clips (JAAD's five XML kinds, PIE's three, TITAN's CSV
and split files; see tests/fuzzkit.py): truncation, wrong-typed or huge
values, dropped attributes and elements, negative and inverted boxes,
duplicated lines (duplicate frames), deleted lines and non-UTF-8 bytes. A
parse that succeeds must give sane segments. ``bench/fuzz_campaign.py`` runs
the same cases at 10000 examples per parser.
"""
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import data_manifest
from fuzzkit import CASES, OUTCOME_PARSED, Escape, check_outcome
from pipeline import jaad

# PTINET_FUZZ_EXAMPLES=5000 for a longer campaign; the default keeps the file under ~10 s.
FUZZ = settings(max_examples=int(os.environ.get("PTINET_FUZZ_EXAMPLES", "60")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Each parser's fixture clip, written once; every example restores its files before mutating them."""
    return {name: make(tmp_path_factory.mktemp(name)) for name, make in CASES.items()}


@FUZZ
@given(st.data())
def test_fuzz_jaad(cases, data):
    cases["jaad"].run(data)


@FUZZ
@given(st.data())
def test_fuzz_pie(cases, data):
    cases["pie"].run(data)


@FUZZ
@given(st.data())
def test_fuzz_titan(cases, data):
    cases["titan"].run(data)


@settings(max_examples=4, deadline=None)
@given(st.data())
def test_pristine_fixture_clips_parse(cases, data):
    for case in cases.values():
        case.restore()
        assert check_outcome(lambda: case.parse(data), case.files).kind == OUTCOME_PARSED, case.name


def test_an_error_naming_another_file_is_an_escape(cases):
    def parse():
        return jaad.parse_clip(cases["jaad"].files[0].parents[1] / "elsewhere", "video_0001", data_manifest.load("jaad"))

    with pytest.raises(Escape, match="not one of the clip's files"):
        check_outcome(parse, cases["jaad"].files)


def test_a_result_that_is_not_a_segment_is_an_escape():
    with pytest.raises(Escape, match="not a TrackSegment"):
        check_outcome(lambda: [object()], [])
