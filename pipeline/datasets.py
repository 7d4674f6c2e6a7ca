"""The dataset parsers behind one interface (:class:`DatasetParser`), looked up by name in :data:`REGISTRY`.

Each parser is a module (``pipeline.jaad``, ``pipeline.pie``, ``pipeline.titan``)
that satisfies :class:`DatasetParser` structurally: the module itself is the
implementation, so there is no class to instantiate.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Protocol, runtime_checkable

from data_manifest import Manifest

from . import jaad, pie, titan
from .record import TrackSegment

ROOT_ENV = "PTINET_{}_ROOT"  # e.g. PTINET_JAAD_ROOT overrides data/JAAD

# (root, clip, frame, manifest) -> the image file of an annotated frame.
ImageFile = Callable[[Path, str, int, Manifest], Path]


@runtime_checkable
class DatasetParser(Protocol):
    """What the stages need from a dataset's parser module.

    ``image_file`` is an attribute rather than a method because it is optional:
    datasets whose ``video_path`` is a folder of images (TITAN) set it to the
    frame -> image function, datasets with videos set it to ``None``.
    """

    NAME: str
    DEFAULT_ROOT: str  # the dataset's folder under ./data/
    HOW_TO_GET: str  # one line for errors: where to download it and how to unpack it
    image_file: ImageFile | None

    def list_clips(self, root: Path) -> list[str]:
        """Clips that have annotations, sorted."""
        ...

    def annotation_files(self, root: Path, clip: str) -> list[Path]:
        """The files ``parse_clip`` reads for ``clip`` (hashed for resume)."""
        ...

    def video_path(self, root: Path, clip: str) -> Path:
        """Where the clip's video (or frame folder) would be."""
        ...

    def read_split_lists(self, root: Path) -> dict[str, dict[str, str]]:
        """The dataset's own split files as scheme -> clip -> split."""
        ...

    def parse_clip(self, root: Path, clip: str, manifest: Manifest, *,
                   all_pedestrians: bool = False) -> list[TrackSegment]:
        """All track segments of one clip; a parser may take further keyword-only options with
        defaults (TITAN's ``crossing_rule``)."""
        ...


REGISTRY: dict[str, DatasetParser] = {"jaad": jaad, "pie": pie, "titan": titan}


def parser(dataset: str) -> DatasetParser:
    """The parser module registered for ``dataset``."""
    try:
        return REGISTRY[dataset]
    except KeyError:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {', '.join(REGISTRY)}") from None


def default_root(dataset: str) -> Path:
    """``$PTINET_<DATASET>_ROOT`` when set, else the dataset's folder under ``./data/``."""
    env = os.environ.get(ROOT_ENV.format(dataset.upper()))
    return Path(env) if env else Path(parser(dataset).DEFAULT_ROOT)
