"""Per-dataset facts: vocabularies, feature layouts, splits, fps and sizes.

Each dataset has one versioned JSON file beside this module (``jaad.json``,
``pie.json``, ``titan.json``). Everything downstream (parsers, shards, model
input sizes) takes its label vocabularies and column order from here, so a
vocabulary change is one edit plus a version bump.

A *column* is one annotated quantity. Categorical columns are stored as the
index of the value in the column's vocabulary (``-1`` = unknown, e.g. a
bystander who has no behaviour annotation); numeric columns as their value
(``NaN`` = unknown). The model expands categorical columns to one-hot vectors,
so a group's input width is the sum of its columns' widths.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources

DATASETS = ("jaad", "pie", "titan")
GROUPS = ("behaviour", "scene", "ego", "attributes", "appearance")
SPLITS = ("train", "val", "test")
UNKNOWN_CODE = -1


class UnknownLabel(ValueError):
    """A label value that the column's vocabulary does not contain."""

    def __init__(self, column: str, value: str, allowed: tuple[str, ...]):
        super().__init__(f"unknown value {value!r} for {column!r} (allowed: {', '.join(allowed)})")
        self.column, self.value, self.allowed = column, value, allowed


@dataclass(frozen=True)
class Column:
    """One annotated quantity: categorical when ``vocab`` is set, else numeric."""

    name: str
    vocab: tuple[str, ...] | None = None
    aliases: dict[str, str] = field(default_factory=dict, hash=False, compare=False)

    @property
    def categorical(self) -> bool:
        return self.vocab is not None

    @property
    def width(self) -> int:
        """Number of model inputs this column expands to (one-hot for categorical)."""
        return len(self.vocab) if self.vocab is not None else 1

    def encode(self, value: str | None) -> float:
        """Code of a raw annotation string; ``None`` means unknown."""
        if value is None:
            return float(UNKNOWN_CODE) if self.categorical else math.nan
        if self.vocab is None:
            return float(value)
        value = self.aliases.get(value, value)
        try:
            return float(self.vocab.index(value))
        except ValueError:
            raise UnknownLabel(self.name, value, self.vocab) from None

    def decode(self, code: float) -> str | float | None:
        if self.vocab is None:
            return None if math.isnan(code) else code
        return None if code < 0 else self.vocab[int(code)]


@dataclass(frozen=True)
class SplitScheme:
    """How clips are assigned to train/val/test.

    ``kind`` is one of
      * ``lists``: explicit clip lists (``members`` maps split -> clips);
      * ``sets``: PIE-style, a clip belongs to the split listing its set;
      * ``fraction``: the sorted clip list cut at ``int(r * N)`` (``fractions``);
      * ``files``: read from the dataset's own split files (TITAN);
      * ``folds``: cross-validation inside a ``lists`` scheme (``base``): its test clips stay test, and its
        train and val clips, sorted, are dealt in turn into ``folds`` folds; fold ``fold`` is val and the
        others train. Dealt in turn, not cut in blocks, as the default split interleaves its clips.
    """

    name: str
    kind: str
    members: dict[str, tuple[str, ...]] = field(default_factory=dict, hash=False, compare=False)
    fractions: tuple[float, ...] = ()
    files: dict[str, str] = field(default_factory=dict, hash=False, compare=False)
    note: str = ""
    base: str = ""
    folds: int = 0
    fold: int = 0


@dataclass(frozen=True)
class Manifest:
    dataset: str
    version: int
    fps: float
    image_size: tuple[int, int]  # (width, height) of most clips; each clip's own size is parsed
    clips: tuple[str, ...]
    groups: dict[str, tuple[Column, ...]] = field(hash=False, compare=False)
    split_schemes: dict[str, SplitScheme] = field(hash=False, compare=False)
    crossing: dict = field(hash=False, compare=False)
    occlusion: Column = Column("occlusion", ("none", "part", "full"))
    facts: dict = field(default_factory=dict, hash=False, compare=False)

    def group(self, name: str) -> tuple[Column, ...]:
        if name not in GROUPS:
            raise ValueError(f"unknown feature group {name!r}; expected one of {GROUPS}")
        return self.groups.get(name, ())

    def column(self, group: str, name: str) -> Column:
        for col in self.group(group):
            if col.name == name:
                return col
        raise KeyError(f"{self.dataset}: no column {name!r} in group {group!r}")

    def width(self, group: str) -> int:
        """Model input width of a feature group (0 when the dataset lacks it)."""
        return sum(c.width for c in self.group(group))

    def column_names(self, group: str) -> tuple[str, ...]:
        return tuple(c.name for c in self.group(group))

    def split_of(self, clip: str, scheme: str, listed: dict[str, str] | None = None) -> str:
        """Split (``train``/``val``/``test``/``none``) of ``clip`` under ``scheme``.

        ``listed`` maps clip -> split for schemes of kind ``files``, as read from
        the dataset's own split files by its parser.
        """
        try:
            s = self.split_schemes[scheme]
        except KeyError:
            raise ValueError(
                f"{self.dataset}: unknown split scheme {scheme!r}; expected one of {sorted(self.split_schemes)}"
            ) from None
        if s.kind == "lists":
            for split, clips in s.members.items():
                if clip in clips:
                    return split
            return "none"
        if s.kind == "sets":
            set_id = clip.split("/")[0]
            for split, sets in s.members.items():
                if set_id in sets:
                    return split
            return "none"
        if s.kind == "fraction":
            ordered = sorted(self.clips)
            if clip not in ordered:
                return "none"
            i, n = ordered.index(clip), len(ordered)
            # round() guards 0.7 + 0.2 + 0.1 == 0.9999...; the cut is int(r * N).
            edges = [int(round(sum(s.fractions[: k + 1]), 9) * n) for k in range(len(s.fractions))]
            for split, edge in zip(SPLITS, edges):
                if i < edge:
                    return split
            return "none"
        if s.kind == "files":
            return (listed or {}).get(clip, "none")
        if s.kind == "folds":
            base = self.split_schemes[s.base]
            if clip in base.members.get("test", ()):
                return "test"
            pool = sorted(set(base.members.get("train", ())) | set(base.members.get("val", ())))
            if clip not in pool:
                return "none"
            return "val" if pool.index(clip) % s.folds == s.fold else "train"
        raise ValueError(f"{self.dataset}: split scheme {scheme!r} has unknown kind {s.kind!r}")


def _columns(spec: dict, aliases: dict) -> tuple[Column, ...]:
    cols = []
    for name, vocab in spec.items():
        cols.append(Column(name, None if vocab == "numeric" else tuple(vocab), dict(aliases.get(name, {}))))
    return tuple(cols)


def load(dataset: str) -> Manifest:
    """Load ``data_manifest/<dataset>.json``."""
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {', '.join(DATASETS)}")
    path = resources.files(__name__) / f"{dataset}.json"
    raw = json.loads(path.read_text(encoding="utf-8"))
    aliases = raw.get("aliases", {})
    schemes = {}
    for name, s in raw["split_schemes"].items():
        schemes[name] = SplitScheme(
            name=name,
            kind=s["kind"],
            members={k: tuple(v) for k, v in s.get("members", {}).items()},
            fractions=tuple(s.get("fractions", ())),
            files=dict(s.get("files", {})),
            note=s.get("note", ""),
            base=s.get("base", ""),
            folds=int(s.get("folds", 0)),
            fold=int(s.get("fold", 0)),
        )
    for name, s in schemes.items():
        base = schemes.get(s.base)
        if s.kind == "folds" and (base is None or base.kind != "lists" or not 0 <= s.fold < s.folds or s.folds < 2):
            raise ValueError(f"{path}: split scheme {name!r}: a folds scheme needs a lists scheme as base, folds >= 2 "
                             f"and 0 <= fold < folds; got base {s.base!r}, folds {s.folds}, fold {s.fold}")
    return Manifest(
        dataset=raw["dataset"],
        version=int(raw["version"]),
        fps=float(raw["fps"]),
        image_size=tuple(raw["image_size"]),
        clips=tuple(raw.get("clips", ())),
        groups={g: _columns(raw["groups"].get(g, {}), aliases) for g in GROUPS},
        split_schemes=schemes,
        crossing=raw["crossing"],
        occlusion=Column("occlusion", tuple(raw["occlusion"])),
        facts=raw.get("facts", {}),
    )
