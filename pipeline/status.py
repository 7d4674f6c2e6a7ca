"""What the stages have done in an output folder, and whether its shards are sound.

:func:`stage_status` reads every stage's resume records (each folder under
``<out>/.ptinet/``) and every shard's header; :func:`verify_shards` checks
every shard's content against its checksum. Neither writes anything.
"""
from __future__ import annotations

import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from .resume import STATE_DIR, ResumeLog
from .schema import ShardError, list_shards, verify_shard
from .shard_index import index_shards

SPLIT_SCHEME = "default"


# Why an extract clip can be done without a shard: the parser found no track of the kinds extracted.
NO_SHARD_REASON = ("its annotations hold no pedestrian track of the kinds extracted (behavioural pedestrians; "
                   "bystanders too with --all-pedestrians)")


def _stage(out: Path, name: str, known: set[str]) -> dict:
    records = ResumeLog(out, name).records()
    done = sorted(r.unit for r in records if r.status == "done")
    failed = {r.unit: r.error for r in records if r.status == "failed"}
    pending = {r.unit for r in records if r.status not in ("done", "failed")}
    pending |= known - set(done) - set(failed)
    st = {"done": done, "failed": dict(sorted(failed.items())), "pending": sorted(pending)}
    if name == "extract":  # done clips that wrote nothing, so that the split table's clips add up
        st["no_shard"] = {r.unit: r.info.get("no_shard_reason", NO_SHARD_REASON)
                          for r in sorted(records, key=lambda r: r.unit) if r.status == "done" and not r.outputs}
    return st


def _split_counts(out: Path) -> tuple[dict, list[str]]:
    """dataset -> split (default scheme) -> counts, read from the shards' headers; and unreadable shards."""
    acc: dict = defaultdict(lambda: defaultdict(lambda: {"clips": set(), "pedestrians": set(), "segments": 0,
                                                          "frames": 0, "frames_stored": 0}))
    index = index_shards(out, skip_unreadable=True)
    unreadable = [f"{path.relative_to(out)}: {reason}" for path, reason in index.unreadable]
    for h in index:
        c = acc[h.dataset][h.splits.get(SPLIT_SCHEME, "none")]
        c["clips"].add(h.clip)
        c["pedestrians"].add((h.clip, h.ped_id))
        c["segments"] += 1
        c["frames"] += h.n_frames
        c["frames_stored"] += h.n_frames if h.has_frames else 0  # frames are stored for the whole segment or not at all
    splits = {
        d: {s: {**c, "clips": len(c["clips"]), "pedestrians": len(c["pedestrians"])} for s, c in sorted(by.items())}
        for d, by in sorted(acc.items())
    }
    return splits, unreadable


def stage_status_records(out: Path) -> dict:
    """Per stage with resume records in ``out``: ``done``, ``failed``, ``pending`` (and extract's
    ``no_shard``), as :func:`stage_status` gives them, without reading the shards."""
    out = Path(out)
    state = out / STATE_DIR
    stage_dirs = sorted(p.name for p in state.iterdir() if p.is_dir()) if state.is_dir() else []
    known = {r.unit for r in ResumeLog(out, "extract").records()} if "extract" in stage_dirs else set()
    return {name: _stage(out, name, known if name != "extract" else set()) for name in stage_dirs}


def stage_status(out: Path) -> dict:
    """Per stage: ``done`` units, ``failed`` (unit -> error), ``pending`` (being or to be redone, or
    clips the extract records know that this stage has not done), and for extract ``no_shard``
    (done clips that gave no shard -> why; the split counts' clips plus these are the done ones); per dataset and split of the
    default scheme: ``clips``, ``pedestrians``, ``segments``, ``frames`` (annotated) and
    ``frames_stored``; ``shards``: how many; ``unreadable``: shards whose header cannot be read."""
    out = Path(out)
    stages = stage_status_records(out)
    splits, unreadable = _split_counts(out)
    shards = sum(c["segments"] for by in splits.values() for c in by.values())
    return {"out": str(out), "stages": stages, "splits": splits, "shards": shards, "unreadable": unreadable}


def format_status(status: dict) -> str:
    """``stage_status`` as text for people."""
    lines = [f"{status['out']}: {status['shards']} shards"]
    if not status["stages"]:
        lines.append(f"  no stage has run here (no {STATE_DIR}/ records)")
    for name, st in status["stages"].items():
        empty = st.get("no_shard", {})
        done = f"{len(st['done'])} done" + (f" ({len(st['done']) - len(empty)} with shards, {len(empty)} with no shard)"
                                             if empty else "")
        lines.append(f"stage {name}: {done}, {len(st['failed'])} failed, {len(st['pending'])} pending")
        for reason in sorted(set(empty.values())):
            units = [u for u, r in empty.items() if r == reason]
            shown = ", ".join(units[:10]) + (" ..." if len(units) > 10 else "")
            lines.append(f"  no shard ({len(units)}): {shown}: {reason}")
        lines += [f"  failed {u}: {err}" for u, err in st["failed"].items()]
        if st["pending"]:
            shown = ", ".join(st["pending"][:10]) + (" ..." if len(st["pending"]) > 10 else "")
            lines.append(f"  pending: {shown}")
    for dataset, by in status["splits"].items():
        lines.append(f"{dataset} ({SPLIT_SCHEME} split)    clips  pedestrians  segments    frames  frames stored")
        for split, c in [*by.items(), ("total", {k: sum(c[k] for c in by.values()) for k in next(iter(by.values()))})]:
            lines.append(f"  {split:<20} {c['clips']:>6} {c['pedestrians']:>12} {c['segments']:>9} "
                         f"{c['frames']:>9} {c['frames_stored']:>14}")
    lines += [f"unreadable shard {u}" for u in status["unreadable"]]
    return "\n".join(lines)


def track_table(out: Path, *, scheme: str = SPLIT_SCHEME) -> list[dict]:
    """One row per shard (a pedestrian's segment): ``clip``, ``ped_id``, ``segment``, ``first_frame`` and
    ``last_frame`` (annotated, inclusive), ``split`` of ``scheme`` and ``behavioural``: the rows a
    ``ptinet predict --windows`` file may name (its ``current_frame`` within a segment, after enough
    history). Sorted by clip, pedestrian and first frame. Reads each shard's frame numbers alone."""
    import h5py

    rows = []
    for h in index_shards(out):
        with h5py.File(h.path, "r") as f:
            frames = f["frame_numbers"]
            first, last = (int(frames[0]), int(frames[-1])) if len(frames) else (-1, -1)
            segment = int(f.attrs.get("segment", 0))
        rows.append({"clip": h.clip, "ped_id": h.ped_id, "segment": segment, "first_frame": first, "last_frame": last,
                     "split": h.splits.get(scheme, "none"), "behavioural": h.behavioural})
    return sorted(rows, key=lambda r: (r["clip"], r["ped_id"], r["first_frame"]))


def format_tracks(rows: list[dict], *, scheme: str = SPLIT_SCHEME) -> str:
    """:func:`track_table` as aligned text for people."""
    head = f"{'clip':<12} {'ped_id':<16} {'frames':>13}  {scheme + ' split':<14} behavioural"
    lines = [head] + [f"{r['clip']:<12} {r['ped_id']:<16} {r['first_frame']:>6}-{r['last_frame']:<6}  "
                      f"{r['split']:<14} {'yes' if r['behavioural'] else 'no'}" for r in rows]
    return "\n".join(lines)


@dataclass(frozen=True)
class VerifyReport:
    """``checked`` shards; ``bad`` holds (path relative to the folder, reason) for each that fails;
    ``unfinished`` maps a stage to its clips not done (``pending``: an interrupted or running run left
    them; ``failed``: clip -> error), from the stages' resume records: shards that were never
    written cannot fail a checksum, so a folder is sound only when nothing is unfinished either."""

    out: Path
    checked: int
    bad: tuple[tuple[str, str], ...]
    unfinished: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.bad and not self.unfinished

    def summary(self) -> str:
        head = f"{self.out}: {self.checked} shards checked, {len(self.bad)} bad"
        lines = [head] + [f"  bad {p}: {why}" for p, why in self.bad]
        for stage, st in self.unfinished.items():
            pending, failed = st["pending"], st["failed"]
            shown = ", ".join([*pending, *failed][:10]) + (" ..." if len(pending) + len(failed) > 10 else "")
            lines.append(f"stage {stage} is not finished: {len(pending)} clips pending, {len(failed)} failed ({shown}); "
                         f"their shards are missing or stale. Rerun the same `ptinet-prep {stage}` command to "
                         "finish them (`ptinet-prep status` shows the errors)")
        return "\n".join(lines)


def verify_shards(out: Path, *, progress: bool = True) -> VerifyReport:
    """Check every shard under ``out`` with :func:`pipeline.schema.verify_shard` (opens, complete, checksum)."""
    out = Path(out)
    if not out.is_dir():
        raise FileNotFoundError(f"{out}: no such folder (expected the output of `ptinet-prep extract`)")
    shards = list_shards(out)
    if not shards:
        raise FileNotFoundError(f"{out}: no shards (*.h5) to verify; `ptinet-prep extract --out {out}` writes them")
    bad = []
    for path in tqdm(shards, desc="verify", unit="shard", disable=not progress, file=sys.stderr):
        try:
            verify_shard(path)
        except ShardError as e:
            bad.append((path.relative_to(out).as_posix(), e.reason))
    stages = stage_status_records(out)
    unfinished = {name: st for name, st in stages.items() if st["pending"] or st["failed"]}
    return VerifyReport(out=out, checked=len(shards), bad=tuple(bad), unfinished=unfinished)
