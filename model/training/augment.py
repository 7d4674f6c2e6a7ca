"""Training-time augmentation of window batches (see :mod:`model.windows.dataset` for the keys).

:func:`mirror` flips chosen windows left to right, as if the scene had been
filmed in a mirror: box x coordinates become ``width - x`` (x1 and x2 swap so
that x1 <= x2 still holds), frames and crops flip along their width, flow's
horizontal component changes sign (in the pooled flow statistics too, whose left
and right quadrants trade places), and context columns named for a side swap with their
other side (JAAD's appearance group: pose_left/pose_right,
bag_left_side/bag_right_side), and so do categorical values named for a side
(PIE's intersection T-left/T-right); :func:`side_swaps` finds both by name.
PIE's numeric ego-vehicle columns (heading, yaw, gyro...) would change sign,
so :func:`check_mirrorable` refuses them.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from model.network.config import CONTEXT_GROUPS


@dataclass(frozen=True)
class SideSwaps:
    """What a mirror exchanges in one context group: ``columns``, index pairs of columns whose names
    differ only by ``left`` <-> ``right`` (their values trade places); ``values``, per categorical
    column index the code pairs of vocabulary words that differ so (the codes trade places)."""

    columns: tuple[tuple[int, int], ...] = ()
    values: tuple[tuple[int, tuple[tuple[int, int], ...]], ...] = ()


def _side_pairs(words) -> tuple[tuple[int, int], ...]:
    words = list(words)
    return tuple((i, words.index(w.replace("left", "right"))) for i, w in enumerate(words)
                 if "left" in w and w.replace("left", "right") in words)


def side_swaps(model_config, manifest) -> dict[str, SideSwaps]:
    """Per context group the model reads, the :class:`SideSwaps` found in ``manifest``'s column
    names and vocabularies; groups with nothing named for a side are left out."""
    out = {}
    for g in CONTEXT_GROUPS:
        if not model_config.active(g):
            continue
        columns = manifest.group(g)
        values = tuple((j, pairs) for j, c in enumerate(columns) if c.categorical and (pairs := _side_pairs(c.vocab)))
        swaps = SideSwaps(columns=_side_pairs(manifest.column_names(g)), values=values)
        if swaps.columns or swaps.values:
            out[g] = swaps
    return out


def check_mirrorable(model_config, manifest) -> None:
    """Raise ValueError when the model (a :class:`model.network.ptinet.ModelConfig`) reads numeric
    ego-vehicle columns of ``manifest``, which a mirror would change but :func:`mirror` leaves alone."""
    if model_config.active("ego") and 0 in model_config.ego_columns:
        columns = ", ".join(manifest.column_names("ego"))
        raise ValueError(f"mirror: the {manifest.dataset} ego-vehicle group has numeric columns that a mirror "
                         f"would change ({columns}); train with --no-ego or without --mirror")


def _mirror_boxes(boxes: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """``boxes`` (B, T, 4) ``[x1, y1, x2, y2]`` pixels, ``width`` (B,) -> mirrored boxes."""
    w = width.to(boxes.dtype)[:, None]
    return torch.stack([w - boxes[..., 2], boxes[..., 1], w - boxes[..., 0], boxes[..., 3]], dim=-1)


def _swap_sides(codes: torch.Tensor, swaps: SideSwaps) -> torch.Tensor:
    """Raw codes (..., C) with ``swaps`` applied everywhere."""
    order = list(range(codes.shape[-1]))
    for i, j in swaps.columns:
        order[i], order[j] = j, i
    out = codes[..., order]
    for col, pairs in swaps.values:
        x = codes[..., col]
        for a, b in pairs:
            for old, new in ((a, b), (b, a)):
                out[..., col] = torch.where(x == old, torch.full_like(x, new), out[..., col])
    return out


# pipeline.schema.FLOW_STATS_COLUMNS after a mirror: quadrants tl <-> tr and bl <-> br, box and ring stay.
_FLOW_STATS_MIRROR = (2, 3, 0, 1, 6, 7, 4, 5, 8, 9, 10, 11)


def _flags(chosen: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``chosen`` (B,) shaped to broadcast over ``like`` (B, ...) and on ``like``'s device: the trainer draws
    the flags on the CPU, and ``torch.where`` refuses a CPU condition for CUDA tensors."""
    return chosen.view(-1, *[1] * (like.dim() - 1)).to(like.device)


def mirror(batch: dict, chosen: torch.Tensor, *, swaps: dict[str, SideSwaps] | None = None) -> dict:
    """A copy of ``batch`` whose windows where ``chosen`` (B,) bool is True are mirrored left to right;
    ``swaps`` (from :func:`side_swaps`): the context columns and codes that trade places in those windows.
    ``chosen`` may live on another device than the batch (each mask is moved to its tensor's)."""
    if chosen.shape != (len(batch["obs_boxes"]),):
        raise ValueError(f"mirror: expected one flag per window, shape ({len(batch['obs_boxes'])},), "
                         f"got {tuple(chosen.shape)}")
    out = dict(batch)
    width = batch["image_size"][:, 0]
    for key in ("obs_boxes", "future_boxes"):
        out[key] = torch.where(_flags(chosen, batch[key]), _mirror_boxes(batch[key], width), batch[key])
    if "frames" in batch:  # (B, m, H, W, 3)
        out["frames"] = torch.where(_flags(chosen, batch["frames"]), batch["frames"].flip(3), batch["frames"])
    if "flow" in batch:  # (B, m, 2, H, W): u changes sign
        flipped = batch["flow"].flip(4) * torch.tensor([-1.0, 1.0], dtype=batch["flow"].dtype,
                                                       device=batch["flow"].device).view(1, 1, 2, 1, 1)
        out["flow"] = torch.where(_flags(chosen, batch["flow"]), flipped, batch["flow"])
    if "crop" in batch:  # (B, m, S, S, 3)
        out["crop"] = torch.where(_flags(chosen, batch["crop"]), batch["crop"].flip(3), batch["crop"])
    if "flow_stats" in batch:  # (B, m, 12): left and right quadrants trade places, every dx changes sign
        stats = batch["flow_stats"]
        sign = torch.tensor([-1.0, 1.0] * (stats.shape[-1] // 2), dtype=stats.dtype, device=stats.device)
        flipped = stats[..., list(_FLOW_STATS_MIRROR)] * sign
        out["flow_stats"] = torch.where(_flags(chosen, stats), flipped, stats)
    for group, group_swaps in (swaps or {}).items():
        codes = batch[group]
        out[group] = torch.where(_flags(chosen, codes), _swap_sides(codes, group_swaps), codes)
    return out
