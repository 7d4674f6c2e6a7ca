"""Tiny annotation files in the real CVAT / JAAD formats (docs/DATASETS.md), written in code.

``cvat_xml`` writes the CVAT dump that JAAD's and PIE's spatial files share, one
``<box>`` per line so that a test can break one frame with a text edit
(:func:`edit_line`). ``write_jaad_clip`` writes all five JAAD kinds for one clip.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

JAAD_BEHAVIOUR = {"action": "walking", "look": "looking", "nod": "__undefined__",
                  "hand_gesture": "__undefined__", "reaction": "__undefined__"}
APPEARANCE_FLAGS = (
    "pose_front pose_back pose_left pose_right clothes_below_knee clothes_upper_light clothes_upper_dark "
    "clothes_lower_light clothes_lower_dark backpack bag_hand bag_elbow bag_shoulder bag_left_side "
    "bag_right_side cap hood sunglasses umbrella phone baby object stroller_cart bicycle_motorcycle"
).split()


@dataclass
class Box:
    frame: int
    xyxy: tuple[float, float, float, float]
    attrs: dict[str, str] = field(default_factory=dict)
    outside: int = 0
    occluded: int = 0


@dataclass
class Track:
    label: str
    boxes: list[Box]


def ped_boxes(frames, attrs_of, *, x0: float = 100.0) -> list[Box]:
    """Boxes moving right by 2 px a frame; ``attrs_of(frame)`` gives each box's attributes."""
    x0 = float(x0)
    return [Box(f, (x0 + 2 * f, 400.0, x0 + 2 * f + 50, 520.0), attrs_of(f)) for f in frames]


def cvat_xml(*, name: str, n_frames: int, tracks: list[Track], size=(1920, 1080), video_attributes=None) -> str:
    va = "".join(f"<{k}>{escape(v)}</{k}>" for k, v in (video_attributes or {}).items())
    lines = [
        "<annotations><version>1.1</version><meta><task>"
        f"<id>1</id><name>{escape(name)}</name><size>{n_frames}</size><mode>interpolation</mode>"
        f"<original_size><width>{size[0]}</width><height>{size[1]}</height></original_size>"
        f"<video_attributes>{va}</video_attributes></task></meta>"
    ]
    for tr in tracks:
        lines.append(f"<track label={quoteattr(tr.label)}>")
        for b in tr.boxes:
            x1, y1, x2, y2 = b.xyxy
            attrs = "".join(f"<attribute name={quoteattr(k)}>{escape(v)}</attribute>" for k, v in b.attrs.items())
            lines.append(
                f'<box frame="{b.frame}" keyframe="1" occluded="{b.occluded}" outside="{b.outside}" '
                f'xbr="{x2}" xtl="{x1}" ybr="{y2}" ytl="{y1}">{attrs}</box>'
            )
        lines.append("</track>")
    lines.append("</annotations>")
    return "\n".join(lines) + "\n"


def edit_line(path: Path, contains: str, old: str, new: str) -> None:
    """Replace ``old`` by ``new`` in the first line of ``path`` that contains ``contains``."""
    lines = Path(path).read_text(encoding="utf-8").split("\n")
    for i, line in enumerate(lines):
        if contains in line and old in line:
            lines[i] = line.replace(old, new, 1)
            Path(path).write_text("\n".join(lines), encoding="utf-8")
            return
    raise AssertionError(f"no line of {path} contains both {contains!r} and {old!r}")


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def write_jaad_clip(root: Path, clip: str = "video_0001", *, n_frames: int = 30) -> dict[str, Path]:
    """One JAAD clip: behavioural pedestrian ``0_1_1b`` (frames 0-19, crossing from 10),
    bystander ``0_1_2`` (frames 0-9) and per-frame traffic, vehicle and appearance rows.
    Returns kind (the annotation folder name) -> path."""
    root = Path(root)

    def beh(f):
        return {"id": "0_1_1b", "old_id": "pedestrian1", **JAAD_BEHAVIOUR,
                "cross": "crossing" if f >= 10 else "not-crossing", "occlusion": "none"}

    tracks = [
        Track("pedestrian", ped_boxes(range(20), beh)),
        Track("ped", ped_boxes(range(10), lambda f: {"id": "0_1_2", "old_id": "ped1", "occlusion": "part"}, x0=900)),
    ]
    va = {"time_of_day": "daytime", "weather": "clear", "location": "street"}
    out = {"annotations": _write(root / "annotations" / f"{clip}.xml",
                                 cvat_xml(name=clip, n_frames=n_frames, tracks=tracks, video_attributes=va))}
    out["annotations_attributes"] = _write(
        root / "annotations_attributes" / f"{clip}_attributes.xml",
        '<ped_attributes><pedestrian age="adult" crossing="1" crossing_point="10" decision_point="8" designated="ND" '
        'gender="female" group_size="1" id="0_1_1b" intersection="yes" motion_direction="LAT" num_lanes="2" '
        'old_id="pedestrian1" signalized="NS" traffic_direction="TW" /></ped_attributes>\n',
    )
    frames = "\n".join(
        f'<frame id="{f}" ped_crossing="1" ped_sign="0" stop_sign="0" traffic_light="n/a" />' for f in range(n_frames)
    )
    out["annotations_traffic"] = _write(root / "annotations_traffic" / f"{clip}_traffic.xml",
                                        f"<traffic_scene><road_type>street</road_type>\n{frames}\n</traffic_scene>\n")
    frames = "\n".join(f'<frame action="moving_slow" id="{f}" />' for f in range(n_frames))
    out["annotations_vehicle"] = _write(root / "annotations_vehicle" / f"{clip}_vehicle.xml",
                                        f"<vehicle_info>\n{frames}\n</vehicle_info>\n")
    flags = " ".join(f'{k}="0"' for k in APPEARANCE_FLAGS)
    boxes = "\n".join(f'<box frame="{f}" {flags} />' for f in range(20))
    out["annotations_appearance"] = _write(
        root / "annotations_appearance" / f"{clip}_appearance.xml",
        f'<pedestrian_appearance><track id="0_1_1b" label="pedestrian" old_id="pedestrian1">\n{boxes}\n'
        "</track></pedestrian_appearance>\n",
    )
    return out
