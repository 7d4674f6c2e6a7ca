"""Safe XML reading shared by the JAAD and PIE parsers.

Annotation files may come from anywhere, so they are parsed with defusedxml:
entity-expansion bombs and external entities are refused, and a file above
``MAX_XML_BYTES`` is refused before it is read.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import defusedxml.ElementTree as SafeET
from defusedxml import DefusedXmlException

from .record import AnnotationError

MAX_XML_BYTES = 256 * 1024 * 1024  # the largest real JAAD/PIE file is well under this
INT32_LIMIT = 2**31  # frame numbers are stored as int32


def read_xml(path: Path, *, max_bytes: int = MAX_XML_BYTES) -> ET.Element:
    """Parse ``path`` and return its root element, or raise :class:`AnnotationError`."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise AnnotationError(path, "missing annotation file") from None
    except OSError as e:
        raise AnnotationError(path, f"cannot read: {e.strerror}") from None
    if size > max_bytes:
        raise AnnotationError(path, f"file is {size} bytes, above the {max_bytes}-byte limit for annotation XML")
    try:
        return SafeET.parse(path, forbid_dtd=True).getroot()
    except DefusedXmlException as e:
        raise AnnotationError(path, f"refused unsafe XML ({type(e).__name__})") from None
    except ET.ParseError as e:
        raise AnnotationError(path, f"malformed XML: {e}") from None
    except LookupError as e:  # an encoding declaration that Python does not know
        raise AnnotationError(path, f"cannot parse: {e}") from None
    except (OSError, UnicodeError, ValueError) as e:
        raise AnnotationError(path, f"cannot parse: {e}") from None


def finite_float(path: Path, raw: str, what: str, where: str) -> float:
    """``raw`` as a finite float, or an :class:`AnnotationError` naming ``where`` and ``what``."""
    try:
        value = float(raw)
    except ValueError:
        raise AnnotationError(path, f"{where}: {what} is not a number: {raw!r}") from None
    if not math.isfinite(value):
        raise AnnotationError(path, f"{where}: {what} is not finite: {raw!r}")
    return value


def attr_float(path: Path, elem: ET.Element, name: str, where: str) -> float:
    """A finite float attribute of ``elem``, or an :class:`AnnotationError` naming ``where``."""
    raw = elem.get(name)
    if raw is None:
        raise AnnotationError(path, f"{where}: missing attribute {name!r}")
    return finite_float(path, raw, f"attribute {name!r}", where)


def attr_int(path: Path, elem: ET.Element, name: str, where: str) -> int:
    raw = elem.get(name)
    if raw is None:
        raise AnnotationError(path, f"{where}: missing attribute {name!r}")
    try:
        value = int(raw)
    except ValueError:
        raise AnnotationError(path, f"{where}: attribute {name!r} is not an integer: {raw!r}") from None
    if not -INT32_LIMIT <= value < INT32_LIMIT:
        raise AnnotationError(path, f"{where}: attribute {name!r} is out of range: {raw!r} (need |value| < 2**31)")
    return value


def check_box(path: Path, box: list[float], where: str) -> None:
    x1, y1, x2, y2 = box
    if not (x2 > x1 and y2 > y1):
        raise AnnotationError(path, f"{where}: box {box} is empty or inverted (need x2 > x1 and y2 > y1)")
    if max(abs(v) for v in box) > 1e5:
        raise AnnotationError(path, f"{where}: box {box} is implausibly far outside the image")


def box_attributes(box: ET.Element) -> dict[str, str]:
    """A CVAT ``<box>``'s child ``<attribute name=...>`` elements as name -> stripped text."""
    return {a.get("name"): (a.text or "").strip() for a in box.iter("attribute")}


def cvat_boxes(path: Path, track: ET.Element, n_frames: int):
    """Yield ``(ped_id, frame, attrs, xyxy, where, box)`` for each box of a CVAT ``<track>``.

    Checks what JAAD's and PIE's dumps share: every box has an integer frame and
    an ``id`` attribute that stays the same along the track; a box that is a box
    lies in the clip's ``n_frames`` and has finite, non-inverted corners. Boxes
    with ``outside="1"`` are gaps and are not yielded (segments are cut there).
    """
    label = track.get("label")
    track_id = None
    for box in track.iter("box"):
        f = attr_int(path, box, "frame", f"{label} box")
        attrs = box_attributes(box)
        pid = attrs.get("id")
        if not pid:
            raise AnnotationError(path, f"frame {f}: {label} box without an id attribute")
        if track_id is None:
            track_id = pid
        elif pid != track_id:
            raise AnnotationError(path, f"frame {f}: track {track_id!r} changes id to {pid!r}")
        if box.get("outside", "0") == "1":
            continue
        where = f"track {pid!r} frame {f}"
        if not 0 <= f < n_frames:
            raise AnnotationError(path, f"{where}: frame outside the clip's {n_frames} frames")
        xyxy = [attr_float(path, box, k, where) for k in ("xtl", "ytl", "xbr", "ybr")]
        check_box(path, xyxy, where)
        yield pid, f, attrs, xyxy, where, box
