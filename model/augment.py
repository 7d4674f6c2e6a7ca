"""Training-time augmentation of window batches (see :mod:`model.dataset` for the keys).

:func:`mirror` flips chosen windows left to right, as if the scene had been
filmed in a mirror: box x coordinates become ``width - x`` (x1 and x2 swap so
that x1 <= x2 still holds), frames flip along their width, flow's horizontal
component changes sign, and context columns named for a side swap with their
other side (JAAD's appearance group: pose_left/pose_right,
bag_left_side/bag_right_side; :func:`side_swaps` finds them by name). No other
group the model reads names a side of the image; PIE's numeric ego-vehicle
columns (heading, yaw, gyro...) would change sign, so :func:`check_mirrorable`
refuses them.
"""
from __future__ import annotations

import torch

from .network import CONTEXT_GROUPS


def side_swaps(model_config, manifest) -> dict[str, tuple[tuple[int, int], ...]]:
    """Per context group the model reads, the column index pairs whose names differ only by
    ``left`` <-> ``right`` (a mirror swaps their values); groups without such pairs are left out."""
    out = {}
    for g in CONTEXT_GROUPS:
        if not model_config.active(g):
            continue
        names = list(manifest.column_names(g))
        pairs = tuple((i, names.index(n.replace("left", "right"))) for i, n in enumerate(names)
                      if "left" in n and n.replace("left", "right") in names)
        if pairs:
            out[g] = pairs
    return out


def check_mirrorable(model_config, manifest) -> None:
    """Raise ValueError when the model (a :class:`model.network.ModelConfig`) reads numeric
    ego-vehicle columns of ``manifest``, which a mirror would change but :func:`mirror` leaves alone."""
    if model_config.active("ego") and 0 in model_config.ego_columns:
        columns = ", ".join(manifest.column_names("ego"))
        raise ValueError(f"mirror: the {manifest.dataset} ego-vehicle group has numeric columns that a mirror "
                         f"would change ({columns}); train with --no-ego or without --mirror")


def _mirror_boxes(boxes: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """``boxes`` (B, T, 4) ``[x1, y1, x2, y2]`` pixels, ``width`` (B,) -> mirrored boxes."""
    w = width.to(boxes.dtype)[:, None]
    return torch.stack([w - boxes[..., 2], boxes[..., 1], w - boxes[..., 0], boxes[..., 3]], dim=-1)


def mirror(batch: dict, chosen: torch.Tensor, *, swaps: dict[str, tuple[tuple[int, int], ...]] | None = None) -> dict:
    """A copy of ``batch`` whose windows where ``chosen`` (B,) bool is True are mirrored left to right;
    ``swaps`` (from :func:`side_swaps`): the context columns that trade places in those windows."""
    if chosen.shape != (len(batch["obs_boxes"]),):
        raise ValueError(f"mirror: expected one flag per window, shape ({len(batch['obs_boxes'])},), "
                         f"got {tuple(chosen.shape)}")
    out = dict(batch)
    width = batch["image_size"][:, 0]
    for key in ("obs_boxes", "future_boxes"):
        flip = chosen.view(-1, 1, 1).to(batch[key].device)
        out[key] = torch.where(flip, _mirror_boxes(batch[key], width), batch[key])
    if "frames" in batch:  # (B, m, H, W, 3)
        out["frames"] = torch.where(chosen.view(-1, 1, 1, 1, 1), batch["frames"].flip(3), batch["frames"])
    if "flow" in batch:  # (B, m, 2, H, W): u changes sign
        flipped = batch["flow"].flip(4) * torch.tensor([-1.0, 1.0], dtype=batch["flow"].dtype,
                                                       device=batch["flow"].device).view(1, 1, 2, 1, 1)
        out["flow"] = torch.where(chosen.view(-1, 1, 1, 1, 1), flipped, batch["flow"])
    for group, pairs in (swaps or {}).items():
        codes = batch[group]
        order = list(range(codes.shape[-1]))
        for i, j in pairs:
            order[i], order[j] = j, i
        flip = chosen.view(-1, *[1] * (codes.dim() - 1)).to(codes.device)
        out[group] = torch.where(flip, codes[..., order], codes)
    return out
