"""Checkpoints: one plain dict per file, readable with ``torch.load(path, weights_only=True)``.

Keys: ``format`` (``"ptinet-checkpoint"``), ``version``, ``config`` (the full
:class:`model.network.config.TrainConfig` as plain data), ``model`` (state dict,
normalisation statistics included), ``optimizer``, ``scheduler`` (the epoch
and learning rate; the rate is a pure function of the epoch),
``epoch`` (epochs completed), ``best_score``, ``rng`` (python, numpy and
torch generator states as lists and tensors), ``dataset``, ``horizon``
(frames), ``windows`` (counts and index hashes of the train/val windows) and, for a
run started from another's weights (``init_from``), ``init`` (that file's path and sha256), and once fitted
on val, ``calibration`` (:func:`model.network.calibration.as_record`: the crossing logit's scale and shift),
and ``code`` (:func:`code_version`: the package version and the git commit it was trained at).
Files are written to a temporary name and renamed into place.
"""
from __future__ import annotations

import pickle
import random
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np
import torch

from pipeline.atomic import atomic_path

from . import calibration
from .config import TrainConfig
from .ptinet import PTINet, build_ptinet

FORMAT = "ptinet-checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A file that is not a usable ptinet checkpoint; the message names it."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = str(path), reason


class CheckpointWriteError(OSError):
    """A checkpoint that could not be written (disk full, folder not writable...); the message
    names the file, and the file that was there before, if any, is unchanged."""

    def __init__(self, path, error: OSError):
        super().__init__(f"{path}: cannot write the checkpoint ({error.strerror or error}); "
                         "the previous file, if any, is unchanged")
        self.path, self.errno = str(path), error.errno


def save_checkpoint(path: Path, ckpt: dict) -> None:
    """Write ``ckpt`` to ``path`` atomically (temporary file in the same folder, fsync, rename);
    an operating-system failure is a :class:`CheckpointWriteError` naming ``path``."""
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            torch.save({"format": FORMAT, "version": VERSION, **ckpt}, fh)
    except OSError as e:
        raise CheckpointWriteError(path, e) from e


SOURCE = Path(__file__).resolve().parents[1]  # the checkout (or site-packages) the code runs from
CODE_PATHS = ("model", "pipeline", "data_manifest", "cli.py")  # what changes a run's numbers; reports and docs do not


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(SOURCE), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):  # no git, or it hung
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def code_version() -> dict:
    """What trained a checkpoint (key ``code``), so that a figure can be rerun at its commit:
    ``package`` (the installed version), ``commit`` (the git commit of the checkout, None outside one) and
    ``dirty`` (whether the code paths, :data:`CODE_PATHS`, differ from that commit; None outside a checkout)."""
    try:
        package = metadata.version("ptinet")
    except metadata.PackageNotFoundError:
        package = None
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS) if commit else None
    return {"package": package, "commit": commit, "dirty": None if status is None else bool(status)}


# The first bytes of what torch.save writes: a zip archive (since torch 1.6), or a legacy pickle.
TORCH_MAGIC = (b"PK\x03\x04", b"\x80")


def _check_torch_file(path: Path) -> None:
    """A :class:`CheckpointError` saying what the file is when it cannot be one torch wrote: empty,
    or starting with other bytes (a text file, say), before torch's reader fails on it obscurely."""
    with open(path, "rb") as fh:
        head = fh.read(16)
    if not head:
        raise CheckpointError(path, "empty file (0 bytes), not a checkpoint; was it copied or written completely?")
    if not head.startswith(TORCH_MAGIC):
        kind = "text" if all(32 <= b < 127 or b in b"\t\r\n" for b in head) else "binary data"
        raise CheckpointError(path, f"not a torch file: it starts with {head[:12]!r} ({kind}), where a checkpoint "
                                    "written by torch.save starts with a zip header (b'PK\\x03\\x04')")


def load_checkpoint(path: Path) -> dict:
    """Load a checkpoint with ``weights_only=True``; a missing, truncated or foreign file is a
    :class:`CheckpointError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "no such checkpoint file")
    _check_torch_file(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, KeyError, IndexError, pickle.UnpicklingError) as e:
        # torch's legacy reader fails on arbitrary bytes with any of these, some with an empty message
        why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        raise CheckpointError(path, f"cannot be read as a checkpoint (truncated or corrupt torch file?): {why}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(path, f"not a ptinet checkpoint (expected format {FORMAT!r})")
    if ckpt.get("version") != VERSION:
        raise CheckpointError(path, f"checkpoint version {ckpt.get('version')}, this ptinet reads version {VERSION}")
    missing = [k for k in ("config", "model", "epoch") if k not in ckpt]
    if missing:
        raise CheckpointError(path, f"checkpoint lacks {missing}")
    _drop_removed_options(path, ckpt)
    return ckpt


# Model options this ptinet no longer has: the value that left the network as it is today, and what the option did.
REMOVED_MODEL_OPTIONS = {
    "crossing_wide": (False, "--crossing-wide, a linear crossing logit from the last observed step added to the "
                             "crossing head's"),
}


def _drop_removed_options(path: Path, ckpt: dict) -> None:
    """Remove from ``ckpt``'s model config the removed options (:data:`REMOVED_MODEL_OPTIONS`) it has at their
    neutral value; a :class:`CheckpointError` naming the option when it used one."""
    model = ckpt["config"].get("model") if isinstance(ckpt["config"], dict) else None
    for name, (neutral, what) in REMOVED_MODEL_OPTIONS.items():
        if not isinstance(model, dict) or name not in model:
            continue
        if model[name] != neutral:
            raise CheckpointError(path, f"trained with {name}={model[name]!r} ({what}), an option this ptinet no "
                                        f"longer has; retrain without it to use the model")
        del model[name]


def model_from_checkpoint(ckpt: dict) -> tuple[PTINet, TrainConfig]:
    """The trained model (eval mode, CPU) and its configuration, from the checkpoint alone, with the
    crossing calibration it records (``calibration``; none: raw probabilities)."""
    config = TrainConfig.from_dict(ckpt["config"])
    model = build_ptinet(config.model)
    model.load_state_dict(ckpt["model"])
    c = calibration.from_record(ckpt.get("calibration"))
    model.set_calibration(c.scale, c.shift)
    return model.eval(), config


def rng_state() -> dict:
    """Python, numpy and torch generator states as checkpoint-safe values."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, py_gauss = random.getstate()
    state = {
        "python": [version, list(internal), py_gauss],
        "numpy": [kind, keys.tolist(), int(pos), int(has_gauss), float(gauss)],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    version, internal, py_gauss = state["python"]
    random.setstate((version, tuple(internal), py_gauss))
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), pos, has_gauss, gauss))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
