"""``python experiments/jaad/seed_ensemble.py SHARDS CKPT CKPT ... --out seed_ensemble.md``: does averaging
the predictions of several runs (seeds) beat each run alone? The default split's val set, deterministic
decoding. ``--protocol ptinet`` (the default): the predicted boxes of the ptinet protocol's windows, ADE / FDE
of box centres in pixels. ``--protocol pcpa``: the crossing probabilities of PCPA's JAAD_all samples, ROC-AUC
and F1 at each one's val threshold of best F1 (how ``ptinet evaluate --threshold val`` picks it).

If the runs' errors were mostly independent noise, the mean prediction would be clearly better than
each; if it is not, what is left is error the runs share (what the inputs cannot tell).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.infer import predict_windows
from model.windows import pcpa
from model.evaluation.metrics import ade, binary_metrics, f1_threshold, fde, roc_auc, window_scores, window_targets
from model.windows.protocols import PTINET, window_sets
from model.windows.cut import cut_windows
from pipeline.atomic import write_text_atomic
from pipeline.shard_index import index_shards, read_tracks


def _boxes_table(tracks, fps, models, names) -> list[str]:
    lines = ["| horizon | windows | " + " | ".join(f"{n} ADE / FDE" for n in names) + " | mean of the boxes ADE / FDE |",
             "|---|---|" + "---|" * (len(names) + 1)]
    for ws in window_sets(PTINET, fps):
        w = cut_windows(tracks, ws.spec, scheme="default", split="val")
        preds = [predict_windows(m, cfg, w, horizon=ws.spec.horizon).boxes for m, cfg in models]
        cells = [f"{ade(p, w.future_boxes):.2f} / {fde(p, w.future_boxes):.2f}" for p in (*preds, np.mean(preds, axis=0))]
        lines.append(f"| {ws.label} | {len(w)} | " + " | ".join(cells) + " |")
    return lines


def _crossing_table(tracks, dataset, models, names) -> list[str]:
    w = pcpa.cut_samples(tracks, dataset=dataset, behavioural_only=False, scheme="default", split="val")
    y = window_targets(w.future_crossing)
    scores = [window_scores(predict_windows(m, cfg, w, horizon=pcpa.HORIZON).crossing_prob) for m, cfg in models]
    lines = [f"JAAD_all val samples: {len(w)}, crossing {int(y.sum())}.", "",
             "| run | ROC-AUC | F1 at its val threshold | threshold |", "|---|---|---|---|"]
    for name, s in (*zip(names, scores), ("mean of the probabilities", np.mean(scores, axis=0))):
        t = f1_threshold(y, s)
        lines.append(f"| {name} | {roc_auc(y, s):.3f} | {binary_metrics(y, s, threshold=t)['f1']:.3f} | {t:.3f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path)
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--protocol", choices=("ptinet", "pcpa"), default="ptinet")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    index = index_shards(args.shards)
    tracks = read_tracks(index)
    models = [model_from_checkpoint(load_checkpoint(c)) for c in args.checkpoints]
    names = [c.parent.name if c.name in ("best.pt", "last.pt") else c.stem for c in args.checkpoints]
    if args.protocol == "ptinet":
        lines = _boxes_table(tracks, index.fps(), models, names)
    else:
        lines = _crossing_table(tracks, index.headers[0].dataset, models, names)
    text = (f"# Averaging runs (JAAD default split, val set, {args.protocol} protocol)\n\n"
            + __doc__.split("\n\n")[1].strip() + "\n\n" + "\n".join(lines) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
