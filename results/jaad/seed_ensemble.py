"""``python results/jaad/seed_ensemble.py SHARDS CKPT CKPT ... --out seed_ensemble.md``: does averaging
the predicted boxes of several runs (seeds) beat each run alone? The default split's val set,
ptinet protocol windows, deterministic decoding, ADE / FDE of box centres in pixels.

If the runs' errors were mostly independent noise, the mean prediction would be clearly better than
each; if it is not, what is left is error the runs share (what the inputs cannot tell).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from model.checkpoint import load_checkpoint, model_from_checkpoint
from model.serving.infer import predict_windows
from model.metrics import ade, fde
from model.protocols import PTINET, window_sets
from model.windows import cut_windows
from pipeline.atomic import write_text_atomic
from pipeline.shard_index import index_shards, read_tracks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path)
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    index = index_shards(args.shards)
    tracks, fps = read_tracks(index), index.fps()
    models = [model_from_checkpoint(load_checkpoint(c)) for c in args.checkpoints]
    names = [c.parent.name for c in args.checkpoints]
    lines = ["| horizon | windows | " + " | ".join(f"{n} ADE / FDE" for n in names) + " | mean of the boxes ADE / FDE |",
             "|---|---|" + "---|" * (len(names) + 1)]
    for ws in window_sets(PTINET, fps):
        w = cut_windows(tracks, ws.spec, scheme="default", split="val")
        preds = [predict_windows(m, cfg, w, horizon=ws.spec.horizon).boxes for m, cfg in models]
        cells = [f"{ade(p, w.future_boxes):.2f} / {fde(p, w.future_boxes):.2f}" for p in (*preds, np.mean(preds, axis=0))]
        lines.append(f"| {ws.label} | {len(w)} | " + " | ".join(cells) + " |")
    text = ("# Averaging runs (JAAD default split, val set, ptinet protocol)\n\n" + __doc__.split("\n\n")[1].strip() + "\n\n"
            + "\n".join(lines) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
