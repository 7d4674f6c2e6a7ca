"""Training-time augmentation of window batches (see :mod:`model.dataset` for the keys).

:func:`mirror` flips chosen windows left to right, as if the scene had been
filmed in a mirror: box x coordinates become ``width - x`` (x1 and x2 swap so
that x1 <= x2 still holds), frames flip along their width and flow's
horizontal component changes sign. Context codes are left alone: JAAD's and
TITAN's groups that the model reads name no side of the image (JAAD's
appearance group does, pose_left, bag_left_side..., and the model does not read
it); PIE's numeric ego-vehicle columns (heading, yaw, gyro...) would change
sign, so :func:`check_mirrorable` refuses them.
"""
from __future__ import annotations

import torch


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


def mirror(batch: dict, chosen: torch.Tensor) -> dict:
    """A copy of ``batch`` whose windows where ``chosen`` (B,) bool is True are mirrored left to right."""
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
    return out
