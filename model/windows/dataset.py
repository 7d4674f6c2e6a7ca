"""A torch Dataset over :class:`model.windows.cut.Windows`, reading frames and flow per window.

Annotation arrays are already in memory (:func:`model.windows.cut.cut_windows`); frames and flow
stay in the shards and are sliced per window (``frames[start:start + m]``),
through HDF5 handles that each DataLoader worker opens lazily for itself.
Videos are never decoded here. Items are dicts of numpy arrays, raw as the
shards store them (pixels, codes); :class:`model.network.ptinet.PTINet` normalises.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from pipeline.schema import ShardError, open_shard, read_flow
from pipeline.shard_index import ShardHeader

from .cut import Windows

MEDIA = ("frames", "flow", "crop", "flow_stats")  # read per window from the shards


def shards_lacking(headers: Iterable[ShardHeader], name: str) -> list[str]:
    """The shards (paths) among ``headers`` (e.g. ``windows.headers.values()``) without ``name``
    (``frames`` or ``flow``), sorted."""
    return sorted(str(h.path) for h in headers if not h.has(name))


def require_media(headers: Iterable[ShardHeader], name: str) -> None:
    """Raise :class:`ShardError` naming the first shard of ``headers`` without ``name`` (one of :data:`MEDIA`)."""
    headers = list(headers)
    lacking = sorted((h for h in headers if not h.has(name)), key=lambda h: str(h.path))
    if lacking:
        note = lacking[0].frames_note() if name == "frames" else ""
        why = f" ({note})" if note else ""
        raise ShardError(lacking[0].path, f"the model uses {name} but this shard has none{why}; "
                         f"{len(lacking)} of {len(headers)} shards lack them (train with --no-{name.replace('_', '-')}"
                         f"{', or run `ptinet-prep visual`' if name in ('crop', 'flow_stats') else ''})")


def dataset_of(windows: Windows) -> str:
    """The one dataset that every shard of ``windows`` carries."""
    names = {}
    for path, h in sorted(windows.headers.items()):
        names.setdefault(h.dataset, path)
    if len(names) != 1:
        raise ValueError(f"windows come from {len(names)} datasets {sorted(names)}, expected exactly one "
                         f"(e.g. {names})")
    return next(iter(names))


class WindowDataset(Dataset):
    """Item ``i`` of ``windows`` as a dict of arrays (m observed, n future steps).

    ``obs_boxes`` (m, 4) and ``future_boxes`` (n, 4) float32 pixels,
    ``image_size`` (2,), ``obs_crossing`` (m,) and ``future_crossing`` (n,)
    int64, ``behaviour``/``scene``/``ego``/``appearance`` (m, C) codes,
    ``attributes`` (C_a,), ``index`` (); with ``frames=True`` ``frames``
    (m, 240, 420, 3) uint8, with ``flow=True`` ``flow`` (m, 2, 240, 420) float32 pixels
    (decoded by :func:`pipeline.schema.read_flow`), with ``crop=True`` ``crop`` (m, 32, 32, 3) uint8, with
    ``flow_stats=True`` ``flow_stats`` (m, 12) float32 (``ptinet-prep visual``'s inputs).
    """

    def __init__(self, windows: Windows, *, frames: bool = False, flow: bool = False, crop: bool = False,
                 flow_stats: bool = False):
        self.windows, self.use = windows, {"frames": frames, "flow": flow, "crop": crop, "flow_stats": flow_stats}
        self._files: dict[str, object] = {}
        self._pid = None
        if any(self.use.values()):
            _check_within_segments(windows, [name for name, used in self.use.items() if used])

    def __len__(self) -> int:
        return len(self.windows)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_files"], state["_pid"] = {}, None  # each worker opens its own handles
        return state

    def _file(self, path: str):
        if self._pid != os.getpid():
            self._files, self._pid = {}, os.getpid()
        f = self._files.get(path)
        if f is None:
            f = self._files[path] = open_shard(Path(path))
        return f

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files = {}

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        w = self.windows
        item = {
            "obs_boxes": w.obs_boxes[i], "future_boxes": w.future_boxes[i],
            "image_size": w.image_size[i].astype(np.float32),
            "obs_crossing": w.obs_crossing[i].astype(np.int64), "future_crossing": w.future_crossing[i].astype(np.int64),
            "attributes": w.attributes[i], "index": np.int64(i),
            **{g: a[i] for g, a in w.groups.items()},
        }
        start, m = int(w.start[i]), w.spec.obs_len
        for name in MEDIA:
            if not self.use[name]:
                continue
            f = self._file(w.shard[i])
            if name not in f:
                raise ShardError(w.shard[i], f"the model uses {name} but this shard has none")
            item[name] = read_flow(f, slice(start, start + m)) if name == "flow" else f[name][start : start + m]
        return item


def _check_within_segments(windows: Windows, media: list[str]) -> None:
    """:class:`ShardError` naming the first window whose observation runs past its shard's end: a window of a
    track joined across a gap (``WindowSpec.join_gaps``), whose media would come from two shards."""
    ends = np.array([windows.headers[p].n_frames if p in windows.headers else np.iinfo(np.int64).max
                     for p in windows.shard], dtype=np.int64)
    past = np.flatnonzero(windows.start + windows.spec.obs_len > ends)
    if len(past):
        i = int(past[0])
        raise ShardError(windows.shard[i], f"{len(past)} windows observe frames across a gap in their track (the "
                         f"first: window {i}, from frame {int(windows.first_frame[i])}); {', '.join(media)} are read "
                         "per segment, so cut the windows without join_gaps (`ptinet evaluate --protocol pie_segments`)")


def window_loader(dataset: WindowDataset, *, batch_size: int, shuffle: bool, seed: int = 0, epoch: int = 0,
                  workers: int = 0, rank: int = 0, world_size: int = 1) -> DataLoader:
    """A DataLoader whose order depends only on ``(seed, epoch)``; with ``world_size > 1`` each
    rank reads its own part through a :class:`DistributedSampler`."""
    g = torch.Generator()
    g.manual_seed(seed * 1_000_003 + epoch)
    sampler = None
    if world_size > 1:
        sampler = DistributedSampler(dataset, num_replicas=world_size, rank=rank, shuffle=shuffle, seed=seed)
        sampler.set_epoch(epoch)
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle if sampler is None else False, sampler=sampler,
                      num_workers=workers, generator=g, persistent_workers=False, drop_last=False)
