"""Predictions of a tiny trained checkpoint, keyed by clip, pedestrian and frame, in .h5 and .jsonl."""
import json
import re

import h5py
import numpy as np
import pytest
import torch

from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.config import ModelConfig, TrainConfig
from model.network.infer import predict_windows
from model.serving.predict import CUTS, PredictConfig, run_predict
from model.training.train import run_train
from model.windows.cut import WindowSpec, load_windows
from model_shards import PCPA_TRACKS, make_pcpa_shards, make_shards
from pipeline.schema import list_shards

TINY = ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("predict")
    make_shards(root / "shards", tracks=4, length=80)
    res = run_train(TrainConfig(shards=str(root / "shards"), out=str(root / "run"), epochs=1, threads=1,
                                progress=False, model=TINY))
    return root / "shards", res.best


def test_h5_and_jsonl_hold_the_same_predictions(trained, tmp_path):
    shards, ckpt = trained
    h5 = run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.h5"))
    js = run_predict(PredictConfig(checkpoint=ckpt, shards=tuple(list_shards(shards)), out=tmp_path / "p.jsonl"))
    assert h5.windows == js.windows == 4 * 2  # 80 frames: starts 0 and 16 for 16 + 45
    rows = [json.loads(line) for line in (tmp_path / "p.jsonl").read_text().splitlines()]
    with h5py.File(tmp_path / "p.h5") as f:
        assert f["boxes"].shape == (8, 45, 4) and f["crossing_prob"].shape == (8, 45)
        assert f.attrs["horizon"] == 45 and len(f.attrs["checkpoint_sha256"]) == 64
        clips = [c.decode() for c in f["clip"][()]]
        np.testing.assert_array_equal(f["first_future_frame"][()], f["obs_first_frame"][()] + 16)
        assert [r["clip"] for r in rows] == clips
        np.testing.assert_allclose([r["boxes"] for r in rows], f["boxes"][()], atol=1e-3)
        assert sorted(set(f["obs_first_frame"][()].tolist())) == [10, 26]  # the tracks start at frame 10
        assert "x1, y1, x2, y2" in f.attrs["units"]
    assert all(r["box_format"] == "x1,y1,x2,y2 px" for r in rows)  # each row says what its boxes are


def test_predictions_are_the_models(trained, tmp_path):
    shards, ckpt = trained
    run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.h5", split="val"))
    model, config = model_from_checkpoint(load_checkpoint(ckpt))
    w = load_windows(list_shards(shards), WindowSpec(obs_len=16, horizon=45, stride=16), scheme="default", split="val")
    direct = predict_windows(model, config, w, horizon=45)
    with h5py.File(tmp_path / "p.h5") as f:
        np.testing.assert_allclose(f["boxes"][()], direct.boxes)
        np.testing.assert_allclose(f["crossing_prob"][()], direct.crossing_prob)


def test_bad_arguments(trained, tmp_path):
    shards, ckpt = trained
    with pytest.raises(ValueError, match="must end in .h5 or .jsonl"):
        PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.csv")
    with pytest.raises(ValueError, match="no such shard or folder"):
        run_predict(PredictConfig(checkpoint=ckpt, shards=(tmp_path / "nope",), out=tmp_path / "p.h5"))
    assert not (tmp_path / "p.h5").exists()


def test_the_command_line(trained, tmp_path):
    from click.testing import CliRunner

    from cli import main

    shards, ckpt = trained
    res = CliRunner().invoke(main, ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "p.jsonl"), "--split", "val"])
    assert res.exit_code == 0, res.output
    assert "2 windows (observe 16, predict 45 frames)" in res.output
    assert len((tmp_path / "p.jsonl").read_text().splitlines()) == 2
    bad = CliRunner().invoke(main, ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "p.csv")])
    assert bad.exit_code == 2 and "must end in .h5 or .jsonl" in bad.output


# --- --windows: the windows a .jsonl lists, in its order -----------------------------------------

def _write_rows(path, rows):
    """``rows``: dicts (written as JSON) or strings (written as they are), one a line."""
    path.write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows))
    return path


def _row(i, frame):
    return {"clip": f"video_{i + 1:04d}", "ped_id": f"0_{i}_{i}b", "current_frame": frame}


def test_windows_rows_in_equal_rows_out(trained, tmp_path):
    shards, ckpt = trained
    rows = [_row(2, 40), _row(0, 25), _row(3, 89), _row(0, 25), _row(1, 44), _row(2, 40)]
    src = _write_rows(tmp_path / "w.jsonl", [*rows[:3], "", *rows[3:]])  # a blank line is not a row
    res = run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.jsonl", windows=src))
    assert res.windows == len(rows) and res.skipped == []
    out = [json.loads(line) for line in (tmp_path / "p.jsonl").read_text().splitlines()]
    assert [{k: r[k] for k in ("clip", "ped_id", "current_frame")} for r in out] == rows
    assert all(r["obs_first_frame"] == r["current_frame"] - 15 and r["first_future_frame"] == r["current_frame"] + 1
               for r in out)
    assert out[0] == out[5] and out[1] == out[3]  # equal rows in, equal rows out
    # frame 89 is the track's last: no future is annotated, the history is, so it is predicted
    assert np.isfinite(out[2]["boxes"]).all() and len(out[2]["boxes"]) == 45 and len(out[2]["crossing_prob"]) == 45

    # the same windows as `ptinet predict` without --windows cuts them (stride 1: every start)
    run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "every.h5", stride=1))
    run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "listed.h5", windows=src))
    with h5py.File(tmp_path / "every.h5") as e, h5py.File(tmp_path / "listed.h5") as w:
        key = list(zip([c.decode() for c in e["clip"][()]], [p.decode() for p in e["ped_id"][()]],
                       e["obs_first_frame"][()].tolist()))
        assert [c.decode() for c in w["clip"][()]] == [r["clip"] for r in rows]
        np.testing.assert_array_equal(w["current_frame"][()], [r["current_frame"] for r in rows])
        assert w.attrs["skipped_rows"] == 0 and w.attrs["obs_len"] == 16
        compared = 0
        for i, r in enumerate(rows):
            k = (r["clip"], r["ped_id"], r["current_frame"] - 15)
            if k not in key:  # frame 89: its future runs past the track's end, and cut_windows never cuts it
                continue
            j = key.index(k)
            np.testing.assert_allclose(w["boxes"][i], e["boxes"][j], rtol=0, atol=1e-6)
            np.testing.assert_allclose(w["crossing_prob"][i], e["crossing_prob"][j], rtol=0, atol=1e-6)
            compared += 1
        assert compared == 5


BAD_ROWS = [
    ({"clip": "video_0099", "ped_id": "0_0_0b", "current_frame": 40}, "no clip 'video_0099' in the shards"),
    ({"clip": "video_0001", "ped_id": "0_9_9b", "current_frame": 40}, "no pedestrian '0_9_9b' in clip 'video_0001'"),
    (_row(0, 90), r"frame 90 is not annotated for pedestrian '0_0_0b' of clip 'video_0001' "
                  r"\(annotated frames: 10-89\)"),
    (_row(0, 5), "frame 5 is not annotated"),
    (_row(0, 20), r"too little history: .* has 11 contiguous annotated frame\(s\) up to frame 20 .* observes 16"),
    ('{"clip": "video_0001", "ped_id": "0_0_0b", "current_frame": 40', "not valid JSON"),
    ('[1, 2, 3]', "expected a JSON object"),
    ({"clip": "video_0001", "ped_id": "0_0_0b"},
     "expected exactly the keys clip, ped_id, current_frame; missing current_frame"),
    ({**_row(0, 40), "frame": 40}, "expected exactly the keys clip, ped_id, current_frame; unexpected 'frame'"),
    ({"clip": "video_0001", "ped_id": 0, "current_frame": 40}, "ped_id must be a non-empty string"),
    ({**_row(0, 40), "current_frame": 40.5}, "current_frame must be an integer"),
    ({**_row(0, 40), "current_frame": True}, "current_frame must be an integer"),
]


@pytest.mark.parametrize("bad,reason", BAD_ROWS)
def test_a_bad_row_stops_the_run_naming_file_line_and_reason(trained, tmp_path, bad, reason):
    shards, ckpt = trained
    src = _write_rows(tmp_path / "w.jsonl", [_row(0, 40), bad, _row(1, 40)])
    with pytest.raises(ValueError, match=rf"w\.jsonl line 2: {reason}.*--skip-bad") as e:
        run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.jsonl", windows=src))
    assert "more bad row" not in str(e.value)
    assert not (tmp_path / "p.jsonl").exists()


def test_skip_bad_lists_every_bad_row_and_predicts_the_good(trained, tmp_path):
    shards, ckpt = trained
    bad = [b for b, _ in BAD_ROWS]
    good = [_row(1, 30), _row(3, 60)]
    src = _write_rows(tmp_path / "w.jsonl", [good[0], *bad, good[1]])
    with pytest.raises(ValueError, match=rf"line 2: {BAD_ROWS[0][1]} \(and {len(bad) - 1} more bad row\(s\)\)"):
        run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.jsonl", windows=src))
    res = run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "p.jsonl", windows=src,
                                    skip_bad=True))
    assert res.windows == 2
    assert [b.line for b in res.skipped] == list(range(2, 2 + len(bad)))
    for b, (_, reason) in zip(res.skipped, BAD_ROWS):
        assert re.search(reason, b.reason), (b.reason, reason)
    out = [json.loads(line) for line in (tmp_path / "p.jsonl").read_text().splitlines()]
    assert [{k: r[k] for k in ("clip", "ped_id", "current_frame")} for r in out] == good
    # nothing good left: an error, not an empty file
    only_bad = _write_rows(tmp_path / "bad.jsonl", bad[:2])
    with pytest.raises(ValueError, match=r"bad\.jsonl: no window to predict \(2 bad row\(s\), first at line 1"):
        run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "q.jsonl", windows=only_bad,
                                  skip_bad=True))
    with pytest.raises(ValueError, match="the file has no rows"):
        run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "q.jsonl",
                                  windows=_write_rows(tmp_path / "empty.jsonl", ["", " "])))
    assert not (tmp_path / "q.jsonl").exists()


def test_history_is_counted_within_one_segment(trained, tmp_path):
    """A pedestrian annotated in frames 10-49 and 60-99 (two segments, two shards): frame 55 is in the gap,
    frame 65 has only 6 frames of its own segment behind it, frame 75 has 16."""
    import dataclasses

    import data_manifest
    from model_shards import make_segment
    from pipeline.record import PER_FRAME_GROUPS
    from pipeline.schema import shard_relpath, write_shard

    shards, ckpt = trained
    manifest = data_manifest.load("jaad")
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    rng = np.random.default_rng(1)
    paths = []
    for k, first in enumerate((10, 60)):
        seg = make_segment(rng, manifest, clip="video_0100", ped="0_100_9b", length=40, split="test")
        seg = dataclasses.replace(seg, segment=k, frames=np.arange(first, first + 40, dtype=np.int32))
        path = tmp_path / "gap" / shard_relpath(seg.dataset, seg.clip, seg.ped_id, seg.segment)
        write_shard(path, seg, columns=columns, manifest_version=manifest.version)
        paths.append(path)
    row = {"clip": "video_0100", "ped_id": "0_100_9b"}
    src = _write_rows(tmp_path / "w.jsonl", [{**row, "current_frame": f} for f in (55, 65, 75, 49)])
    res = run_predict(PredictConfig(checkpoint=ckpt, shards=(tmp_path / "gap", shards), out=tmp_path / "p.jsonl",
                                    windows=src, skip_bad=True))
    assert res.windows == 2
    assert [(b.line, b.reason) for b in res.skipped] == [
        (1, "frame 55 is not annotated for pedestrian '0_100_9b' of clip 'video_0100' "
            "(annotated frames: 10-49, 60-99)"),
        (2, "too little history: pedestrian '0_100_9b' of clip 'video_0100' has 6 contiguous annotated frame(s) up to "
            "frame 65 (its segment starts at frame 60); the model observes 16")]
    out = [json.loads(line) for line in (tmp_path / "p.jsonl").read_text().splitlines()]
    assert [(r["current_frame"], r["obs_first_frame"]) for r in out] == [(75, 60), (49, 34)]


# One row of every class of bad bytes, and the reason its --windows line is skipped with.
BAD_BYTES = [
    (b'{"clip": "video_\xff0001", "ped_id": "0_0_0b", "current_frame": 40}', r"not UTF-8 text \(invalid start byte"),
    (b'{"clip": "video_0001",\x00 "ped_id": "0_0_0b", "current_frame": 40}', "not valid JSON: unexpected character"),
    (b"[" * 100_000 + b"]" * 100_000, "nested deeper than 64 levels"),
    (b'{"clip": "video_0001", "ped_id": "0_0_0b", "current_frame": 1e400}', "a number beyond float64's range"),
    (b'{"clip": "video_0001", "ped_id": "0_0_0b", "current_frame": NaN}', "NaN is not a JSON number"),
    (b'{"clip": "video_0001", "ped_id": "0_0_0b", "current_frame": 40, "clip": "video_0002"}', "duplicate key 'clip'"),
    (b'{"clip": "video_0001", "ped_id": "0_0_0b", "current_frame": "40"}', "current_frame must be an integer"),
    (b'{"clip": "' + b"a" * (10 << 20) + b'", "ped_id": "0_0_0b", "current_frame": 40}',
     r"line of 10485813 bytes, over the limit of 1048576 bytes; not read"),
]


@pytest.mark.parametrize("bad,reason", BAD_BYTES,
                         ids=["utf8", "nul", "deep", "huge", "nan", "duplicate", "type", "10MB"])
def test_a_row_of_any_bytes_is_a_bad_row_and_the_others_are_read(tmp_path, bad, reason):
    from model.serving.predict import read_window_rows

    good = json.dumps(_row(0, 40)).encode()
    (tmp_path / "w.jsonl").write_bytes(b"\n".join([good, bad, good]) + b"\n")
    rows, skipped = read_window_rows(tmp_path / "w.jsonl")
    assert [r.line for r in rows] == [1, 3] and [b.line for b in skipped] == [2]
    assert re.search(reason, skipped[0].reason), skipped[0].reason


def test_a_deeply_nested_row_is_skipped_and_the_good_rows_written(trained, tmp_path):
    from click.testing import CliRunner

    from cli import main

    shards, ckpt = trained
    src = tmp_path / "w.jsonl"
    src.write_bytes(b"\n".join([json.dumps(_row(0, 40)).encode(), b"[" * 100_000, json.dumps(_row(1, 40)).encode()]))
    res = CliRunner().invoke(main, ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "p.jsonl"),
                                    "--windows", str(src), "--skip-bad"])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output and "w.jsonl line 2: nested deeper than 64 levels" in res.stderr
    assert [json.loads(x)["ped_id"] for x in (tmp_path / "p.jsonl").read_text().splitlines()] == ["0_0_0b", "0_1_1b"]


def test_windows_on_the_command_line(trained, tmp_path):
    from click.testing import CliRunner

    from cli import main

    shards, ckpt = trained
    src = _write_rows(tmp_path / "w.jsonl", [_row(0, 40), _row(0, 20), "not json", _row(1, 40)])
    args = ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "p.jsonl"), "--windows", str(src)]
    bad = CliRunner().invoke(main, args)
    assert bad.exit_code == 2, bad.output
    assert "w.jsonl line 2: too little history" in bad.stderr and "(and 1 more bad row(s))" in bad.stderr
    assert not (tmp_path / "p.jsonl").exists()
    ok = CliRunner().invoke(main, [*args, "--skip-bad"])
    assert ok.exit_code == 1, ok.output  # the good rows are written, and skipping is not success
    assert "w.jsonl line 2: too little history" in ok.stderr and "w.jsonl line 3: not valid JSON" in ok.stderr
    assert "2 windows (observe 16, predict 45 frames)" in ok.stdout and "2 bad row(s) skipped" in ok.stdout
    assert len((tmp_path / "p.jsonl").read_text().splitlines()) == 2
    both = CliRunner().invoke(main, [*args, "--stride", "4"])
    assert both.exit_code == 2 and "neither --stride nor --split" in both.output
    alone = CliRunner().invoke(main, ["predict", str(ckpt), str(shards), "--out", str(tmp_path / "q.jsonl"),
                                      "--skip-bad"])
    assert alone.exit_code == 2 and "--skip-bad applies to the rows of --windows only" in alone.output
    helptext = CliRunner().invoke(main, ["predict", "--help"]).output
    assert '"current_frame"' in helptext and "--skip-bad" in helptext and "--windows" in helptext


def test_predicting_in_parts_with_a_progress_bar_gives_the_same_file(trained, tmp_path):
    shards, ckpt = trained
    run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "whole.h5"))
    run_predict(PredictConfig(checkpoint=ckpt, shards=(shards,), out=tmp_path / "parts.h5", batch_size=1,
                              progress=True, threads=1))  # 8 windows in parts of 4, with the bar on
    with h5py.File(tmp_path / "whole.h5") as a, h5py.File(tmp_path / "parts.h5") as b:
        np.testing.assert_allclose(a["boxes"][()], b["boxes"][()], atol=1e-4)
        np.testing.assert_allclose(a["crossing_prob"][()], b["crossing_prob"][()], atol=1e-6)
        assert [c for c in a["clip"][()]] == [c for c in b["clip"][()]]


def test_the_default_windows_are_the_protocols_and_the_training_cut_is_asked_for(tmp_path):
    """A checkpoint trained on windows already crossing during their observation (--keep-crossing-in-obs):
    `ptinet predict` still cuts the ptinet protocol's windows, which drop those, unless --cut training."""
    from click.testing import CliRunner

    from cli import main

    torch.set_num_threads(1)
    make_shards(tmp_path / "shards", tracks=3, length=80)  # crossing from frame 48 of each track
    ckpt = run_train(TrainConfig(shards=str(tmp_path / "shards"), out=str(tmp_path / "run"), epochs=1, threads=1,
                                 progress=False, model=TINY, horizon_s=0.5, drop_crossing_in_obs=False,
                                 train_stride=4)).best
    assert load_checkpoint(ckpt)["config"]["drop_crossing_in_obs"] is False
    shards = list_shards(tmp_path / "shards")
    protocol = load_windows(shards, WindowSpec(obs_len=16, horizon=15, stride=16))
    kept = load_windows(shards, WindowSpec(obs_len=16, horizon=15, stride=16, drop_crossing_in_obs=False))
    assert protocol.dropped_crossing_in_obs == 3 and len(kept) == len(protocol) + 3
    runner = CliRunner()
    for args, expected in (([], protocol), (["--cut", "training", "--stride", "16"], kept)):
        out = tmp_path / f"p{len(args)}.h5"
        res = runner.invoke(main, ["predict", str(ckpt), str(tmp_path / "shards"), "--out", str(out), *args])
        assert res.exit_code == 0, res.output
        with h5py.File(out) as f:
            got = sorted(zip([c.decode() for c in f["clip"][()]], f["obs_first_frame"][()].tolist()))
            assert got == sorted(zip(expected.clip, expected.first_frame.tolist()))
            assert f.attrs["cut"] == (args[1] if args else "protocol")
    training = run_predict(PredictConfig(checkpoint=ckpt, shards=(tmp_path / "shards",), out=tmp_path / "t.h5",
                                         cut="training"))
    assert training.windows > len(kept)  # the training stride (4), not the protocol's 16
    with pytest.raises(ValueError, match="cut must be one of"):
        PredictConfig(checkpoint=ckpt, shards=(tmp_path,), out=tmp_path / "p.h5", cut="all")


# --- --windows with a checkpoint of every protocol and both input sets ---------------------------

@pytest.fixture(scope="module")
def pcpa_shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("pcpa_shards")
    make_pcpa_shards(root)  # 200-frame behavioural tracks from frame 10, with the attributes PCPA reads
    return root


def _tiny_run(shards, out, **kw):
    return run_train(TrainConfig(shards=str(shards), out=str(out), epochs=1, threads=1, progress=False, model=TINY,
                                 **kw)).best


@pytest.mark.parametrize("protocol", ["ptinet", "pie", "pcpa"])
@pytest.mark.parametrize("inputs", ["annotated", "observable"])
def test_windows_for_every_protocol_and_input_set(pcpa_shards, tmp_path, protocol, inputs):
    """A hand-written list through a checkpoint of each protocol: pcpa's has no stride (issue 28)."""
    ckpt = _tiny_run(pcpa_shards, tmp_path / "run", protocol=protocol, inputs=inputs)
    rows = [{"clip": clip, "ped_id": ped, "current_frame": frame}  # frame 209: a track's last
            for (clip, ped, *_), frame in zip(PCPA_TRACKS, (60, 150, 209, 100))]
    src = _write_rows(tmp_path / "w.jsonl", rows)
    res = run_predict(PredictConfig(checkpoint=ckpt, shards=(pcpa_shards,), out=tmp_path / "p.jsonl", windows=src))
    assert res.windows == 4 and res.skipped == []
    out = [json.loads(line) for line in (tmp_path / "p.jsonl").read_text().splitlines()]
    obs = {"ptinet": 16, "pie": 15, "pcpa": 16}[protocol]
    horizon = {"ptinet": 45, "pie": 45, "pcpa": 60}[protocol]
    assert [r["current_frame"] for r in out] == [60, 150, 209, 100]
    assert all(r["obs_first_frame"] == r["current_frame"] - obs + 1 and len(r["crossing_prob"]) == horizon
               for r in out)


def test_a_pcpa_checkpoint_is_cut_at_every_start_or_its_training_stride(pcpa_shards, tmp_path):
    """pcpa samples lie at events, not on a grid: both cuts are every start; the training cut keeps the run's
    --train-stride. (Before, --cut training stopped with "WindowSpec.stride must be >= 1, got 0".)"""
    every = _tiny_run(pcpa_shards, tmp_path / "every", protocol="pcpa", inputs="observable")
    dense = _tiny_run(pcpa_shards, tmp_path / "dense", protocol="pcpa", inputs="observable", train_stride=4)
    counts = {}
    for name, ckpt in (("every", every), ("dense", dense)):
        for cut in CUTS:
            counts[name, cut] = run_predict(PredictConfig(checkpoint=ckpt, shards=(pcpa_shards,), cut=cut,
                                                          out=tmp_path / f"{name}_{cut}.h5")).windows
    starts = sum(200 - 16 - 60 + 1 for _ in PCPA_TRACKS)  # every start with 16 frames observed and 60 to come
    assert counts["every", "protocol"] == counts["every", "training"] == counts["dense", "protocol"] == starts
    assert counts["dense", "training"] == sum(len(range(0, 200 - 16 - 60 + 1, 4)) for _ in PCPA_TRACKS)


def test_a_15_frame_list_is_scored_in_full_by_a_15_frame_model(pcpa_shards, tmp_path):
    """Rows with exactly 15 frames of history: too little for a 16-frame model, every one for a 15-frame one."""
    rows = [{"clip": clip, "ped_id": ped, "current_frame": 10 + 14} for clip, ped, *_ in PCPA_TRACKS]
    src = _write_rows(tmp_path / "w15.jsonl", rows)
    obs16 = _tiny_run(pcpa_shards, tmp_path / "obs16", protocol="pcpa", inputs="observable")
    with pytest.raises(ValueError, match="too little history"):
        run_predict(PredictConfig(checkpoint=obs16, shards=(pcpa_shards,), out=tmp_path / "p16.jsonl", windows=src))
    obs15 = _tiny_run(pcpa_shards, tmp_path / "obs15", protocol="pcpa", inputs="observable", obs_len=15)
    res = run_predict(PredictConfig(checkpoint=obs15, shards=(pcpa_shards,), out=tmp_path / "p15.jsonl", windows=src))
    assert res.windows == len(rows) == 4 and res.skipped == [] and res.obs_len == 15
