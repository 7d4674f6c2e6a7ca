"""model.serving.online.Predictor: the gap rule, bounded state, rejected updates, and equivalence with
`ptinet predict` on a real JAAD test clip replayed frame by frame."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from model.serving.export import export_checkpoint, load_exported
from model.serving.online import Predictor, UpdateError
from model.zoo import resolve


REPO = Path(__file__).resolve().parents[1]
ANNOTATED = resolve("ptinet-annotated")  # zoo models; this one reads behaviour, scene, attributes, ego; obs 16, 45 frames
OBSERVABLE_NAME = "pie-observable"  # boxes and ego; obs 15; the stream tests name it as a user does
OBSERVABLE = resolve(OBSERVABLE_NAME)
CLIP = "video_0071"  # JAAD default test split: frames 0-329, 7 segments; pedestrian 0_71_367's breaks at 14-111


@pytest.fixture(scope="module")
def clip_shards(jaad_test_clip):
    """Annotation-only shards of one real JAAD test clip, bystanders included (tests/conftest.py)."""
    clip, shards = jaad_test_clip
    assert clip == CLIP
    return shards


def replay(predictor: Predictor, shards: Path, until: int | None = None) -> dict:
    """Every frame of the clip (before ``until``) through ``predictor``: each segment's box, context and
    ego at that frame, keyed by pedestrian id. Returns {(ped_id, frame): TrackPrediction}."""
    from pipeline.shard_index import index_shards, read_tracks

    tracks = read_tracks(index_shards(shards))
    frames = sorted({int(f) for t in tracks for f in t.segment.frames if until is None or f < until})
    out = {}
    for frame in frames:
        boxes, context, ego = {}, {}, None
        for t in tracks:
            seg = t.segment
            i = frame - int(seg.frames[0])
            if not 0 <= i < len(seg.frames):
                continue
            boxes[seg.ped_id] = seg.boxes[i].tolist()
            ctx = {g: seg.groups[g][i].tolist() for g in predictor.groups}
            if predictor.attributes is not None:
                ctx["attributes"] = seg.attributes.tolist()
            if ctx:
                context[seg.ped_id] = ctx
            if predictor.ego is not None:
                e = seg.groups["ego"][i]
                assert ego is None or np.array_equal(e, ego, equal_nan=True)  # one vehicle, one ego a frame
                ego = e
        got = predictor.update(frame, boxes, ego=None if ego is None else ego.tolist(), context=context)
        out.update({(tid, frame): p for tid, p in got.items()})
    return out


def check_equivalence(clip_shards: Path, checkpoint: Path, tmp_path: Path, until: int | None,
                      exported: Path | None = None) -> None:
    """Replay the clip (frames before ``until``) and predict the windows it gave with `ptinet predict
    --windows`: the same windows, boxes within 1e-4 px (1e-3 px through an ``exported`` forward, which
    runs the ready tracks unpadded) and probabilities within 1e-6."""
    from click.testing import CliRunner

    from cli import main
    from pipeline.shard_index import index_shards, read_tracks

    torch.set_num_threads(1)
    predictor, tolerance = Predictor.from_checkpoint(checkpoint), 1e-4
    if exported is not None:
        predictor.run_exported(load_exported(exported)[0])
        tolerance = 1e-3
    online = replay(predictor, clip_shards, until)
    m = predictor.obs_len
    # every frame of every segment from its m-th on, and no other: the gap restarted 0_71_367
    expected = {(t.segment.ped_id, int(f)) for t in read_tracks(index_shards(clip_shards))
                for f in t.segment.frames[m - 1:] if until is None or f < until}
    assert set(online) == expected and ("0_71_367", 112 + m - 1) in expected
    rows = tmp_path / "windows.jsonl"
    keys = sorted(online)
    rows.write_text("".join(json.dumps({"clip": CLIP, "ped_id": p, "current_frame": f}) + "\n" for p, f in keys))
    res = CliRunner().invoke(main, ["predict", str(checkpoint), str(clip_shards), "--windows", str(rows),
                                    "--out", str(tmp_path / "p.h5")])
    assert res.exit_code == 0, res.output
    with h5py.File(tmp_path / "p.h5") as f:
        boxes, prob = f["boxes"][()], f["crossing_prob"][()]
        assert [c.decode() for c in f["ped_id"][()]] == [p for p, _ in keys]
    ours = np.stack([online[k].boxes for k in keys])
    assert ours.shape == boxes.shape == (len(keys), predictor.horizon, 4)
    assert np.abs(ours - boxes).max() <= tolerance
    assert np.abs(np.stack([online[k].crossing_prob for k in keys]) - prob).max() <= 1e-6
    assert np.abs(boxes[:, -1] - boxes[:, 0]).max() > 10  # the futures move: not a trivially equal output


@pytest.mark.parametrize("checkpoint", [ANNOTATED, OBSERVABLE], ids=["annotated", "observable"])
def test_replaying_a_clip_equals_ptinet_predict_on_the_same_windows(clip_shards, checkpoint, tmp_path):
    check_equivalence(clip_shards, checkpoint, tmp_path, until=150)  # the gap and the track's return


@pytest.fixture(scope="module")
def exported_annotated(tmp_path_factory) -> Path:
    """A torch.export program of ANNOTATED (about 15 s to write), shared by the tests below."""
    out = tmp_path_factory.mktemp("exported") / "annotated.pt2"
    export_checkpoint(ANNOTATED, out, fmt="export")
    return out


def test_an_exported_predictor_replaying_a_clip_equals_ptinet_predict(clip_shards, exported_annotated, tmp_path):
    check_equivalence(clip_shards, ANNOTATED, tmp_path, until=150, exported=exported_annotated)


@pytest.mark.slow  # AOTInductor compiles C++ for about 90 s
def test_an_aoti_predictor_replaying_a_clip_equals_ptinet_predict(clip_shards, tmp_path):
    export_checkpoint(ANNOTATED, tmp_path / "annotated.pt2", fmt="aoti")
    check_equivalence(clip_shards, ANNOTATED, tmp_path, until=150, exported=tmp_path / "annotated.pt2")


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint", [ANNOTATED, OBSERVABLE], ids=["annotated", "observable"])
def test_replaying_the_whole_clip_equals_ptinet_predict(clip_shards, checkpoint, tmp_path):
    check_equivalence(clip_shards, checkpoint, tmp_path, until=None)


def test_the_gap_rule_bounded_state_and_reused_ids():
    torch.manual_seed(0)
    p = Predictor.from_checkpoint(OBSERVABLE, max_gap=2)
    m, ego = p.obs_len, [0]

    def box(f, x0=100.0):
        return [x0 + 3 * f, 400.0, x0 + 3 * f + 50, 520.0]

    for f in range(m - 1):
        assert p.update(f, {"a": box(f), "b": box(f, 900)}, ego=ego) == {}
    # frame m - 1 skipped for "a" (1 missed frame <= max_gap): filled in, so "a" is ready at frame m
    assert set(p.update(m - 1, {"b": box(m - 1, 900)}, ego=ego)) == {"b"}
    assert set(p.update(m, {"a": box(m), "b": box(m, 900)}, ego=ego)) == {"a", "b"}
    np.testing.assert_allclose(p.tracks["a"].boxes[-2], box(m - 1), atol=1e-3)  # interpolated
    # "b" unseen from frame m + 1: after more than max_gap missed frames it is dropped
    for f in range(m + 1, m + 4):
        p.update(f, {"a": box(f)}, ego=ego)
    assert set(p.tracks) == {"a", "b"}  # 2 missed frames: it could still go on
    p.update(m + 4, {"a": box(m + 4)}, ego=ego)
    assert set(p.tracks) == {"a"}
    # the id comes back: a new track, whose history restarts
    assert set(p.update(m + 5, {"a": box(m + 5), "b": box(m + 5, 900)}, ego=ego)) == {"a"}
    assert p.tracks["b"].length == 1
    # a gap of max_gap + 1 frames for everyone restarts every track seen again, and drops the others
    assert p.update(m + 9, {"a": box(m + 9)}, ego=ego) == {} and p.tracks["a"].length == 1
    assert set(p.tracks) == {"a"}


BAD = [
    (lambda u: u["tracks"].update(a=[1.0, math.nan, 3.0, 4.0]), "track 'a': box: expected finite numbers"),
    (lambda u: u["tracks"].update(a=[1.0, 2.0, 3.0]), "track 'a': box: expected .* \\(4 values\\)"),
    (lambda u: u["tracks"].update(a=[50.0, 2.0, 40.0, 9.0]), "track 'a': box: expected x2 > x1"),
    (lambda u: u.update(frame=3), "frame 3: frame numbers must increase; the last update was frame 4"),
    (lambda u: u.update(frame=4), "frame numbers must increase"),
    (lambda u: u["context"]["a"].update(behaviour=[0, 0, 0, 9, 0]), "track 'a': behaviour\\[3\\]: unknown code 9"),
    (lambda u: u["context"]["a"].pop("scene"), "track 'a': scene: missing"),
    (lambda u: u["context"]["a"].update(scene=[0, 0]), "track 'a': scene: expected 5 values"),
    (lambda u: u.update(ego=[7]), "ego\\[0\\]: unknown code 7"),
    (lambda u: u.update(ego=None), "ego: the model reads the ego group"),
    (lambda u: u["context"].update(z={}), "track 'z': context given for a track with no box"),
    (lambda u: u["context"]["b"].pop("attributes"), "track 'b': attributes: missing for a new track"),
]


@pytest.mark.parametrize("engine", ["eager", "exported"])
@pytest.mark.parametrize("spoil, message", BAD, ids=[m.split(":")[-1].strip()[:30] for _, m in BAD])
def test_a_rejected_update_names_track_and_field_and_changes_nothing(spoil, message, engine, request):
    p = Predictor.from_checkpoint(ANNOTATED)
    if engine == "exported":  # the checks come before the forward: an exported one rejects the same updates
        p.run_exported(load_exported(request.getfixturevalue("exported_annotated"))[0])
    ctx = {"behaviour": [0, 1, 0, 2, 1], "scene": [0, 0, 1, 2, 0], "attributes": [0] * 12}
    for f in range(5):
        p.update(f, {"a": [10.0 + f, 20.0, 60.0 + f, 140.0]}, ego=[1], context={"a": ctx})
    before = copy.deepcopy((p.frame, p.tracks))
    upd = {"frame": 5, "tracks": {"a": [15.0, 20.0, 65.0, 140.0], "b": [500.0, 20.0, 560.0, 140.0]}, "ego": [1],
           "context": {"a": dict(ctx), "b": dict(ctx)}}
    spoil(upd)
    with pytest.raises(UpdateError, match=message):
        p.update(upd["frame"], upd["tracks"], ego=upd["ego"], context=upd["context"])
    after = (p.frame, p.tracks)
    assert after[0] == before[0] and set(after[1]) == set(before[1]) == {"a"}
    for tid, t in after[1].items():
        np.testing.assert_array_equal(t.boxes, before[1][tid].boxes)
        assert t.length == before[1][tid].length and t.last_frame == before[1][tid].last_frame


def test_ptinet_stream_answers_every_line_and_a_bad_track_changes_nothing_but_itself():
    from click.testing import CliRunner

    from cli import main

    m = 15  # the observable checkpoint observes 15 frames

    def walk(f, x0):
        return [x0 + 3 * f, 400.0, x0 + 50 + 3 * f, 520.0]

    def line(f, **extra):
        return json.dumps({"frame": f, "tracks": {"7": walk(f, 100), "8": walk(f, 900)}, "ego": [1], **extra})

    lines = [line(f) for f in range(m - 1)]
    lines += [json.dumps({"frame": m - 1, "tracks": {"7": walk(m - 1, 100), "8": [200.0, 400.0, 150.0, 520.0]},
                          "ego": [1]}), "", "[1, 2]", line(m, speed=3), line(m + 1)]
    res = CliRunner().invoke(main, ["stream", OBSERVABLE_NAME], input="\n".join(lines) + "\n")
    assert res.exit_code == 1, res.output  # some lines had errors
    out = [json.loads(x) for x in res.stdout.splitlines()]
    assert len(out) == len(lines) - 1  # the blank line gets no answer
    assert all(o["predictions"] == {} for o in out[: m - 1])
    # the bad box is rejected alone: the line answers track 7 and names its input line and track 8
    bad = out[m - 1]
    assert bad["frame"] == m - 1 and bad["line"] == m and set(bad["predictions"]) == {"7"}
    assert "track '8': box: expected x2 > x1" in bad["errors"]["8"]
    ready = bad["predictions"]["7"]
    assert np.asarray(ready["boxes"]).shape == (45, 4) and len(ready["crossing_prob"]) == 45
    assert out[m]["error"].startswith(f"input line {m + 2}: expected a JSON object")  # the blank line counts
    # an unknown field is ignored with a warning: the line is answered (track 8 restarted at frame m)
    assert set(out[m + 1]["predictions"]) == {"7"}
    assert "unknown field 'speed' ignored" in out[m + 1]["warnings"]["/speed"]
    assert "error" not in out[m + 1]
    assert set(out[m + 2]["predictions"]) == {"7"}
    assert "stream: 2 of 18 lines had errors (1 whole-line, 1 with rejected tracks)" in res.stderr


def test_an_encoded_answer_reads_back_as_the_standard_librarys_numbers():
    from model.serving.online import encode

    rng = np.random.default_rng(0)
    boxes, prob = rng.uniform(0, 1920, (45, 4)).round(3), rng.uniform(0, 1, 45).round(6)
    prob[:3] = [1e-6, 0.0, 1.0]  # exponents and the ends
    out = {"frame": 12, "predictions": {"7": {"boxes": boxes, "crossing_prob": prob}}, "warnings": {"7": "moved"}}
    lists = {**out, "predictions": {"7": {"boxes": boxes.tolist(), "crossing_prob": prob.tolist()}}}
    assert json.loads(encode(out)) == json.loads(json.dumps(lists))
    huge = {"line": 3, "frame": 2 ** 70, "error": "input line 3: frame: ..."}  # beyond orjson's 64 bits
    assert json.loads(encode(huge)) == huge


def test_a_frame_number_beyond_64_bits_is_echoed_whole():
    from click.testing import CliRunner

    from cli import main

    res = CliRunner().invoke(main, ["stream", OBSERVABLE_NAME], input=f'{{"frame": {2 ** 70}, "tracks": {{}}, "ego": [0]}}\n')
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout) == {"frame": 2 ** 70, "predictions": {}}


def test_one_bad_track_among_good_ones_is_rejected_alone():
    p = Predictor.from_checkpoint(OBSERVABLE)
    m = p.obs_len

    def box(f, x0):
        return [x0 + 3 * f, 400.0, x0 + 3 * f + 50, 520.0]

    for f in range(m - 1):
        p.update(f, {"a": box(f, 100), "b": box(f, 900), "c": box(f, 1400)}, ego=[1])
    before = copy.deepcopy(p.tracks["b"].__dict__)
    got = p.step(m - 1, {"a": box(m - 1, 100), "b": [5000.0, 400.0, 5050.0, 520.0], "c": box(m - 1, 1400)}, ego=[1])
    assert set(got.predictions) == {"a", "c"} and set(got.rejected) == {"b"}
    assert "outside the 1920x1080 image" in got.rejected["b"] and "track 'b'" in got.rejected["b"]
    after = p.tracks["b"].__dict__
    np.testing.assert_array_equal(after["boxes"], before["boxes"])
    assert (after["length"], after["last_frame"]) == (before["length"], before["last_frame"])
    with pytest.raises(UpdateError, match="track 'b'.*outside"):  # update() is strict: nothing changes
        p.update(m, {"a": box(m, 100), "b": [5000.0, 400.0, 5050.0, 520.0]}, ego=[1])
    assert p.frame == m - 1


@pytest.mark.parametrize("bad, message", [
    (["680", 400, 730, 520], "'680' is a str, not a number"),
    ([True, 400, 730, 520], "True is a bool, not a number"),
    ("680,400,730,520", "expected \\[x1, y1, x2, y2\\] numbers"),
])
def test_strings_and_booleans_are_not_numbers(bad, message):
    p = Predictor.from_checkpoint(OBSERVABLE)
    with pytest.raises(UpdateError, match=message):
        p.update(0, {"a": bad}, ego=[1])
    with pytest.raises(UpdateError, match="ego.*'1' is a str"):
        p.update(0, {"a": [680, 400, 730, 520]}, ego=["1"])


def test_a_jump_is_answered_with_a_warning():
    p = Predictor.from_checkpoint(OBSERVABLE)
    p.step(0, {"a": [100.0, 400.0, 150.0, 520.0]}, ego=[1])
    calm = p.step(1, {"a": [103.0, 400.0, 153.0, 520.0]}, ego=[1])
    assert calm.warnings == {}
    jump = p.step(2, {"a": [803.0, 400.0, 853.0, 520.0]}, ego=[1])
    assert "moved 700 px a frame" in jump.warnings["a"] and jump.rejected == {}
    assert p.tracks["a"].length == 3  # accepted


def test_a_checkpoint_reading_frames_is_refused_when_loaded():
    from model.network.config import ModelConfig, TrainConfig
    from model.network.ptinet import build_ptinet

    cfg = ModelConfig(hidden=8, latent=4, decoder_hidden=8, use_crop=True)
    with pytest.raises(ValueError, match="reads crop, which an update does not carry"):
        Predictor(model=build_ptinet(cfg), config=TrainConfig(shards="s", out="o"), horizon=45, image_size=(1920, 1080))


def test_the_stream_exit_status_and_messages():
    from click.testing import CliRunner

    from cli import main

    empty = CliRunner().invoke(main, ["stream", OBSERVABLE_NAME], input="")
    assert empty.exit_code == 1 and "no input" in empty.stderr
    broken = CliRunner().invoke(main, ["stream", OBSERVABLE_NAME], input='{"frame": 1,\n{"frame": 2, "ego": [0]}\n')
    assert broken.exit_code == 1
    first, second = (json.loads(x) for x in broken.stdout.splitlines())
    assert first["line"] == 1 and first["error"].startswith("input line 1: not valid JSON")
    assert second == {"frame": 2, "predictions": {}}
    assert "stream: 1 of 2 lines had errors (1 whole-line, 0 with rejected tracks)" in broken.stderr
    good = CliRunner().invoke(main, ["stream", OBSERVABLE_NAME], input='{"frame": 1, "tracks": {}, "ego": [0]}\n')
    assert good.exit_code == 0 and good.stderr == ""


def test_ctrl_c_ends_the_stream_with_130_and_one_line():
    import os
    import signal
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "import cli; cli.main()", "stream", OBSERVABLE_NAME], cwd=REPO,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        p.stdin.write('{"frame": 1, "tracks": {}, "ego": [0]}\n')
        p.stdin.flush()
        assert json.loads(p.stdout.readline()) == {"frame": 1, "predictions": {}}  # running and waiting for input
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "Aborted!" not in err
    assert err.strip().splitlines()[-1].startswith("interrupted: the stream stopped")


def _walk(f, k):
    return [100.0 + 300 * k + 3 * f, 400.0, 150.0 + 300 * k + 3 * f, 520.0]


def _frame(f, tracks=3, **extra):
    return json.dumps({"frame": f, "tracks": {str(k): _walk(f, k) for k in range(tracks)}, "ego": [1], **extra})


# Lines refused whole at frame f (the frames before it were answered), one per class of bad input.
def _refused_lines(f):
    good = _frame(f).encode()
    return {
        "utf8": good.replace(b'"ego"', b'"eg\xff"'),
        "nul": good.replace(b", ", b",\x00 ", 1),
        "deep": b"[" * 100_000,
        "huge": good.replace(b"[1]", b"[1e400]"),
        "nan": good.replace(b"[1]", b"[NaN]"),
        "duplicate": good.replace(b'{"frame": ', b'{"frame": 3, "frame": ', 1),
        "types": _frame(f).replace('"ego": [1]', '"ego": "1"').encode(),
        "stale": _frame(f - 1).encode(),
        "truncated": good[:-2],
        "10MB": good[:-1] + b', "pad": "' + b"a" * (10 << 20) + b'"}',
        "tracks": _frame(f, tracks=1001).encode(),
    }


@pytest.fixture(scope="module")
def observable():
    torch.set_num_threads(1)
    return Predictor.from_checkpoint(OBSERVABLE)


@pytest.mark.parametrize("kind", list(_refused_lines(0)))
def test_each_class_of_bad_line_is_refused_whole_and_changes_nothing(observable, kind):
    from model.serving.online import answer

    p = copy.deepcopy(observable)
    for f in range(3):
        p.update(f, {str(k): _walk(f, k) for k in range(3)}, ego=[1])
    before = copy.deepcopy((p.frame, {t: (tr.boxes, tr.length, tr.last_frame) for t, tr in p.tracks.items()}))
    raw = _refused_lines(3)[kind]
    if kind == "10MB":  # the reader refuses it before answer sees it
        from model.serving.online import serve

        out = []
        summary = serve(p, [raw], out.append)
        assert summary.failed == 1 and f"line of {len(raw)} bytes, over the limit of 1048576 bytes" in out[0]
    else:
        got, outcome = answer(p, 4, raw)
        assert outcome == "failed" and got["error"].startswith("input line 4: ") and got["line"] == 4, got
    after = (p.frame, {t: (tr.boxes, tr.length, tr.last_frame) for t, tr in p.tracks.items()})
    assert after[0] == before[0] == 2 and after[1].keys() == before[1].keys()
    for t, (b, n, last) in after[1].items():
        np.testing.assert_array_equal(b, before[1][t][0])
        assert (n, last) == before[1][t][1:]


def test_a_feed_with_bad_lines_answers_its_good_lines_as_the_feed_without_them():
    """The rule after every bad line: the good tracks of a line with bad ones are answered, and every
    good line is answered as it is in the same feed without the bad lines and tracks."""
    from click.testing import CliRunner

    from cli import main

    m = 15
    frames = range(m + 6)
    clean = [_frame(f).encode() for f in frames]
    spoiled, good_at = [], []
    for f, line in zip(frames, clean):
        if f % 3 == 0:  # bad lines before it: one of each class in turn
            bad = list(_refused_lines(f).values())
            spoiled += [bad[f % len(bad)], bad[(f + 1) % len(bad)]]
        if f % 4 == 1:  # bad tracks and unknown fields beside the good tracks
            msg = json.loads(line)
            msg["tracks"].update(x=[1.0, 2.0, 3.0], y="680,400,730,520")
            msg.update(timestamp=1735.5, scores={"0": 0.9}, context={"0": {"speed": 1}})
            line = json.dumps(msg).encode()
        good_at.append(len(spoiled))
        spoiled.append(line)
    run = [CliRunner().invoke(main, ["stream", str(OBSERVABLE)], input=b"\n".join(feed) + b"\n")
           for feed in (clean, spoiled)]
    assert run[0].exit_code == 0 and run[1].exit_code == 1, run[1].output
    assert "Traceback" not in run[1].output
    plain, mixed = ([json.loads(x) for x in r.stdout.splitlines()] for r in run)
    assert len(plain) == len(clean) and len(mixed) == len(spoiled)  # one answer per line
    assert all(mixed[i]["predictions"] == plain[j]["predictions"] for j, i in enumerate(good_at))
    assert sum(len(p["predictions"]) for p in plain) == 3 * (len(frames) - m + 1)  # the good lines predict
    for j, i in enumerate(good_at):
        if j % 4 == 1:
            assert set(mixed[i]["errors"]) == {"x", "y"} and {"/timestamp", "/scores", "0"} <= set(mixed[i]["warnings"])
    assert all("error" in mixed[i] for i in set(range(len(spoiled))) - set(good_at))


def test_the_stream_limits_on_the_command_line():
    from click.testing import CliRunner

    from cli import main

    lines = [_frame(0), "x" * 300, _frame(1, tracks=3), _frame(2, tracks=2), "[" * 90 + "]" * 90, _frame(3, tracks=2)]
    res = CliRunner().invoke(main, ["stream", str(OBSERVABLE), "--max-line-bytes", "200", "--max-tracks", "2"],
                             input="\n".join(lines) + "\n")
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    out = [json.loads(x) for x in res.stdout.splitlines()]
    assert len(out) == 6
    assert out[0]["error"] == ("input line 1: frame 0: tracks: 3 entries, more than the limit of 2 tracks a frame "
                               "(ptinet stream --max-tracks)")
    assert out[1]["error"] == ("input line 2: line of 300 bytes, over the limit of 200 bytes "
                               "(ptinet stream --max-line-bytes); not read")
    assert out[2]["frame"] == 1 and "error" in out[2] and out[3] == {"frame": 2, "predictions": {}}
    assert out[4]["error"] == "input line 5: nested deeper than 64 levels"
    assert out[5] == {"frame": 3, "predictions": {}}
    assert "stream: 4 of 6 lines had errors (4 whole-line, 0 with rejected tracks)" in res.stderr
    helptext = " ".join(CliRunner().invoke(main, ["stream", "--help"]).output.split())
    assert "--max-line-bytes INTEGER RANGE Refuse a longer input line" in helptext and "default: 1048576" in helptext
    assert "--max-tracks INTEGER RANGE Refuse a frame of more tracks" in helptext and "default: 1000" in helptext


def test_unknown_fields_are_answered_with_a_warning_naming_them(observable):
    from model.serving.online import answer

    p = copy.deepcopy(observable)
    line = json.dumps({"frame": 0, "tracks": {"7": _walk(0, 0)}, "ego": [1], "timestamp": 17.5, "a/b": 1,
                       "context": {"7": {"speed": 1.2}}})
    got, kind = answer(p, 1, line)
    assert kind == "ok" and "error" not in got and p.tracks["7"].length == 1
    assert got["warnings"] == {
        "/timestamp": "frame 0: unknown field 'timestamp' ignored (a line has frame, tracks, ego, context)",
        "/a~1b": "frame 0: unknown field 'a/b' ignored (a line has frame, tracks, ego, context)",
        "7": "frame 0: track '7': context: 'speed' ignored: not a group this model reads (it reads [])"}
    many = json.loads(line) | {f"f{i}": i for i in range(25)} | {"frame": 1}
    got, kind = answer(p, 2, json.dumps(many))
    assert kind == "ok" and len(got["warnings"]) == 10 + 1  # ten fields by name, then a count; and track 7's
    assert got["warnings"]["/f7"].endswith("; and 17 more unknown fields ignored")


def test_invalid_utf8_on_the_real_stdin_is_an_answered_line():
    import subprocess
    import sys

    feed = b'{"frame": 1, "tracks": {}, "ego": [0]}\n{"frame": "\xff"}\n\x00\n{"frame": 2, "tracks": {}, "ego": [0]}\n'
    res = subprocess.run([sys.executable, "-c", "import cli; cli.main()", "stream", str(OBSERVABLE), "--threads", "1"],
                         cwd=REPO, input=feed, capture_output=True, timeout=120)
    assert res.returncode == 1 and b"Traceback" not in res.stderr, res.stderr
    out = [json.loads(x) for x in res.stdout.splitlines()]
    assert [o.get("error", "")[:40] for o in out] == [
        "", "input line 2: not UTF-8 text (invalid st", "input line 3: not valid JSON: unexpected", ""]


def test_a_trajectory_reading_the_crossing_probability_predicts_online_as_eager_and_exported(tmp_path):
    """trajectory_reads_crossing on: the online predictor's boxes and probabilities are the eager model's on
    the same observed frames (1e-4 px), an exported predictor's within 1e-3 px, and the crossing
    probability moves the boxes (another crossing head, other boxes)."""
    from inputkit import box, crossing_reading_checkpoint

    from model.network.checkpoint import load_checkpoint, model_from_checkpoint

    torch.set_num_threads(1)
    path = crossing_reading_checkpoint(tmp_path / "m.pt")
    export_checkpoint(path, tmp_path / "m.pt2", fmt="export")
    model, _ = model_from_checkpoint(load_checkpoint(path))
    eager, exported = Predictor.from_checkpoint(path, device="cpu"), Predictor.from_checkpoint(path, device="cpu")
    exported.run_exported(load_exported(tmp_path / "m.pt2")[0])
    m, seen = eager.obs_len, {}
    for f in range(m + 2):
        tracks = {k: box(f, k) for k in range(2)}
        seen = {k: [*seen.get(k, []), b] for k, b in tracks.items()}
        want, got = eager.update(f, tracks, ego=[1]), exported.update(f, tracks, ego=[1])
        assert set(want) == set(got) == (set(tracks) if f >= m - 1 else set())
        for k in want:
            batch = {"obs_boxes": torch.tensor([seen[k][-m:]], dtype=torch.float64),
                     "image_size": torch.from_numpy(np.asarray(eager.image_size, np.float64)[None]),
                     "ego": torch.ones(1, m, 1, dtype=torch.float64)}
            with torch.no_grad():
                out = model(batch, horizon=eager.horizon, sample=False)
            assert np.abs(want[k].boxes - out["boxes"][0].numpy()).max() <= 1e-4
            assert np.abs(want[k].crossing_prob - torch.sigmoid(out["cross_logit"][0]).numpy()).max() <= 1e-6
            assert np.abs(want[k].boxes - got[k].boxes).max() <= 1e-3
            assert np.abs(want[k].crossing_prob - got[k].crossing_prob).max() <= 1e-6
    with torch.no_grad():
        model.crossing_head.decoder.head.bias.add_(3.0)
        moved = model(batch, horizon=eager.horizon, sample=False)["boxes"][0].numpy()
    assert np.abs(moved - out["boxes"][0].numpy()).max() > 1  # pixels: the path follows the probability
