"""Sequential frame reading from MP4 files and image folders, checked against an independent decode."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline import video
from pipeline.video import VideoError, clip_identity, iter_frames, resize_frame

SIZE = (64, 48)  # width, height


def write_mp4(path: Path, n_frames: int, size=SIZE, seed: int = 0) -> Path:
    """A short MP4 whose frames differ clearly from each other (blocky noise plus a frame-dependent level)."""
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    assert w.isOpened()
    for i in range(n_frames):
        blocks = rng.integers(0, 255, (size[1] // 8, size[0] // 8, 3), dtype=np.uint8)
        img = cv2.resize(blocks, size, interpolation=cv2.INTER_NEAREST)
        img[: size[1] // 4] = (i * 9) % 256
        w.write(img)
    w.release()
    return path


def decode_all(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        out.append(bgr)
    cap.release()
    return out


def test_resize_frame_shape_and_channel_order():
    bgr = np.zeros((48, 64, 3), np.uint8)
    bgr[..., 0] = 255  # blue in BGR
    rgb = resize_frame(bgr)
    assert rgb.shape == (240, 420, 3) and rgb.dtype == np.uint8
    assert (rgb[..., 2] == 255).all() and (rgb[..., :2] == 0).all()
    with pytest.raises(ValueError, match=r"expected a BGR frame of shape \(H, W, 3\), got \(48, 64\)"):
        resize_frame(bgr[..., 0])


def test_iter_frames_yields_only_wanted_frames_matching_an_independent_decode(tmp_path):
    path = write_mp4(tmp_path / "clip.mp4", 12)
    reference = decode_all(path)
    wanted = [7, 2, 3, 3, 9]
    got = list(iter_frames(path, wanted, expect_size=SIZE))
    assert [f for f, _ in got] == [2, 3, 7, 9]
    for f, rgb in got:
        expect = cv2.cvtColor(cv2.resize(reference[f], (420, 240), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(rgb, expect)
    assert not np.array_equal(got[0][1], got[1][1])


def test_iter_frames_decodes_once_in_order_without_seeking(tmp_path, monkeypatch):
    path = write_mp4(tmp_path / "clip.mp4", 12)
    calls = {"open": 0, "set": 0, "grab": 0, "retrieve": 0}
    real = cv2.VideoCapture

    class Counting:
        def __init__(self, *a):
            calls["open"] += 1
            self.cap = real(*a)

        def set(self, *a):
            calls["set"] += 1
            return self.cap.set(*a)

        def grab(self):
            calls["grab"] += 1
            return self.cap.grab()

        def retrieve(self):
            calls["retrieve"] += 1
            return self.cap.retrieve()

        def __getattr__(self, name):
            return getattr(self.cap, name)

    monkeypatch.setattr(video.cv2, "VideoCapture", Counting)
    assert len(list(iter_frames(path, [1, 5, 6]))) == 3
    # every frame up to the last wanted one is decoded, only the wanted ones converted, none after
    assert calls == {"open": 1, "set": 0, "grab": 7, "retrieve": 3}


def test_missing_unreadable_and_short_videos_name_the_file(tmp_path):
    with pytest.raises(VideoError, match=r"nope\.mp4: missing video file"):
        list(iter_frames(tmp_path / "nope.mp4", [0]))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(VideoError, match=r"junk\.mp4: cannot open as a video"):
        list(iter_frames(junk, [0]))
    short = write_mp4(tmp_path / "short.mp4", 5)
    with pytest.raises(VideoError, match=r"short\.mp4: video ends after 5 frames but frame 8 is annotated"):
        list(iter_frames(short, [1, 8]))
    with pytest.raises(VideoError, match=r"frames are 64x48 but the annotations are for 1920x1080"):
        list(iter_frames(short, [0], expect_size=(1920, 1080)))


def test_image_folder_reads_frames_by_number(tmp_path):
    folder = tmp_path / "clip_1" / "images"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(1)
    imgs = {}
    for f in (6, 7, 8, 12):
        imgs[f] = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"{f:06d}.png"), imgs[f])
    got = dict(iter_frames(folder, [12, 7], expect_size=SIZE))
    assert sorted(got) == [7, 12]
    np.testing.assert_array_equal(got[12], resize_frame(imgs[12]))
    with pytest.raises(VideoError, match=r"no image for annotated frame 9 \(the folder has frames 6\.\.12\)"):
        list(iter_frames(folder, [9]))
    (folder / "000013.png").write_bytes(b"broken")
    with pytest.raises(VideoError, match=r"000013\.png: cannot read as an image"):
        list(iter_frames(folder, [13]))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(VideoError, match="no images named by frame number"):
        list(iter_frames(empty, [0]))


def test_clip_identity_follows_content_not_mtime(tmp_path):
    path = write_mp4(tmp_path / "a.mp4", 4)
    first = clip_identity(path)
    assert first["present"] and first["size"] == path.stat().st_size
    path.touch()
    assert clip_identity(path) == first
    write_mp4(path, 4, seed=5)
    assert clip_identity(path) != first
    assert clip_identity(tmp_path / "absent.mp4") == {"present": False}
    folder = tmp_path / "images"
    folder.mkdir()
    cv2.imwrite(str(folder / "000001.png"), np.zeros((4, 4, 3), np.uint8))
    assert clip_identity(folder) == {"present": True, "images": [("000001.png", (folder / "000001.png").stat().st_size)]}


def test_large_frames_are_area_averaged_within_a_grey_level_of_one_step_resize():
    rng = np.random.default_rng(0)
    bgr = cv2.GaussianBlur(rng.integers(0, 255, (1080, 1920, 3), dtype=np.uint8), (7, 7), 2)
    one_step = cv2.cvtColor(cv2.resize(bgr, (420, 240), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
    diff = np.abs(resize_frame(bgr).astype(int) - one_step.astype(int))
    assert diff.mean() < 1.0 and diff.max() <= 8
