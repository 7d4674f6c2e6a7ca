import math

import pytest

import data_manifest
from data_manifest import UnknownLabel


def test_jaad_manifest_facts():
    m = data_manifest.load("jaad")
    assert m.fps == 30 and len(m.clips) == 346
    counts = {s: sum(m.split_of(c, "default") == s for c in m.clips) for s in ("train", "val", "test", "none")}
    assert counts == {"train": 177, "val": 29, "test": 117, "none": 23}


def test_ptinet70_cut_matches_protocol():
    # PROTOCOLS.md: clips 1-242 train, 243-311 val, 312-346 test.
    m = data_manifest.load("jaad")
    assert m.split_of("video_0242", "ptinet70") == "train"
    assert m.split_of("video_0243", "ptinet70") == "val"
    assert m.split_of("video_0311", "ptinet70") == "val"
    assert m.split_of("video_0312", "ptinet70") == "test"
    assert m.split_of("video_0346", "ptinet70") == "test"


def test_column_encoding_and_unknown_label():
    col = data_manifest.load("jaad").column("behaviour", "action")
    assert col.encode("walking") == 1.0 and col.encode(None) == -1.0 and col.decode(1.0) == "walking"
    with pytest.raises(UnknownLabel, match="'flying'"):
        col.encode("flying")
    assert math.isnan(data_manifest.load("jaad").column("attributes", "group_size").encode(None))


def test_alias_maps_a_known_misspelling():
    assert data_manifest.load("jaad").column("attributes", "weather").encode("cloud") == 1.0


def test_unknown_dataset_and_scheme_are_clear_errors():
    with pytest.raises(ValueError, match="unknown dataset"):
        data_manifest.load("kitti")
    with pytest.raises(ValueError, match="unknown split scheme"):
        data_manifest.load("jaad").split_of("video_0001", "nope")


def test_cross_validation_folds_keep_test_and_deal_train_and_val_into_folds():
    m = data_manifest.load("jaad")
    folds = [f"default_cv{k}" for k in range(4)]
    for clip in m.clips:
        base = m.split_of(clip, "default")
        got = [m.split_of(clip, f) for f in folds]
        if base in ("test", "none"):
            assert got == [base] * 4, clip
        else:  # val in exactly one fold, train in the others
            assert sorted(got) == ["train", "train", "train", "val"], clip
    pool = sorted(c for c in m.clips if m.split_of(c, "default") in ("train", "val"))
    assert [m.split_of(c, "default_cv1") for c in pool[:5]] == ["train", "val", "train", "train", "train"]


def test_a_folds_scheme_without_a_lists_base_is_refused(tmp_path, monkeypatch):
    import json
    from importlib import resources

    raw = json.loads((resources.files("data_manifest") / "jaad.json").read_text(encoding="utf-8"))
    raw["split_schemes"]["bad"] = {"kind": "folds", "base": "ptinet70", "folds": 4, "fold": 0}
    (tmp_path / "jaad.json").write_text(json.dumps(raw), encoding="utf-8")
    monkeypatch.setattr(data_manifest.resources, "files", lambda _: tmp_path)
    with pytest.raises(ValueError, match="'bad'.*lists scheme as base"):
        data_manifest.load("jaad")
