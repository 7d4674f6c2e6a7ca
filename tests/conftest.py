"""Shared fixtures: the real annotations from ../shared, unpacked once per session."""
from __future__ import annotations

import os
import tarfile
import zipfile
from pathlib import Path

import pytest

# Two cores are shared by the whole suite: torch (imported later by the test
# modules, and by the CLI subprocesses they start) uses one thread unless a
# test or the trainer's `--threads` asks for more.
os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("PTINET_SHARED", REPO.parent / "shared"))
JAAD_TAR = SHARED / "data" / "jaad" / "JAAD-annotations.tar.xz"
PIE_ZIP = SHARED / "data" / "pie" / "annotations_attributes.zip"


@pytest.fixture(scope="session")
def jaad_root(tmp_path_factory) -> Path:
    """The real JAAD annotations (no videos), unpacked into a temporary folder."""
    if not JAAD_TAR.exists():
        pytest.skip(f"real JAAD annotations not found at {JAAD_TAR} (../shared is absent)")
    dest = tmp_path_factory.mktemp("jaad_real")
    with tarfile.open(JAAD_TAR, "r:xz") as tar:
        tar.extractall(dest, filter="data")
    return dest / "JAAD"


@pytest.fixture(scope="session")
def jaad_all_segments(jaad_root) -> list:
    """Every pedestrian's track segments of the real JAAD annotations, bystanders too (parsed once)."""
    import data_manifest
    from pipeline import jaad

    m = data_manifest.load("jaad")
    return [s for clip in jaad.list_clips(jaad_root) for s in jaad.parse_clip(jaad_root, clip, m, all_pedestrians=True)]


@pytest.fixture(scope="session")
def jaad_all_tracks(jaad_all_segments) -> list:
    """:data:`jaad_all_segments` as the tracks ``read_tracks`` gives from their shards, without writing any:
    each with a header of a shard that is never opened (annotations only)."""
    from pipeline.shard_index import ShardHeader, ShardTrack

    return [ShardTrack(ShardHeader(path=Path(f"{s.key}.h5"), dataset=s.dataset, clip=s.clip, ped_id=s.ped_id,
                                   behavioural=s.behavioural, fps=s.fps, image_size=s.image_size, n_frames=len(s),
                                   splits=s.splits, has_frames=False, flow_signature=None, has_checksum=False), s)
            for s in jaad_all_segments]


@pytest.fixture(scope="session")
def pie_attributes_root(tmp_path_factory) -> Path:
    """The real PIE attribute files, unpacked: ROOT/annotations_attributes/setXX/..."""
    if not PIE_ZIP.exists():
        pytest.skip(f"real PIE attributes not found at {PIE_ZIP} (../shared is absent)")
    dest = tmp_path_factory.mktemp("pie_real")
    with zipfile.ZipFile(PIE_ZIP) as z:
        z.extractall(dest)
    return dest


# The fault, disk-full and concurrency tests share one scenario of each stage
# (tests/faultkit.py), built once per session by faultkit.shared.
@pytest.fixture(scope="module")
def extract_scn(tmp_path_factory):
    from faultkit import ExtractScenario, shared

    return shared(ExtractScenario, tmp_path_factory)


@pytest.fixture(scope="module")
def flow_scn(tmp_path_factory):
    from faultkit import FlowScenario, shared

    return shared(FlowScenario, tmp_path_factory)


@pytest.fixture(scope="module")
def train_scn(tmp_path_factory):
    from faultkit import TrainScenario, shared

    return shared(TrainScenario, tmp_path_factory)


@pytest.fixture(scope="session")
def jaad_test_clip(jaad_root, tmp_path_factory) -> tuple[str, Path]:
    """One real JAAD test clip (``video_0071``: frames 0-329, 7 segments, pedestrian 0_71_367's broken
    by a gap at 14-111) as annotation-only shards, bystanders included: (clip, shard folder)."""
    from pipeline.extract import ExtractConfig, run_extract

    clip, out = "video_0071", tmp_path_factory.mktemp("jaad_clip") / "shards"
    result = run_extract(ExtractConfig(dataset="jaad", root=jaad_root, out=out, clips=(clip,), all_pedestrians=True,
                                       frames=False, verbose=False))
    assert result.ok
    return clip, out
