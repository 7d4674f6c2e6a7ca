"""Checkpoints made from committed ones for the serving tests."""
from __future__ import annotations

from pathlib import Path


def widen_checkpoint(checkpoint: Path, out: Path) -> Path:
    """``checkpoint`` with ``--crossing-wide`` on and random weights in its linear crossing logit
    (model.network.WideCrossing, zero at init): a wide model whose wide part moves the crossing logits,
    for the serving paths to reproduce. Writes ``out`` and returns it."""
    from dataclasses import replace

    import torch

    from model.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
    from model.network import PTINet

    ckpt = load_checkpoint(checkpoint)
    plain, _ = model_from_checkpoint(ckpt)
    model = PTINet(config=replace(plain.config, crossing_wide=True))
    missing = model.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == ["wide.linear.bias", "wide.linear.weight"]
    with torch.no_grad():
        model.wide.linear.weight.normal_(0, 0.3, generator=torch.Generator().manual_seed(0))
    ckpt["config"]["model"]["crossing_wide"] = True
    ckpt["model"] = model.state_dict()
    save_checkpoint(out, ckpt)
    return out
