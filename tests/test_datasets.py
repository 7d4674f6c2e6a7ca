"""The parser registry: every dataset of the manifest has a module that satisfies DatasetParser."""
import inspect
import types
from pathlib import Path
from typing import get_type_hints

import pytest

import data_manifest
from pipeline import datasets, jaad, pie, titan
from pipeline.record import TrackSegment


def test_registry_keys_are_the_manifest_datasets():
    assert tuple(datasets.REGISTRY) == data_manifest.DATASETS
    assert datasets.REGISTRY == {"jaad": jaad, "pie": pie, "titan": titan}


@pytest.mark.parametrize("name", data_manifest.DATASETS)
def test_each_parser_satisfies_the_protocol(name):
    module = datasets.parser(name)
    assert isinstance(module, datasets.DatasetParser)
    assert module.NAME == name
    assert module.DEFAULT_ROOT == f"data/{name.upper()}"
    assert isinstance(module.HOW_TO_GET, str) and module.HOW_TO_GET
    assert module.image_file is None or callable(module.image_file)


def test_only_titan_has_image_folders():
    assert titan.image_file is not None
    assert jaad.image_file is None and pie.image_file is None


def test_a_module_lacking_a_member_is_not_a_parser():
    partial = types.ModuleType("partial")
    for member in ("NAME", "DEFAULT_ROOT", "HOW_TO_GET", "image_file", "list_clips", "annotation_files",
                   "video_path", "read_split_lists"):
        setattr(partial, member, getattr(jaad, member))
    assert not isinstance(partial, datasets.DatasetParser)
    partial.parse_clip = jaad.parse_clip
    assert isinstance(partial, datasets.DatasetParser)


@pytest.mark.parametrize("name", data_manifest.DATASETS)
def test_parse_clip_signature(name):
    params = list(inspect.signature(datasets.parser(name).parse_clip).parameters.values())
    positional = [p for p in params if p.kind is p.POSITIONAL_OR_KEYWORD]
    assert [p.name for p in positional] == ["root", "clip", "manifest"]
    assert all(p.default is p.empty for p in positional)
    keyword = {p.name: p for p in params if p.kind is p.KEYWORD_ONLY}
    assert keyword["all_pedestrians"].default is False
    # extract passes only all_pedestrians and the options a run names, so every other option needs a default
    assert all(p.default is not p.empty for p in keyword.values())
    assert not [p for p in params if p.kind in (p.VAR_POSITIONAL, p.POSITIONAL_ONLY)]
    assert get_type_hints(datasets.parser(name).parse_clip)["return"] == list[TrackSegment]


@pytest.mark.parametrize("name", data_manifest.DATASETS)
def test_interface_functions_take_the_documented_arguments(name):
    module = datasets.parser(name)
    expected = {"list_clips": ["root"], "annotation_files": ["root", "clip"], "video_path": ["root", "clip"],
                "read_split_lists": ["root"]}
    for fn, args in expected.items():
        assert list(inspect.signature(getattr(module, fn)).parameters) == args, f"{name}.{fn}"
    if module.image_file is not None:
        assert list(inspect.signature(module.image_file).parameters) == ["root", "clip", "frame", "manifest"]


def test_unknown_dataset_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("PTINET_KITTI_ROOT", raising=False)
    with pytest.raises(ValueError, match=r"^unknown dataset 'kitti'; expected one of jaad, pie, titan$"):
        datasets.parser("kitti")
    with pytest.raises(ValueError, match="unknown dataset 'kitti'"):
        datasets.default_root("kitti")


def test_default_root_and_its_environment_override(monkeypatch, tmp_path):
    monkeypatch.delenv("PTINET_PIE_ROOT", raising=False)
    assert datasets.default_root("pie") == Path("data/PIE")
    monkeypatch.setenv("PTINET_PIE_ROOT", str(tmp_path))
    assert datasets.default_root("pie") == tmp_path
