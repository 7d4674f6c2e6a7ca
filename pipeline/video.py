"""Frames of a clip, decoded once and in order, resized to the shard's 240x420.

A clip's ``video_path`` (see :mod:`pipeline.datasets`) is either a video file
(JAAD, PIE: MP4) or a folder of images named by frame number (TITAN:
``images/000006.png``). :func:`iter_frames` walks either sequentially, never
seeking: in a video every frame up to the last wanted one is decoded and the
unwanted ones are dropped at once; in a folder only the wanted images are read.

Frame numbers are the annotation's: the ``f``-th decoded frame of a video
(0-based), or the image whose file stem is the integer ``f``.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable, Iterable, Iterator

import cv2
import numpy as np

from .schema import FRAME_HEIGHT, FRAME_WIDTH

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
IDENTITY_BYTES = 1 << 20  # video identity: size plus a hash of the first and last MiB


class VideoError(ValueError):
    """A clip that cannot give the frames asked of it; the message names the file and the reason."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = str(path), reason


def resize_frame(bgr: np.ndarray) -> np.ndarray:
    """A decoded BGR frame (H, W, 3) uint8 -> RGB (240, 420, 3) uint8, area-averaged."""
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f"expected a BGR frame of shape (H, W, 3), got {bgr.shape}")
    # INTER_AREA is ~5x faster for whole-number factors, so halve first while the
    # halved frame stays at least twice the target (1920x1080: 14.6 -> 3.2 ms a
    # frame; the result differs from one-step area averaging by ~0.55 grey levels).
    while bgr.shape[0] >= 4 * FRAME_HEIGHT and bgr.shape[1] >= 4 * FRAME_WIDTH:
        bgr = cv2.resize(bgr, (bgr.shape[1] // 2, bgr.shape[0] // 2), interpolation=cv2.INTER_AREA)
    small = cv2.resize(bgr, (FRAME_WIDTH, FRAME_HEIGHT), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(small, cv2.COLOR_BGR2RGB)


def _check_size(path, shape, expect_size) -> None:
    if expect_size is not None and (shape[1], shape[0]) != tuple(expect_size):
        raise VideoError(
            path, f"frames are {shape[1]}x{shape[0]} but the annotations are for {expect_size[0]}x{expect_size[1]}"
        )


def image_files(folder: Path) -> dict[int, Path]:
    """Frame number -> image file for a folder of images named by frame number (``000006.png``)."""
    out: dict[int, Path] = {}
    for p in Path(folder).iterdir():
        if p.suffix.lower() in IMAGE_SUFFIXES and p.stem.isdigit():
            out[int(p.stem)] = p
    return out


def iter_frames(
    path: Path,
    wanted: Iterable[int],
    *,
    expect_size: tuple[int, int] | None = None,
    image_of: Callable[[int], Path] | None = None,
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame_number, rgb)`` for each wanted frame in increasing order, rgb (240, 420, 3) uint8.

    ``expect_size`` (width, height) is the annotations' image size; frames of
    another size are an error, since the boxes would not fit them. For a folder
    of images, ``image_of(frame)`` names the frame's file (TITAN numbers its
    images in steps of 6: ``pipeline.titan.image_file``); without it, frame
    ``f`` is the image whose stem is the integer ``f``. Raises
    :class:`VideoError` for a missing, unreadable or too-short clip.
    """
    path = Path(path)
    frames = sorted(set(int(f) for f in wanted))
    if frames and frames[0] < 0:
        raise ValueError(f"frame numbers must be >= 0, got {frames[0]}")
    if path.is_dir():
        yield from _iter_images(path, frames, expect_size, image_of)
    else:
        yield from _iter_video(path, frames, expect_size)


def _iter_video(path: Path, frames: list[int], expect_size) -> Iterator[tuple[int, np.ndarray]]:
    if not path.exists():
        raise VideoError(path, "missing video file")
    if not frames:
        return
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise VideoError(path, "cannot open as a video (not a video file, truncated, or an unsupported codec)")
        last = frames[-1]
        todo = iter(frames)
        nxt = next(todo)
        index = 0
        while index <= last:
            if not cap.grab():  # grab() decodes the frame; retrieve() converts only those we keep
                raise VideoError(path, f"video ends after {index} frames but frame {nxt} is annotated (too short or truncated)")
            if index == nxt:
                ok, bgr = cap.retrieve()
                if not ok or bgr is None:
                    raise VideoError(path, f"frame {index} cannot be decoded")
                _check_size(path, bgr.shape, expect_size)
                yield index, resize_frame(bgr)
                nxt = next(todo, None)
            index += 1
    finally:
        cap.release()


def _iter_images(folder: Path, frames: list[int], expect_size, image_of) -> Iterator[tuple[int, np.ndarray]]:
    files = image_files(folder)
    if not files:
        raise VideoError(folder, f"no images named by frame number ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    for f in frames:
        if image_of is not None:
            p = Path(image_of(f))
            if not p.is_file():
                raise VideoError(p, f"missing image for annotated frame {f}")
        else:
            p = files.get(f)
            if p is None:
                raise VideoError(folder, f"no image for annotated frame {f} (the folder has frames {min(files)}..{max(files)})")
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise VideoError(p, "cannot read as an image")
        _check_size(p, bgr.shape, expect_size)
        yield f, resize_frame(bgr)


def clip_identity(path: Path) -> dict:
    """A cheap fingerprint of a clip for the resume hash.

    A video: its size and a SHA-256 of its first and last MiB (not its mtime,
    so copying the dataset does not redo the work, while a re-encode or a
    truncation does). A folder of images: each image's name and size.
    ``{"present": False}`` when there is nothing at ``path``.
    """
    path = Path(path)
    if path.is_dir():
        return {"present": True, "images": sorted((p.name, p.stat().st_size) for p in image_files(path).values())}
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return {"present": False}
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        h.update(fh.read(IDENTITY_BYTES))
        if size > IDENTITY_BYTES:
            fh.seek(max(IDENTITY_BYTES, size - IDENTITY_BYTES))
            h.update(fh.read(IDENTITY_BYTES))
    return {"present": True, "size": size, "sha256_ends": h.hexdigest()}
