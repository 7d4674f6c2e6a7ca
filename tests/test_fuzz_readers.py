"""Generated user input for every reader (tests/inputkit.py): nothing escapes but the documented error,
and the stream answers every good line as it would without the bad ones. ``bench/fuzz_readers.py``
runs the same cases at 10000 inputs per reader, and the stream's child-process checks."""
import json
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from inputkit import (LIMIT_BYTES, LIMIT_TRACKS, OBSERVABLE, FileCheck, StreamCheck, dumps, frame_line,
                      run_stream_process, stream_example, tiny_checkpoint)

# PTINET_FUZZ_EXAMPLES=5000 for a longer campaign; the default keeps the file under ~10 s.
FUZZ = settings(max_examples=int(os.environ.get("PTINET_FUZZ_EXAMPLES", "60")), deadline=None,
                suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("tiny") / "tiny.pt")


@pytest.fixture(scope="module")
def stream_check(tiny):
    import torch

    from model.serving.online import Predictor

    torch.set_num_threads(1)
    return StreamCheck(Predictor.from_checkpoint(tiny, device="cpu"), Predictor.from_checkpoint(tiny, device="cpu"))


@FUZZ
@given(st.data())
def test_fuzz_stream(stream_check, data):
    stream_example(data, stream_check)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return {name: FileCheck(name, tmp_path_factory.mktemp(name)) for name in ("windows", "config_toml", "config_json",
                                                                              "card")}


@FUZZ
@given(st.data())
def test_fuzz_windows_rows(files, data):
    files["windows"].run(data)


@FUZZ
@given(st.data())
def test_fuzz_toml_configs(files, data):
    files["config_toml"].run(data)


@FUZZ
@given(st.data())
def test_fuzz_json_configs(files, data):
    files["config_json"].run(data)


@FUZZ
@given(st.data())
def test_fuzz_cards(files, data):
    files["card"].run(data)


def test_a_broken_rule_is_caught(tiny):
    """The shadow sees what the stream accepted; a stream whose state moved otherwise breaks the rule."""
    from model.serving.online import Predictor

    check = StreamCheck(Predictor.from_checkpoint(tiny, device="cpu"), Predictor.from_checkpoint(tiny, device="cpu"))
    for f in range(15):
        assert check.feed(dumps(frame_line(f))) == "ok"
    check.main.update(15, {"0": [100.0, 400.0, 150.0, 520.0]}, ego=[1])  # state the shadow never saw
    with pytest.raises(AssertionError, match="the answer differs from the one without the bad input"):
        check.feed(dumps(frame_line(16)))


@pytest.mark.slow
def test_the_stream_child_survives_a_mixed_feed_and_a_256_mb_line_in_bounded_memory(tiny):
    good = [dumps(frame_line(f)) for f in range(40)]
    mixed = []
    for f, line in enumerate(good):
        mixed += [line, b"[" * 100_000, line.replace(b"[1]", b"[NaN]"), b"\xff" + line, b"x" * (LIMIT_BYTES + 1)]
    rc, out, err, rss = run_stream_process(tiny, mixed, flood_bytes=256 << 20, max_line_bytes=LIMIT_BYTES,
                                           max_tracks=LIMIT_TRACKS)
    rc_valid, out_valid, _, rss_valid = run_stream_process(tiny, good, max_line_bytes=LIMIT_BYTES,
                                                           max_tracks=LIMIT_TRACKS)
    assert rc == 1 and rc_valid == 0 and "Traceback" not in err, err
    assert len(out) == len(mixed) + 1 and len(out_valid) == len(good)
    answers = [json.loads(x) for x in out]
    del answers[len(mixed) // 2]  # the 256 MB line's
    assert [a["predictions"] for a in answers[::5]] == [json.loads(x)["predictions"] for x in out_valid]
    assert rss < 2 * rss_valid, (rss, rss_valid)
