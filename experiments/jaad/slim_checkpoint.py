"""``python experiments/jaad/slim_checkpoint.py BEST.pt OUT.pt``: the checkpoint without its optimiser and RNG
state (what ``--resume`` needs, not ``ptinet evaluate``), so that it is small enough to commit.
``ptinet evaluate`` on OUT.pt gives the same numbers as on BEST.pt."""
from __future__ import annotations

import sys
from pathlib import Path

from model.network.checkpoint import load_checkpoint, save_checkpoint

RESUME_ONLY = ("optimizer", "rng", "format", "version")


def main() -> None:
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    ckpt = load_checkpoint(Path(sys.argv[1]))
    save_checkpoint(Path(sys.argv[2]), {k: v for k, v in ckpt.items() if k not in RESUME_ONLY})


if __name__ == "__main__":
    main()
