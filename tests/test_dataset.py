"""WindowDataset and window_loader: items, per-window frame/flow reads, workers, order, errors."""
from __future__ import annotations

import pickle

import h5py
import numpy as np
import pytest
import torch

from model.windows.dataset import WindowDataset, dataset_of, require_media, shards_lacking, window_loader
from model.windows.cut import WindowSpec, load_windows
from model_shards import make_shards
from pipeline.schema import FLOW_SCALE, ShardError

SPEC = WindowSpec(obs_len=16, horizon=15, stride=16)


@pytest.fixture(scope="module")
def media_shards(tmp_path_factory):
    return make_shards(tmp_path_factory.mktemp("media"), tracks=2, length=31, val=0, frames=True, flow=True)


@pytest.fixture(scope="module")
def plain_shards(tmp_path_factory):
    return make_shards(tmp_path_factory.mktemp("plain"), tracks=4, length=80, val=1)


def test_item_shapes_and_dtypes(plain_shards):
    w = load_windows(plain_shards, SPEC)
    item = WindowDataset(w)[0]
    assert item["obs_boxes"].shape == (16, 4) and item["future_boxes"].shape == (15, 4)
    assert item["behaviour"].shape == (16, 5) and item["attributes"].shape == (12,)
    assert item["future_crossing"].dtype == np.int64 and item["image_size"].tolist() == [1920.0, 1080.0]
    assert "frames" not in item and "flow" not in item


def test_frames_and_flow_are_the_windows_slice(media_shards):
    w = load_windows(media_shards, SPEC)
    data = WindowDataset(w, frames=True, flow=True)
    item = data[1]
    start = int(w.start[1])
    with h5py.File(w.shard[1], "r") as f:
        np.testing.assert_array_equal(item["frames"], f["frames"][start : start + 16])
        np.testing.assert_allclose(item["flow"], f["flow"][start : start + 16].astype(np.float32) / FLOW_SCALE)
    assert item["frames"].dtype == np.uint8 and item["flow"].shape == (16, 2, 240, 420)
    assert item["flow"].dtype == np.float32
    data.close()


def test_loader_with_workers_gives_the_same_batches(media_shards):
    w = load_windows(media_shards, SPEC)
    data = WindowDataset(w, frames=True, flow=False)
    a = [b["frames"] for b in window_loader(data, batch_size=1, shuffle=False, workers=0)]
    b = [b["frames"] for b in window_loader(data, batch_size=1, shuffle=False, workers=2)]
    assert len(a) == len(b) == len(w)
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y)
    data.close()


def test_dataset_pickles_without_open_handles(media_shards):
    data = WindowDataset(load_windows(media_shards, SPEC), frames=True)
    data[0]
    assert data._files
    clone = pickle.loads(pickle.dumps(data))
    assert clone._files == {} and clone[0]["frames"].shape == (16, 240, 420, 3)
    data.close()
    clone.close()


def test_missing_media_is_an_error_naming_the_shard(plain_shards):
    w = load_windows(plain_shards, SPEC)
    assert shards_lacking(w.headers.values(), "frames") == sorted(set(w.shard))
    with pytest.raises(ShardError, match=r"_s0\.h5: the model uses frames but this shard has none \(no frames\)"):
        require_media(w.headers.values(), "frames")
    with pytest.raises(ShardError, match="the model uses flow"):
        WindowDataset(w, flow=True)[0]


def test_order_depends_only_on_seed_and_epoch(plain_shards):
    data = WindowDataset(load_windows(plain_shards, SPEC))

    def order(seed, epoch):
        return torch.cat([b["index"] for b in window_loader(data, batch_size=2, shuffle=True, seed=seed, epoch=epoch)]).tolist()

    assert order(0, 0) == order(0, 0)
    assert order(0, 0) != order(0, 1) or order(0, 0) != order(1, 0)
    assert sorted(order(3, 2)) == list(range(len(data)))


def test_distributed_parts_cover_the_windows(plain_shards):
    data = WindowDataset(load_windows(plain_shards, SPEC))
    parts = [
        torch.cat([b["index"] for b in window_loader(data, batch_size=2, shuffle=True, epoch=1, rank=r, world_size=2)]).tolist()
        for r in range(2)
    ]
    assert len(parts[0]) == len(parts[1])
    assert set(parts[0]) | set(parts[1]) == set(range(len(data)))


def test_dataset_of(plain_shards):
    assert dataset_of(load_windows(plain_shards, SPEC)) == "jaad"


def test_frames_of_windows_straddling_a_gap_are_refused_up_front_by_name(tmp_path):
    from dataclasses import replace

    import data_manifest
    from model_shards import make_segment
    from pipeline.record import PER_FRAME_GROUPS
    from pipeline.schema import FRAME_HEIGHT, FRAME_WIDTH, shard_relpath, write_shard

    manifest = data_manifest.load("jaad")
    columns = {g: list(manifest.column_names(g)) for g in (*PER_FRAME_GROUPS, "attributes")}
    for segment, first, length in ((0, 10, 16), (1, 50, 24)):  # frames 10-25, a gap, 50-73: one pedestrian
        seg = replace(make_segment(np.random.default_rng(segment), manifest, clip="video_0001", ped="0_1_1b",
                                   length=length, split="train"), segment=segment,
                      frames=np.arange(first, first + length, dtype=np.int32))
        write_shard(tmp_path / shard_relpath("jaad", seg.clip, seg.ped_id, segment), seg, columns=columns,
                    manifest_version=manifest.version,
                    frames=np.zeros((length, FRAME_HEIGHT, FRAME_WIDTH, 3), np.uint8))
    w = load_windows(sorted(tmp_path.rglob("*.h5")), WindowSpec(obs_len=16, horizon=4, stride=8, join_gaps=True,
                                                                          drop_crossing_in_obs=False))
    assert list(w.start) == [0, 8, 0] and len(set(w.shard)) == 2  # starts 0, 8, 16 of the 40-frame track
    assert WindowDataset(w)[1]["obs_boxes"].shape == (16, 4)  # annotations alone are read across the gap
    with pytest.raises(ShardError, match="1 windows observe frames across a gap.*window 1, from frame 18.*frames are"):
        WindowDataset(w, frames=True)
    data = WindowDataset(w.subset([0, 2]), frames=True)
    assert data[0]["frames"].shape[0] == 16 and data[1]["frames"].shape[0] == 16
