"""torchvision's RAFT as a batch flow estimator for the stored 240x420 frames.

Weights are never downloaded here. They come from a file given by the user (a
torchvision RAFT state dict, e.g. ``torch.save(model.state_dict(), PATH)``) or
from torchvision's own cache, where ``raft_large(weights=...)`` would have put
them: ``torch.hub.get_dir()/checkpoints/<file name of the weights' url>``
(``torch.hub.get_dir()`` is ``$TORCH_HOME/hub``, default ``~/.cache/torch/hub``).
"""
from __future__ import annotations

import pickle
from pathlib import Path
from urllib.parse import urlparse

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import optical_flow

RAFT_MODELS = ("raft_large", "raft_small")
_WEIGHT_ENUMS = {"raft_large": optical_flow.Raft_Large_Weights, "raft_small": optical_flow.Raft_Small_Weights}
_BUILDERS = {"raft_large": optical_flow.raft_large, "raft_small": optical_flow.raft_small}


class MissingWeights(ValueError):
    """No RAFT weights: neither ``--weights`` nor torchvision's cache has them."""


def _check_model(model: str) -> None:
    if model not in RAFT_MODELS:
        raise ValueError(f"unknown RAFT model {model!r}; expected one of {', '.join(RAFT_MODELS)}")


def cached_weight_files(model: str) -> list[Path]:
    """Where torchvision caches each of ``model``'s published weights, the default first."""
    _check_model(model)
    enum = _WEIGHT_ENUMS[model]
    members = [enum.DEFAULT, *(w for w in enum if w is not enum.DEFAULT)]
    folder = Path(torch.hub.get_dir()) / "checkpoints"
    return [folder / Path(urlparse(w.url).path).name for w in members]


def find_weights(model: str, weights: Path | None = None) -> Path | None:
    """``weights`` when given (it must exist), else the first cached torchvision file for ``model``, else None."""
    _check_model(model)
    if weights is not None:
        weights = Path(weights)
        if not weights.is_file():
            raise MissingWeights(f"{weights}: no such weights file (expected a torchvision {model} state dict)")
        return weights
    return next((p for p in cached_weight_files(model) if p.is_file()), None)


def require_weights(model: str, weights: Path | None = None) -> Path:
    """Like :func:`find_weights` but raise :class:`MissingWeights` saying both ways to provide them."""
    found = find_weights(model, weights)
    if found is None:
        expected = cached_weight_files(model)[0]
        raise MissingWeights(
            f"no {model} weights: pass --weights PATH (a torchvision {model} state dict), or put "
            f"torchvision's file in its cache at {expected} (TORCH_HOME moves the cache; on a machine "
            f"with internet, `python -c \"import torchvision; torchvision.models.optical_flow.{model}"
            f"(weights='DEFAULT')\"` puts it there). Nothing is downloaded here. "
            "--method farneback or --method dis need no weights."
        )
    return found


class RaftInput(nn.Module):
    """uint8 RGB frames (B, H, W, 3) -> float (B, 3, H', W') in [-1, 1], edge-padded to multiples of 8.

    The scaling is the one of torchvision's ``Raft_*_Weights.transforms()``
    (``convert_image_dtype`` then normalise with mean = std = 0.5). The padding
    is split between both sides, as in RAFT's own ``InputPadder``.
    """

    def __init__(self, *, multiple: int = 8):
        super().__init__()
        self.multiple = multiple

    def padding(self, height: int, width: int) -> tuple[int, int, int, int]:
        """(left, right, top, bottom) pixels added to an H x W image."""
        ph, pw = -height % self.multiple, -width % self.multiple
        return pw // 2, pw - pw // 2, ph // 2, ph - ph // 2

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != torch.uint8:
            raise ValueError(f"expected uint8 frames (B, H, W, 3), got {frames.dtype} {tuple(frames.shape)}")
        x = frames.permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5).div_(0.5)
        return F.pad(x, self.padding(*frames.shape[1:3]), mode="replicate")


class RaftFlow(nn.Module):
    """Dense flow of frame pairs with torchvision's RAFT.

    ``forward(first, second)``: uint8 RGB (B, H, W, 3) each -> float32 flow
    (B, 2, H, W) in pixels, (dx, dy), from ``first`` to ``second``; the
    prediction after the last of ``num_flow_updates`` refinements, cropped back
    from the padded size.
    """

    def __init__(self, *, model: str, state_dict: dict | None, num_flow_updates: int = 12):
        super().__init__()
        _check_model(model)
        if num_flow_updates < 1:
            raise ValueError(f"num_flow_updates must be >= 1, got {num_flow_updates}")
        self.prepare = RaftInput(multiple=8)
        self.raft = _BUILDERS[model](weights=None, progress=False)
        if state_dict is not None:
            self.raft.load_state_dict(state_dict)
        self.num_flow_updates = num_flow_updates
        self.eval()

    @classmethod
    def from_file(cls, *, model: str, weights: Path, num_flow_updates: int = 12) -> RaftFlow:
        """Load a torchvision state dict saved with ``torch.save`` (read with ``weights_only=True``)."""
        try:
            state = torch.load(weights, map_location="cpu", weights_only=True)
        except (OSError, RuntimeError, ValueError, pickle.UnpicklingError) as e:
            raise MissingWeights(f"{weights}: cannot read as a torch state dict ({str(e).splitlines()[0]})") from None
        if not isinstance(state, dict):
            raise MissingWeights(f"{weights}: holds a {type(state).__name__}, expected a state dict")
        try:
            return cls(model=model, state_dict=state, num_flow_updates=num_flow_updates)
        except RuntimeError as e:
            raise MissingWeights(f"{weights}: not a torchvision {model} state dict ({str(e).splitlines()[0]})") from None

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        if first.shape != second.shape:
            raise ValueError(f"frame batches differ in shape: {tuple(first.shape)} vs {tuple(second.shape)}")
        h, w = first.shape[1:3]
        left, _, top, _ = self.prepare.padding(h, w)
        flows = self.raft(self.prepare(first), self.prepare(second), num_flow_updates=self.num_flow_updates)
        return flows[-1][:, :, top : top + h, left : left + w].float()
