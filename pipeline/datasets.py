"""The dataset parsers behind one interface, looked up by name.

Each module (``pipeline.jaad``, ``pipeline.pie``, ``pipeline.titan``) provides:

* ``NAME``, ``DEFAULT_ROOT`` (under ``./data/``), ``HOW_TO_GET`` (one line for errors);
* ``list_clips(root) -> list[str]``: clips that have annotations, sorted;
* ``annotation_files(root, clip) -> list[Path]``: the files ``parse_clip`` reads (hashed for resume);
* ``video_path(root, clip) -> Path``: where the clip's video (or frame folder) would be;
* ``read_split_lists(root) -> dict[scheme, dict[clip, split]]``: the dataset's own split files;
* ``parse_clip(root, clip, manifest, *, all_pedestrians=False, **options) -> list[TrackSegment]``.
* optionally ``image_file(root, clip, frame, manifest) -> Path``, for datasets whose
  ``video_path`` is a folder of images (TITAN): the image of an annotated frame.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType

from data_manifest import DATASETS

ROOT_ENV = "PTINET_{}_ROOT"  # e.g. PTINET_JAAD_ROOT overrides data/JAAD


def parser(dataset: str) -> ModuleType:
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {', '.join(DATASETS)}")
    return importlib.import_module(f"pipeline.{dataset}")


def default_root(dataset: str) -> Path:
    """``$PTINET_<DATASET>_ROOT`` when set, else the dataset's folder under ``./data/``."""
    env = os.environ.get(ROOT_ENV.format(dataset.upper()))
    return Path(env) if env else Path(parser(dataset).DEFAULT_ROOT)
