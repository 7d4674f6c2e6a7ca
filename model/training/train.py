"""The lean trainer: ``run_train(TrainConfig) -> TrainResult``.

One process on CPU (``threads`` torch threads, 0: ``pipeline.device.DEFAULT_THREADS``) or one GPU; several GPUs
or nodes under ``torchrun`` (DistributedDataParallel, NCCL on CUDA, gloo on
CPU; each rank reads its own part of the windows). In ``<out>`` it writes
``config.json``, ``last.pt`` every epoch, ``best.pt`` at the lowest ``best_by``
validation metric (training loss when the validation split is empty) and
``metrics.jsonl``, one JSON line per epoch. ``resume=True`` continues from
``last.pt``, which is
written after ``best.pt`` and the log line of its epoch, so a run killed at any
moment resumes to the same files as an uninterrupted one. Every shard is checked
against its checksum before the first epoch.
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

import data_manifest
from pipeline.atomic import write_json_atomic, write_text_atomic
from pipeline.device import model_device, set_threads
from pipeline.resume import sha256_file
from pipeline.shard_index import ShardIndex, index_shards, read_tracks

from model.network import calibration
from model.evaluation import metrics
from .augment import check_mirrorable, mirror, side_swaps
from model.network.checkpoint import (CheckpointError, code_version, load_checkpoint, model_from_checkpoint, rng_state,
                         save_checkpoint, set_rng_state)
from model.network.config import ANNOTATED_GROUPS, ModelConfig, TrainConfig, resolve
from model.windows.dataset import WindowDataset, dataset_of, require_media, shards_lacking, window_loader
from model.network.infer import batch_to, batches, predict_windows
from model.network.ptinet import PTINet, build_ptinet, ptinet_loss
from model.windows.protocols import get_protocol
from model.windows.cut import Windows, horizon_frames

TERMS = ("loss", "traj", "bce", "kl", "recon")


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint is kept."""


@dataclass
class TrainResult:
    out: Path
    last: Path
    best: Path
    epochs_done: int
    best_by: str
    best_score: float
    train_windows: int
    val_windows: int
    history: list[dict] = field(default_factory=list)
    model_config: ModelConfig | None = None
    model: PTINet | None = None  # the trained model after the last epoch (on the training device)
    calibration: str = ""  # what the crossing calibration of best.pt is (fitted on val, or why not)


@dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    owns_group: bool = False


def _setup(config: TrainConfig) -> _Dist:
    """Process group (under torchrun), device and torch threads."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    d = _Dist(rank=int(os.environ.get("RANK", "0")), world=world, local_rank=int(os.environ.get("LOCAL_RANK", "0")))
    d.device = model_device(config.device)
    if d.device.type == "cuda":
        if world > 1 or config.device in ("auto", "cuda"):  # one GPU per process: the local rank's
            d.device = torch.device("cuda", d.local_rank)
        torch.cuda.set_device(d.device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if d.device.type == "cuda" else "gloo")
        d.owns_group = True
    set_threads(config.threads)
    return d


@dataclass
class _Data:
    """The run's windows and what they are measured in: ``horizon`` and the loss's ``prefixes`` in frames."""

    manifest: data_manifest.Manifest
    horizon: int
    prefixes: tuple[int, ...]
    train: Windows
    val: Windows

    @property
    def headers(self) -> list:
        """The headers of every shard that gives a training or validation window."""
        return [h for _, h in sorted({**self.train.headers, **self.val.headers}.items())]


def _data(config: TrainConfig, *, progress: bool) -> _Data:
    """Index the shards, read (and verify against their checksums) those of the train and val splits,
    and cut the windows. A corrupt shard stops the run here with a :class:`ShardError` naming it,
    rather than failing (or training on garbage) mid-epoch. Each shard is opened twice."""
    index = index_shards(config.shards)
    if not len(index):
        raise ValueError(f"{config.shards}: no shards (*.h5) found; run `ptinet-prep extract` first")
    manifest = data_manifest.load(index.headers[0].dataset)
    protocol = get_protocol(config.protocol)
    used = (config.train_split, config.val_split)
    everyone = config.train_all_pedestrians or not protocol.behavioural_only
    wanted = [h for h in index if (h.behavioural or everyone) and h.split(config.scheme) in used]
    tracks = read_tracks(wanted, verify=True, progress=progress)
    horizon = protocol.training_horizon(config, manifest.fps)
    train = protocol.training_windows(tracks, config, dataset=manifest.dataset, fps=manifest.fps)
    val = protocol.validation_windows(tracks, config, dataset=manifest.dataset, fps=manifest.fps)
    if len(train) == 0:
        raise ValueError(f"{config.shards}: no {config.train_split!r} windows of scheme {config.scheme!r} "
                         f"(obs {config.obs_len} + horizon {horizon} frames)")
    dataset_of(train)
    prefixes = tuple(horizon_frames(h, manifest.fps) for h in config.loss.horizons_s)
    return _Data(manifest=manifest, horizon=horizon, prefixes=prefixes, train=train, val=val)


def _class_weight(config: TrainConfig, data: _Data) -> float:
    """``loss.pos_weight``: as configured, or with ``class_weights`` the training windows' negatives /
    positives over their labelled future steps (under pcpa, one label per sample)."""
    if not config.class_weights:
        return config.loss.pos_weight
    labels = data.train.future_crossing
    positives, negatives = int((labels == 1).sum()), int((labels == 0).sum())
    if positives == 0 or negatives == 0:
        raise ValueError(f"{config.shards}: class weights need both classes, but the {config.train_split!r} "
                         f"windows hold {positives} crossing and {negatives} not-crossing steps")
    return negatives / positives


def _resolve_model(config: TrainConfig, data: _Data) -> ModelConfig:
    """Column layouts from the manifest; frames/flow on when asked for or (auto) when every shard has them.
    Flow must come from one method, model and parameters in every shard (else FlowMismatch naming two)."""
    headers = data.headers
    use = {}
    for name in ("frames", "flow", "crop", "flow_stats"):
        want = getattr(config, name)
        if want is None:
            use[name] = len(headers) > 0 and not shards_lacking(headers, name)
        elif want:
            require_media(headers, name)
            use[name] = True
        else:
            use[name] = False
    if use["flow"]:
        ShardIndex(tuple(headers)).flow_signature()
    arch = {k: v for k, v in config.model.__dict__.items() if not k.endswith("_columns")}
    arch.update({f"use_{name}": on for name, on in use.items()})
    if config.inputs == "observable":
        arch.update({f"use_{g}": False for g in ANNOTATED_GROUPS})
    return ModelConfig.for_manifest(data.manifest, **arch)


@torch.no_grad()
def evaluate(model: PTINet, config: TrainConfig, windows: Windows, *, horizon: int,
             prefixes: tuple[int, ...] = ()) -> dict:
    """Validation loss terms (latent means) and pooled ADE/FDE (pixels, box centres) and per-step F1."""
    if len(windows) == 0:
        return {}
    model.eval()
    sums, boxes, prob = {k: 0.0 for k in TERMS}, np.zeros((len(windows), horizon, 4)), np.zeros((len(windows), horizon))
    media = model.config.use_frames or model.config.use_flow
    for idx, batch in batches(model, windows, batch_size=config.batch_size if media else max(config.batch_size, 64),
                              workers=config.workers):
        out = model(batch, horizon=horizon, sample=False)
        for k, v in ptinet_loss(out, batch, config.loss, prefixes=prefixes).items():
            sums[k] += float(v) * len(idx)
        boxes[idx] = out["boxes"].double().cpu().numpy()
        prob[idx] = torch.sigmoid(out["cross_logit"]).double().cpu().numpy()
    model.train()
    res = {f"val_{k}": v / len(windows) for k, v in sums.items()}
    res["val_ade"] = metrics.ade(boxes, windows.future_boxes)
    res["val_fde"] = metrics.fde(boxes, windows.future_boxes)
    res["val_f1"] = metrics.binary_metrics(windows.future_crossing, prob)["f1"]
    return res


def _initialise(config: TrainConfig, model: PTINet) -> dict:
    """``config.init_from``'s weights and normalisation statistics in ``model``: the file and its sha256.
    Normalisation comes with the weights because they were learnt on its scales."""
    path = Path(config.init_from)
    ckpt = load_checkpoint(path)
    diff = [d for d in TrainConfig.from_dict(ckpt["config"]).differences(config) if d.startswith("model.")]
    if diff:
        raise CheckpointError(path, "cannot start from a model of another configuration (its value != this "
                                    "run's): " + "; ".join(diff))
    model.load_state_dict(ckpt["model"])
    return {"path": str(path), "sha256": sha256_file(path)}


def _start(config: TrainConfig, out: Path, model: PTINet, opt) -> tuple[int, float, dict | None]:
    """Fresh run (refusing to overwrite one; from ``init_from`` when set) or the state of ``last.pt``;
    returns (epoch, best loss, the initial checkpoint's file and hash or None)."""
    last = out / "last.pt"
    if not config.resume:
        if last.exists():
            raise ValueError(f"{last} exists: pass --resume to continue that run, or choose another --out")
        return 0, math.inf, _initialise(config, model) if config.init_from else None
    ckpt = load_checkpoint(last)
    stored = TrainConfig.from_dict(ckpt["config"])
    diff = stored.differences(config)
    if diff:
        raise CheckpointError(last, "cannot resume with a different configuration: " + "; ".join(diff))
    model.load_state_dict(ckpt["model"])
    opt.load_state_dict(ckpt["optimizer"])
    set_rng_state(ckpt["rng"])
    best = float(ckpt["best_score"] if "best_score" in ckpt else ckpt["best_val_loss"])  # older runs
    return int(ckpt["epoch"]), best, ckpt.get("init")


def _log(path: Path, epoch_done: int, row: dict | None) -> list[dict]:
    """Keep the log lines of epochs <= ``epoch_done`` (a resumed run drops any later ones), append ``row``."""
    rows = []
    if path.exists():
        rows = [r for r in map(json.loads, path.read_text(encoding="utf-8").splitlines()) if r["epoch"] <= epoch_done]
    if row is not None:
        rows.append(row)
    def plain(v):  # NaN/inf (e.g. F1 without positives) as null: strict JSON
        return None if isinstance(v, float) and not math.isfinite(v) else v

    write_text_atomic(path, "".join(json.dumps({k: plain(v) for k, v in r.items()}, sort_keys=True) + "\n" for r in rows))
    return rows


def run_train(config: TrainConfig, *, announce=None) -> TrainResult:
    """Train PTINet as ``config`` says; see the module docstring for what is written where. ``announce``
    (rank 0 only) is called once the windows are cut, with the resolved config and the run's facts
    (``shards``, ``train_windows``, ``val_windows``, ``device``, ``threads``), before the first epoch."""
    config = resolve(config)
    d = _setup(config)
    try:
        return _train(config, d, announce=announce)
    finally:
        if d.owns_group:
            dist.destroy_process_group()


def _prepare_out(config: TrainConfig, out: Path, data: _Data, start: int) -> list[dict]:
    """The run folder with its config.json, without the temporaries a killed run left (checkpoints,
    config.json, metrics.jsonl: see pipeline.atomic); the log so far."""
    out.mkdir(parents=True, exist_ok=True)
    for tmp in out.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    write_json_atomic(out / "config.json", {"config": config.to_dict(), "dataset": data.manifest.dataset,
                                            "horizon": data.horizon})
    return _log(out / "metrics.jsonl", start, None)


def _train_epoch(net, opt, loader, config: TrainConfig, data: _Data, d: _Dist, *, epoch: int, swaps: dict,
                 out: Path, show: bool) -> tuple[dict, int]:
    """One pass over ``loader``; the sum of each loss term over the windows seen, and how many were seen."""
    sums, seen = {k: 0.0 for k in TERMS}, 0
    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not show, leave=False)
    for step, batch in enumerate(bar):
        if config.max_batches and step >= config.max_batches:
            break
        batch = batch_to(batch, d.device)
        if config.mirror:
            batch = mirror(batch, torch.rand(len(batch["index"])) < 0.5, swaps=swaps)
        terms = ptinet_loss(net(batch, horizon=data.horizon), batch, config.loss, prefixes=data.prefixes)
        finite = torch.isfinite(terms["loss"].detach()).float()
        if d.world > 1:
            dist.all_reduce(finite, op=dist.ReduceOp.MIN)
        if finite.item() < 1:
            kept = f"the last good checkpoint ({out / 'last.pt'}, epoch {epoch}) is kept" if epoch else "no checkpoint was written"
            raise TrainingDiverged(f"non-finite loss ({float(terms['loss'].detach()):.4g}) at epoch {epoch + 1} "
                                   f"step {step + 1}; training stopped, {kept}")
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        n = len(batch["index"])
        for k, v in terms.items():
            sums[k] += float(v.detach()) * n
        seen += n
        bar.set_postfix(loss=f"{sums['loss'] / seen:.4f}")
    bar.close()
    return sums, seen


def _train(config: TrainConfig, d: _Dist, *, announce=None) -> TrainResult:
    out, main = Path(config.out), d.rank == 0
    data = _data(config, progress=main and config.progress)
    config = replace(config, model=_resolve_model(config, data),
                     loss=replace(config.loss, pos_weight=_class_weight(config, data)))
    if main and announce:
        announce(config, {"shards": len(data.headers), "train_windows": len(data.train), "val_windows": len(data.val),
                          "device": str(d.device), "threads": torch.get_num_threads()})
    swaps = {}
    if config.mirror:
        check_mirrorable(config.model, data.manifest)
        swaps = side_swaps(config.model, data.manifest)
    torch.manual_seed(config.seed)
    model = build_ptinet(config.model)
    model.fit_normalisation(data.train)
    if config.freeze_encoders:
        model.encoders.requires_grad_(False)
    model.to(d.device)
    trained = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(trained, lr=config.lr, eps=config.eps, weight_decay=config.weight_decay)
    start, best, init = _start(config, out, model, opt)
    net = DistributedDataParallel(model, device_ids=[d.device.index] if d.device.type == "cuda" else None) if d.world > 1 else model
    history = _prepare_out(config, out, data, start) if main else []
    train_data = WindowDataset(data.train, frames=config.model.use_frames, flow=config.model.use_flow,
                               crop=config.model.use_crop, flow_stats=config.model.use_flow_stats)
    windows_info = {"train": len(data.train), "val": len(data.val), "train_hash": data.train.index_hash(),
                    "val_hash": data.val.index_hash()}
    provenance = {"init": init} if init else {}  # only a run started from another's weights has the key
    code = code_version()  # once: a resumed run records the code that finished it
    for epoch in range(start, config.epochs):
        t0, lr = time.time(), config.lr_at(epoch)
        for group in opt.param_groups:
            group["lr"] = lr
        torch.manual_seed(config.seed * 1_000_003 + epoch * 1009 + d.rank)  # VAE noise: a function of (seed, epoch, rank)
        loader = window_loader(train_data, batch_size=config.batch_size, shuffle=True, seed=config.seed, epoch=epoch,
                               workers=config.workers, rank=d.rank, world_size=d.world)
        sums, seen = _train_epoch(net, opt, loader, config, data, d, epoch=epoch, swaps=swaps, out=out,
                                  show=main and config.progress)
        elapsed = time.time() - t0
        row = {"epoch": epoch + 1, "lr": lr, "time_s": elapsed, "samples_per_s": seen * d.world / max(elapsed, 1e-9),
               **{f"train_{k}": v / max(seen, 1) for k, v in sums.items()},
               **evaluate(model, config, data.val, horizon=data.horizon, prefixes=data.prefixes)}
        score = row.get(config.best_by, row["train_loss"])
        if main:
            ckpt = {"config": config.to_dict(), "model": model.state_dict(), "optimizer": opt.state_dict(),
                    "scheduler": {"rule": "poly", "epoch": epoch + 1, "lr": lr, "power": config.lr_power},
                    "epoch": epoch + 1, "best_score": min(best, score), "rng": rng_state(),
                    "dataset": data.manifest.dataset, "horizon": data.horizon, "windows": windows_info,
                    "code": code, **provenance}
            if score < best:
                save_checkpoint(out / "best.pt", ckpt)
            history = _log(out / "metrics.jsonl", epoch, row)
            save_checkpoint(out / "last.pt", ckpt)  # last: a run killed before this redoes the epoch, as it was
        best = min(best, score)
        if d.world > 1:
            dist.barrier()
    train_data.close()
    calibrated = _calibrate_best(out / "best.pt", data) if main else ""
    return TrainResult(out=out, last=out / "last.pt", best=out / "best.pt", epochs_done=config.epochs,
                       best_by=config.best_by if len(data.val) else "train_loss", best_score=best,
                       train_windows=len(data.train), val_windows=len(data.val), history=history,
                       model_config=config.model, model=model, calibration=calibrated)


def _calibrate_best(path: Path, data: _Data) -> str:
    """Fit the crossing calibration of the checkpoint at ``path`` on the run's val windows and store it
    there (:mod:`model.network.calibration`); what was done, in words. A val split with too few windows of a
    class leaves the checkpoint's probabilities raw, and says so."""
    if not path.exists():
        return "no best.pt to calibrate"
    ckpt = load_checkpoint(path)
    try:
        fitted = fit_calibration(ckpt, data.val, horizon=data.horizon)
    except ValueError as e:
        ckpt.pop("calibration", None)
        save_checkpoint(path, ckpt)
        return f"not calibrated ({e}); crossing probabilities are the network's own"
    ckpt["calibration"] = calibration.as_record(fitted)
    save_checkpoint(path, ckpt)
    return calibration.describe(fitted)


def fit_calibration(ckpt: dict, val: Windows, *, horizon: int, device: str = "cpu") -> calibration.Calibration:
    """The crossing calibration of ``ckpt``'s network fitted on ``val`` (its raw logits, whatever
    calibration ``ckpt`` already records), the network run on ``device``."""
    model, config = model_from_checkpoint(ckpt)
    model.to(model_device(device))
    model.set_calibration(1.0, 0.0)
    p = predict_windows(model, config, val, horizon=horizon)
    scores = metrics.window_scores(np.asarray(p.crossing_logit, np.float64))
    return calibration.fit(scores, metrics.window_targets(val.future_crossing), split=config.val_split,
                           index_hash=val.index_hash())


def calibrate_checkpoint(path: Path, shards: str, *, out: Path | None = None, progress: bool = False,
                         device: str = "cpu") -> str:
    """Fit ``path``'s crossing calibration on the val windows it was validated on, cut from ``shards``
    as its run cut them, and write the checkpoint with it to ``out`` (None: ``path`` itself, atomically).
    The shards must give the same val windows (index hash) as the run recorded: else a ValueError."""
    ckpt = load_checkpoint(path)
    config = replace(TrainConfig.from_dict(ckpt["config"]), shards=str(shards))
    data = _data(config, progress=progress)
    recorded = (ckpt.get("windows") or {}).get("val_hash")
    if recorded is not None and recorded != data.val.index_hash():
        raise ValueError(f"{path}: the {config.val_split!r} windows of {shards} (index hash {data.val.index_hash()}) "
                         f"are not the ones the run was validated on ({recorded}); calibrate on the run's own shards")
    fitted = fit_calibration(ckpt, data.val, horizon=int(ckpt.get("horizon") or data.horizon), device=device)
    ckpt["calibration"] = calibration.as_record(fitted)
    save_checkpoint(Path(out or path), ckpt)
    return f"{out or path}: {calibration.describe(fitted)}"
