"""The evaluate stage: a checkpoint and the baselines, scored on one protocol's windows.

Entry point :func:`run_evaluate` takes an :class:`EvaluateConfig` and returns
an :class:`EvaluationResult` (see :mod:`model.evaluation.report` for JSON and Markdown).
Every method is scored on the same windows of the chosen split, each metric
pooled over the whole split (:mod:`model.evaluation.metrics`). Every run also audits the
splits (train, val and test share no clip, read from the shards' ``splits``
attribute for the chosen scheme) and reports the windows already crossing
during their observation.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

import data_manifest
from data_manifest import GROUPS, SPLITS, UNKNOWN_CODE
from pipeline.device import model_device, resolve_device, set_threads
from pipeline.resume import sha256_file
from pipeline.shard_index import ShardIndex, ShardTrack, index_shards, read_tracks

from . import baselines as B
from . import metrics as M
from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.infer import predict_windows
from model.windows.protocols import DEFAULT_SPLIT_SCHEME, WindowSet, get_protocol, window_sets
from model.windows.cut import Windows


class LeakageError(ValueError):
    """The shards put one clip in more than one split."""


@dataclass(frozen=True)
class EvaluateConfig:
    """What to evaluate. ``baselines`` None means every baseline; ``()`` none.

    ``threshold`` turns crossing probabilities into decisions (F1, accuracy);
    None means each method's own, the one with the best F1 on the ``val`` split's windows of the same
    window set (:func:`model.evaluation.metrics.f1_threshold`; per step, or under pcpa per sample:
    :attr:`model.windows.protocols.WindowSet.threshold_on`).
    ``unknown_columns`` (``GROUP.COLUMN``, e.g. ``attributes.motion_direction``) are set to
    unknown in every window of every split before any method sees them: an input ablation at
    test time, reported in the notes.
    """

    shards: Path
    protocol: str = "ptinet"
    split: str = "test"
    split_scheme: str = DEFAULT_SPLIT_SCHEME
    checkpoint: Path | None = None
    baselines: tuple[str, ...] | None = None
    samples: int = 20
    batch_size: int = 256
    seed: int = 0
    threshold: float | None = 0.5
    progress: bool = True
    device: str = "auto"
    unknown_columns: tuple[str, ...] = ()
    threads: int = 0  # torch CPU threads; 0: pipeline.device.DEFAULT_THREADS

    def __post_init__(self):
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0 (0: the default), got {self.threads}")
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")
        if self.samples < 0:
            raise ValueError(f"samples must be >= 0, got {self.samples}")
        get_protocol(self.protocol)
        if self.baselines is not None:
            B.check_names(self.baselines or B.BASELINES)
        resolve_device(self.device)
        if self.threshold is not None and not 0.0 < self.threshold < 1.0:
            raise ValueError(f"threshold must be in (0, 1) or None (chosen on val), got {self.threshold}")
        for name in self.unknown_columns:
            group, _, column = name.partition(".")
            if group not in GROUPS or not column:
                raise ValueError(f"unknown_columns: expected GROUP.COLUMN with GROUP one of {GROUPS}, got {name!r}")
        if self.checkpoint is None and self.baselines == ():
            raise ValueError("nothing to evaluate: give a checkpoint or at least one baseline")


@dataclass
class MethodOutput:
    """A method's predictions on N windows of horizon n: any of the three may be None.

    ``boxes`` (N, n, 4) px, ``crossing_prob`` (N, n), ``sampled_boxes`` (K, N, n, 4).
    """

    boxes: np.ndarray | None = None
    crossing_prob: np.ndarray | None = None
    sampled_boxes: np.ndarray | None = None


@dataclass
class Method:
    """A scored method: ``fit(train_windows)`` (may be a no-op) then ``predict(windows) -> MethodOutput``."""

    name: str
    source: str  # "baseline" or "checkpoint"
    predict: Callable[[Windows], MethodOutput]
    fit: Callable[[Windows], None] = lambda train: None
    needs_train: bool = False
    inputs: str = "observable"  # the input set (model.network.config.INPUT_SETS) the method needs
    # The predictions a crossing threshold is chosen on (no sampled passes); None: ``predict``.
    predict_deterministic: Callable[[Windows], MethodOutput] | None = None
    stochastic: bool = False  # its sampled passes draw (ModelConfig.stochastic); a baseline's never do


@dataclass
class EvaluationResult:
    protocol: dict
    data: dict
    checkpoint: dict | None
    window_sets: list[dict]
    results: list[dict]
    notes: list[str] = field(default_factory=list)
    created: str = ""

    def to_dict(self) -> dict:
        return {
            "created": self.created, "protocol": self.protocol, "data": self.data, "checkpoint": self.checkpoint,
            "window_sets": self.window_sets, "results": self.results, "notes": self.notes,
        }


def audit_splits(index: ShardIndex, scheme: str) -> dict:
    """Clips and shards per split; raises :class:`LeakageError` when a clip is in two splits."""
    seen: dict[str, set[str]] = {}
    shards_per: dict[str, int] = {}
    for h in index:
        split = h.split(scheme)
        seen.setdefault(h.clip, set()).add(split)
        shards_per[split] = shards_per.get(split, 0) + 1
    shared = sorted(c for c, s in seen.items() if len(s) > 1)
    if shared:
        raise LeakageError(
            f"split scheme {scheme!r}: {len(shared)} clip(s) are in more than one split, e.g. "
            f"{shared[0]!r} in {sorted(seen[shared[0]])}; re-extract the shards with one manifest version"
        )
    clips_per = {s: sum(1 for v in seen.values() if s in v) for s in (*SPLITS, "none")}
    return {"scheme": scheme, "clips": clips_per, "shards": {s: shards_per.get(s, 0) for s in (*SPLITS, "none")},
            "clips_in_two_splits": 0}


def audit_checkpoint(ckpt: dict, index: ShardIndex, *, scheme: str, split: str, path: Path) -> dict:
    """The clips the checkpoint trained or validated on (by its own scheme) must not be in the evaluated split.

    Raises :class:`LeakageError` naming a clip that is; returns what was checked.
    """
    cfg = ckpt.get("config", {})
    own = cfg.get("scheme", scheme)
    used = {cfg.get("train_split", "train"), cfg.get("val_split", "val")}
    evaluated = {h.clip for h in index if h.splits.get(scheme) == split}
    seen_in_training = {h.clip for h in index if h.splits.get(own) in used}
    overlap = sorted(evaluated & seen_in_training)
    if split in used and own == scheme:
        overlap = []  # evaluating on the training or validation split itself is allowed, and says so
    if overlap:
        raise LeakageError(
            f"{path}: trained with scheme {own!r} on {sorted(used)}, which holds {len(overlap)} clip(s) of the "
            f"evaluated {split!r} split of scheme {scheme!r}, e.g. {overlap[0]!r}"
        )
    return {"checkpoint_scheme": own, "checkpoint_splits": sorted(used),
            "evaluated_split_seen_in_training": split in used and own == scheme,
            "checkpoint_clips_in_evaluated_split": 0}


def baseline_methods(names: tuple[str, ...]) -> list[Method]:
    """The named baselines as scored methods (horizon taken from each window set's spec)."""
    methods = []
    for name in names:
        if name in B.TRAJECTORY:
            fn = B.TRAJECTORY[name]
            methods.append(Method(name, "baseline", lambda w, fn=fn: MethodOutput(boxes=fn(w.obs_boxes, w.spec.horizon))))
        else:
            model = B.INTENTION[name]()
            methods.append(Method(name, "baseline", lambda w, m=model: MethodOutput(crossing_prob=m.predict(w)),
                                  fit=lambda train, m=model: m.fit(train), needs_train=True,
                                  inputs=B.INTENTION_INPUTS[name]))
    return methods


def checkpoint_method(path: Path, *, samples: int, batch_size: int, seed: int, ckpt: dict | None = None,
                      device: str = "cpu") -> Method:
    """The model of a checkpoint (``model.network.checkpoint`` / ``model.network.infer``) on ``device`` as a scored method.

    ``ckpt`` is the already loaded checkpoint of ``path``, if any."""
    model, config = model_from_checkpoint(ckpt if ckpt is not None else load_checkpoint(path))
    model.to(model_device(device))

    def predict(w: Windows, samples: int = samples) -> MethodOutput:
        p = predict_windows(model, config, w, horizon=w.spec.horizon, samples=samples, batch_size=batch_size, seed=seed)
        return MethodOutput(boxes=p.boxes, crossing_prob=p.crossing_prob, sampled_boxes=p.sampled_boxes)

    return Method(f"ptinet[{Path(path).stem}]", "checkpoint", predict, inputs=model.config.inputs_label,
                  predict_deterministic=lambda w: predict(w, samples=0), stochastic=model.config.stochastic)


def score(method: Method, out: MethodOutput, windows: Windows, ws: WindowSet, *, samples: int, threshold: float) -> list[dict]:
    """Result rows of one method on one window set: deterministic, and best-of-K when sampled."""
    base = {"method": method.name, "source": method.source, "inputs": method.inputs, "window_set": ws.label,
            "horizon_frames": ws.spec.horizon, "n_windows": len(windows)}
    truth = windows.future_boxes.astype(np.float64)
    rows = [{**base, "decoding": "deterministic", "threshold": threshold,
             "trajectory": M.trajectory_metrics(out.boxes, truth, ws.trajectory_metrics) if out.boxes is not None else None,
             "intention": (M.intention_metrics(windows.future_crossing, out.crossing_prob, threshold=threshold)
                           if ws.intention and out.crossing_prob is not None else None)}]
    if out.sampled_boxes is not None and samples > 0:
        rows.append({**base, "decoding": f"best_of_{out.sampled_boxes.shape[0]}",
                     "trajectory": M.best_of_k(out.sampled_boxes, truth, ws.trajectory_metrics), "intention": None,
                     "endpoint_diversity_px": M.endpoint_diversity(out.sampled_boxes)})
    return rows


def _index(config: EvaluateConfig) -> ShardIndex:
    """The shards' headers, of one dataset at one fps."""
    index = index_shards(config.shards)
    if not len(index):
        raise ValueError(f"{config.shards}: no shards (*.h5) found; run `ptinet-prep extract` first")
    datasets, fps = sorted({h.dataset for h in index}), sorted({h.fps for h in index})
    if len(datasets) != 1 or len(fps) != 1:
        raise ValueError(f"{config.shards}: shards of one dataset at one fps expected, got datasets {datasets} at fps {fps}")
    return index


def _checkpoint(config: EvaluateConfig, protocol, sets: list[WindowSet], index: ShardIndex, audit: dict,
                notes: list[str], loaded: dict) -> tuple[dict, Method]:
    """The checkpoint (``loaded``) as a method, what the report says of it, its leakage audit (into ``audit``)
    and notes."""
    path = Path(config.checkpoint)
    about = {"path": portable_path(path), "sha256": sha256_file(path), "epoch": int(loaded["epoch"]),
             "trained_windows": loaded.get("windows"), "trained_code": loaded.get("code"),
             # what the scored probabilities are (model.network.calibration): a calibration fitted after the report was
             # made changes its ECE and F1@0.5, so the report says which it was; None: the raw probabilities
             "calibration": loaded.get("calibration")}
    audit.update(audit_checkpoint(loaded, index, scheme=config.split_scheme, split=config.split, path=path))
    note = protocol.observation_note(sets, loaded["config"].get("obs_len"))
    if note:
        notes.append(note)
    trained_horizon = int(loaded["horizon"])
    for ws in sets:
        if ws.spec.horizon > trained_horizon:
            # An autoregressive decoder runs on past the steps it was trained for; say so beside its figures.
            notes.append(f"{ws.label}: the checkpoint was trained for {trained_horizon} future frames; "
                         f"its decoder runs on to {ws.spec.horizon} here")
    if audit["evaluated_split_seen_in_training"]:
        notes.append(f"the checkpoint was trained or validated on the {config.split!r} split itself")
    method = checkpoint_method(path, samples=config.samples, batch_size=config.batch_size, seed=config.seed,
                               ckpt=loaded, device=config.device)
    if config.samples and not method.stochastic:
        notes.append(f"{method.name} has neither a VAE nor a future latent: its {config.samples} sampled passes would "
                     "all equal the deterministic one, so none was drawn (no best-of-K rows)")
    return about, method


def _cut_splits(tracks: list[ShardTrack], ws: WindowSet, config: EvaluateConfig, dataset: str) -> dict[str, Windows]:
    """The window set's windows (PCPA: samples) of every split; :class:`LeakageError` when train and the
    evaluated split share a clip."""
    protocol = get_protocol(config.protocol)
    per_split = {s: protocol.cut(tracks, ws, dataset=dataset, scheme=config.split_scheme, split=s) for s in SPLITS}
    if config.split != "train":
        shared = sorted(set(per_split["train"].clip) & set(per_split[config.split].clip))
        if shared:
            raise LeakageError(f"train and {config.split} windows share clip {shared[0]!r}")
    return per_split


def set_unknown(windows: Windows, manifest: data_manifest.Manifest, names: tuple[str, ...]) -> Windows:
    """``windows`` with each ``GROUP.COLUMN`` of ``names`` unknown (code -1, or NaN for a numeric column)
    in every window and observed frame; a column the manifest lacks is a ValueError listing the group's."""
    if not len(windows):  # no window: no columns to blank (an empty set's arrays have width 0)
        return windows
    attributes, groups = windows.attributes.copy(), {g: a.copy() for g, a in windows.groups.items()}
    for name in names:
        group, _, column = name.partition(".")
        columns = manifest.column_names(group)
        if column not in columns:
            raise ValueError(f"unknown_columns: {manifest.dataset} has no {group} column {column!r} "
                             f"(its {group} columns: {', '.join(columns) or 'none'})")
        i = columns.index(column)
        value = UNKNOWN_CODE if manifest.column(group, column).categorical else np.nan
        if group == "attributes":
            attributes[:, i] = value
        else:
            groups[group][:, :, i] = value
    return replace(windows, attributes=attributes, groups=groups)


def _window_set_summary(ws: WindowSet, per_split: dict[str, Windows], config: EvaluateConfig) -> dict:
    chosen_on_val = config.threshold is None and ws.intention
    return {
        "label": ws.label, "spec": ws.spec.__dict__.copy(),
        # the level whose F1 on val chose the thresholds (--threshold val); None: one fixed threshold, or none
        "threshold_on": ws.threshold_on if chosen_on_val else None,
        "n_windows": {s: len(w) for s, w in per_split.items()},
        "index_hash": {s: w.index_hash() for s, w in per_split.items()},
        "dropped_crossing_in_obs": {s: w.dropped_crossing_in_obs for s, w in per_split.items()},
        "kept_with_crossing_in_obs": {s: int((w.obs_crossing == 1).any(axis=1).sum()) for s, w in per_split.items()},
    }


def _threshold(method: Method, out: MethodOutput, ws: WindowSet, val: Windows, config: EvaluateConfig,
               notes: list[str]) -> float | None:
    """The configured threshold, or (None configured) the method's best F1 threshold on val, at the
    level the window set says (``ws.threshold_on``: every future step, or each window once).

    ``out`` is the method's output on the evaluated split: when that split is val it is reused, else
    val is predicted once, without sampled passes (a threshold reads crossing probabilities only)."""
    if config.threshold is not None or not ws.intention or out.crossing_prob is None:
        return config.threshold
    if not len(val):
        notes.append(f"{ws.label}: {method.name}: no val window to choose a threshold on; 0.5 used")
        return 0.5
    if config.split == "val":
        prob = out.crossing_prob
    else:
        prob = (method.predict_deterministic or method.predict)(val).crossing_prob
    if ws.threshold_on == "per_window":
        return M.f1_threshold(M.window_targets(val.future_crossing), M.window_scores(prob))
    return M.f1_threshold(val.future_crossing, prob)


def _score_methods(methods: list[Method], ws: WindowSet, per_split: dict[str, Windows], config: EvaluateConfig,
                   notes: list[str], bar=None) -> list[dict]:
    """Every method fitted on the window set's train windows and scored on the evaluated split's;
    ``bar`` (a tqdm) advances by one per method."""
    test, rows = per_split[config.split], []
    for method in methods:
        if bar is not None:
            bar.set_postfix_str(f"{ws.label} {method.name}", refresh=True)
            bar.update(1)  # counted as it starts: the bar names the method running now
        if not ws.intention and method.needs_train:
            continue  # an intention-only baseline has nothing to score under a trajectory-only protocol
        try:
            method.fit(per_split["train"])
        except ValueError as e:
            notes.append(f"{ws.label}: {method.name} skipped: {e}")
            continue
        out = method.predict(test)
        threshold = _threshold(method, out, ws, per_split["val"], config, notes)
        rows.extend(score(method, out, test, ws, samples=config.samples, threshold=threshold))
    return rows


def portable_path(path: Path) -> str:
    """``path`` as a report stores it, with no machine's absolute paths: relative to the working
    directory when it is below it, else its name alone (the report's hashes say which file it was)."""
    path = Path(path).resolve()
    return str(path.relative_to(Path.cwd().resolve())) if path.is_relative_to(Path.cwd().resolve()) else path.name


def run_evaluate(config: EvaluateConfig, *, extra_methods: list[Method] | None = None) -> EvaluationResult:
    """Score the checkpoint, the baselines and ``extra_methods`` on ``config.split`` of the protocol."""
    set_threads(config.threads)
    protocol = get_protocol(config.protocol)
    index = _index(config)
    audit = audit_splits(index, config.split_scheme)
    notes: list[str] = []
    if not protocol.published:
        notes.append(f"{protocol.name!r} is not a published protocol ({protocol.description}); no published figure "
                     f"was measured on its windows")
    loaded = load_checkpoint(Path(config.checkpoint)) if config.checkpoint is not None else None
    # a sample protocol observes what the checkpoint observes; a grid protocol fixes its observation
    obs_len = protocol.scoring_obs_len(int(loaded["config"].get("obs_len") or 0) if loaded is not None else 0)
    sets = window_sets(protocol, index.fps(), obs_len=obs_len)
    methods = baseline_methods(B.BASELINES if config.baselines is None else tuple(config.baselines))
    ckpt = None
    if loaded is not None:
        ckpt, model_method = _checkpoint(config, protocol, sets, index, audit, notes, loaded)
        methods.append(model_method)
    methods.extend(extra_methods or [])
    if config.unknown_columns:
        notes.append(f"ablation: {', '.join(config.unknown_columns)} set to unknown in every window of every split")
    if config.threshold is None and config.split == "val":
        notes.append("crossing thresholds were chosen on the val split they are scored on (optimistic)")
    tracks = read_tracks(h for h in index if h.behavioural or not protocol.behavioural_only)
    manifest = data_manifest.load(index.dataset())
    sets_out, results = [], []
    bar = tqdm(total=len(sets) * len(methods), desc="methods x window sets", unit="method", leave=False,
               disable=not config.progress)
    for ws in sets:
        bar.set_postfix_str(f"{ws.label}: cutting windows", refresh=True)
        per_split = _cut_splits(tracks, ws, config, index.dataset())
        if config.unknown_columns:
            per_split = {s: set_unknown(w, manifest, config.unknown_columns) for s, w in per_split.items()}
        sets_out.append(_window_set_summary(ws, per_split, config))
        if len(per_split[config.split]) == 0:
            notes.append(f"{ws.label}: the {config.split} split has no window; its metrics are undefined")
        results.extend(_score_methods(methods, ws, per_split, config, notes, bar=bar))
    bar.close()
    return EvaluationResult(
        protocol=protocol.to_dict(),
        data={"shards": portable_path(config.shards), "n_shards": len(index), "dataset": index.dataset(),
              "fps": index.fps(), "split": config.split, "split_scheme": config.split_scheme, "audit": audit,
              "source": sorted({h.source for h in index if h.source})},  # non-empty: not the dataset's own data
        checkpoint=ckpt, window_sets=sets_out, results=results, notes=notes,
        created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
