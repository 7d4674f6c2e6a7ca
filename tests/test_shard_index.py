"""pipeline/shard_index.py: one header pass, typed; the arrays in one more open per shard."""
from __future__ import annotations

import collections
import json

import h5py
import numpy as np
import pytest

import model.training.train as train_mod
from model.network.config import ModelConfig, TrainConfig
from model_shards import FLOW_META, make_shards
from pipeline.schema import ShardError, read_record
from pipeline.shard_index import FlowMismatch, ShardIndex, index_shards, read_header, read_tracks


@pytest.fixture(scope="module")
def media_shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("media")
    make_shards(root, tracks=3, length=20, val=1, frames=True, flow=True)
    return root


@pytest.fixture(scope="module")
def plain_shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("plain")
    make_shards(root, tracks=4, length=40, val=1)
    return root


def test_headers_say_what_each_shard_holds(media_shards, plain_shards):
    media, plain = index_shards(media_shards), index_shards(plain_shards)
    assert len(media) == 3 and len(plain) == 4
    h = media.headers[0]
    seg = read_record(h.path)
    assert (h.dataset, h.clip, h.ped_id, h.behavioural, h.fps, h.image_size, h.n_frames, h.splits) == \
           (seg.dataset, seg.clip, seg.ped_id, seg.behavioural, seg.fps, seg.image_size, len(seg), seg.splits)
    assert h.has_frames and h.has_flow and h.has_checksum
    assert json.loads(h.flow_signature)["method"] == FLOW_META["method"]
    p = plain.headers[0]
    assert not p.has_frames and not p.has_flow and p.flow_signature is None
    assert p.frames_note() == "no frames"
    assert not any(x.has("frames") or x.has("flow") for x in plain) and all(x.has("flow") for x in media)
    assert media.dataset() == "jaad" and media.fps() == 30.0


def test_split_selection(plain_shards):
    index = index_shards(plain_shards)
    assert [sum(h.split("default") == s for h in index) for s in ("train", "val", "test")] == [3, 1, 0]
    with pytest.raises(ShardError, match="no split for scheme 'nope'"):
        index.headers[0].split("nope")


def test_tracks_are_the_records(plain_shards):
    index = index_shards(plain_shards)
    for track in read_tracks(index, verify=True):
        seg = read_record(track.header.path)
        assert track.segment.key == seg.key and track.segment.label == seg.label
        assert track.segment.intention == seg.intention
        for name in ("frames", "boxes", "occlusion", "crossing", "attributes"):
            np.testing.assert_array_equal(getattr(track.segment, name), getattr(seg, name))


def test_a_corrupt_shard_is_named(tmp_path):
    paths = make_shards(tmp_path, tracks=2, length=20, val=0)
    with h5py.File(paths[1], "r+") as f:
        f["boxes"][0, 0] += 1
    index = index_shards(tmp_path)
    read_tracks(index)  # reading alone does not check
    with pytest.raises(ShardError, match="checksum mismatch") as e:
        read_tracks(index, verify=True)
    assert str(paths[1]) in str(e.value)


def test_unreadable_shards_are_named_or_listed(tmp_path):
    make_shards(tmp_path, tracks=2, length=20, val=0)
    bad = tmp_path / "jaad" / "bad.h5"
    bad.write_text("not hdf5")
    with pytest.raises(ShardError, match="bad.h5"):
        index_shards(tmp_path)
    index = index_shards(tmp_path, skip_unreadable=True)
    assert len(index) == 2 and [p for p, _ in index.unreadable] == [bad]


def test_one_dataset_and_one_flow_signature(media_shards, plain_shards):
    mixed = ShardIndex(index_shards(media_shards).headers + index_shards(plain_shards).headers)
    with pytest.raises(FlowMismatch, match="no flow"):
        mixed.flow_signature()
    assert ShardIndex(()).flow_signature() is None
    with pytest.raises(ValueError, match="no shards"):
        ShardIndex(()).dataset()
    assert read_header(mixed.headers[0].path) == mixed.headers[0]


def test_training_opens_each_shard_at_most_twice_before_its_first_epoch(media_shards, tmp_path, monkeypatch):
    opens = collections.Counter()
    real = h5py.File.__init__

    def counting(self, name, *args, **kwargs):
        if not isinstance(name, h5py.h5f.FileID):
            opens[str(name)] += 1
        real(self, name, *args, **kwargs)

    class Started(Exception):
        pass

    def started(*args, **kwargs):
        raise Started

    monkeypatch.setattr(h5py.File, "__init__", counting)
    monkeypatch.setattr(train_mod, "window_loader", started)
    config = TrainConfig(shards=str(media_shards), out=str(tmp_path / "run"), epochs=1, threads=1, progress=False,
                         obs_len=4, horizon_s=0.2, train_stride=4,
                         model=ModelConfig(hidden=8, latent=4, decoder_hidden=8, attributes_hidden=4))
    with pytest.raises(Started):
        train_mod.run_train(config)
    assert len(opens) == 3 and max(opens.values()) <= 2, opens
