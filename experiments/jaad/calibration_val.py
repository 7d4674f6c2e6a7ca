"""calibration_val.md: can val choose a better crossing calibration for the ptinet protocol? (issue 28)

    python experiments/jaad/calibration_val.py SHARDS CHECKPOINT... --out experiments/jaad/calibration_val.md

The ptinet-protocol models miss issue 28's ECE goal on test (0.05-0.12 after Platt scaling on val, ece_floor.md) while
the PCPA JAAD_all ones meet it. The ptinet protocol's val split holds 220 windows at 1.5 s (stride 16),
so each candidate is judged by cross-fitting inside val: the val clips are split in random halves
(ROUNDS times), a calibration is fitted on one half and its ECE (15 bins) measured on the other half's
protocol windows. Candidates: the network's own probabilities, Platt scaling on the protocol's windows
(what `ptinet train` and `ptinet calibrate` do), Platt on denser windows (val cut at strides 8, 4 and 2:
more windows of the same tracks), one temperature (Platt without the shift), and Platt fitted on the train
split's protocol windows (the network's own training windows: five times val's, but seen in training, so
scored too confidently), the same map for every half. "floor" is the ECE
the held-out half would show if the Platt-calibrated probabilities were exactly right (labels drawn
from them): what the half's size alone costs. Never touches test.

The halves compare a map fitted on 110 windows with one fitted on the train split, while `ptinet calibrate`
fits on all 220. The second table compares the two maps a user could deploy on the same windows: each val
clip's protocol windows are scored by a Platt map fitted on the other clips' (leave one clip out: about 95 %
of val, close to the deployed fit), and by the map fitted on the train split; the ECE is taken over all val
protocol windows at once, each scored by a map that did not see it. Fixed before the table was first made:
a map fitted on train is only worth offering (`ptinet calibrate --fit-on train`, issue 28's ECE goal) if
its ECE there is lower than the leave-one-clip-out val map's for every checkpoint listed. It was lower for 5 of 11.
Two maps with fewer parameters fitted on val joined that table later, under the same rule fixed before they were
first measured (the commit that added them): the shift alone with the slope held at 1 (one parameter fitted on
val, leave one clip out), and no fit at all, the logit less log(pos_weight), the prior correction that training
with a class weight calls for (Elkan, "The foundations of cost-sensitive learning", IJCAI 2001). Either is only
worth offering (`ptinet calibrate --method`) if its ECE is lower than the two-parameter leave-one-clip-out map's
for every checkpoint listed.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from model.network import calibration
from model.evaluation import metrics
from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.infer import predict_windows
from model.windows.protocols import PTINET, window_sets
from model.windows.cut import cut_windows
from pipeline.atomic import write_text_atomic
from pipeline.shard_index import index_shards, read_tracks

ROUNDS = 40
STRIDES = (16, 8, 4, 2)  # 16: the protocol's; each divides it, so its windows hold the protocol's


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def _temperature(x: np.ndarray, y: np.ndarray) -> float:
    """The scale of Platt scaling with the shift held at 0, by a grid fine enough for an ECE table."""
    return float(min(np.linspace(0.02, 3.0, 300), key=lambda a: calibration._nll(x, y, a, 0.0)))


def held_out(score: np.ndarray, target: np.ndarray, clip: np.ndarray, start: np.ndarray,
             train_map: tuple[float, float], seed: int = 0) -> dict:
    """Per candidate, the held-out ECEs of ROUNDS random clip halves (window scores are logits;
    ``train_map``: the Platt map fitted on the train split)."""
    rng, clips = np.random.default_rng(seed), np.unique(clip)
    out = {k: [] for k in ("network", *(f"platt_{s}" for s in STRIDES), "temperature_2", "platt_train", "floor")}
    for _ in range(ROUNDS):
        fit_half = np.isin(clip, rng.choice(clips, len(clips) // 2, replace=False))
        scored = ~fit_half & (start % STRIDES[0] == 0)
        y = target[scored]

        def ece(a: float, b: float) -> float:
            return metrics.expected_calibration_error(y, _sigmoid(a * score[scored] + b))

        out["network"].append(ece(1.0, 0.0))
        for s in STRIDES:
            m = fit_half & (start % s == 0)
            try:
                a, b = calibration.fit_platt(score[m], target[m])
            except ValueError:  # too few of a class in this half
                a, b = np.nan, np.nan
            out[f"platt_{s}"].append(ece(a, b) if np.isfinite(a) else np.nan)
            if s == STRIDES[0] and np.isfinite(a):
                p = _sigmoid(a * score[scored] + b)
                out["floor"].append(metrics.expected_calibration_error(rng.random(len(p)) < p, p))
        out["temperature_2"].append(ece(_temperature(score[fit_half], target[fit_half].astype(float)), 0.0))
        out["platt_train"].append(ece(*train_map))
    return out


def fit_shift(x: np.ndarray, target: np.ndarray, *, iterations: int = 100) -> tuple[float, float]:
    """``(1, shift)``: the shift maximising the likelihood of ``target`` (1/0; -1 left out) under
    ``sigmoid(x + shift)``, the slope held at 1 (Newton's method on a convex one-parameter loss)."""
    known = target != -1
    x, y = x[known], (target[known] == 1).astype(np.float64)
    b = 0.0
    for _ in range(iterations):
        p = _sigmoid(x + b)
        step = (p - y).sum() / max((p * (1 - p)).sum(), 1e-12)
        b -= step
        if abs(step) < 1e-10:
            break
    return 1.0, float(b)


def loco_probabilities(score: np.ndarray, target: np.ndarray, clip: np.ndarray, fit_on: np.ndarray,
                       fit=calibration.fit_platt) -> np.ndarray:
    """Each window's probability under the map ``fit`` (scores, targets -> (scale, shift); Platt's by default)
    fitted on the ``fit_on`` windows of the other clips."""
    p = np.empty(len(score))
    for c in np.unique(clip):
        a, b = fit(score[fit_on & (clip != c)], target[fit_on & (clip != c)])
        p[clip == c] = _sigmoid(a * score[clip == c] + b)
    return p


def leave_one_clip_out(score: np.ndarray, target: np.ndarray, clip: np.ndarray, start: np.ndarray,
                       train_map: tuple[float, float], pos_weight: float = 1.0, seed: int = 0) -> dict:
    """ECE over all protocol windows (``start`` on the protocol's stride) of the network's own probabilities;
    of each clip's windows mapped by the Platt map, and by the shift alone, fitted on the other clips'
    protocol windows; of the logits less log(``pos_weight``), the BCE's class weight; and of the ``train_map``.
    "floor": the mean ECE of labels drawn from the leave-one-clip-out Platt probabilities."""
    protocol = start % STRIDES[0] == 0
    y, p = target[protocol], loco_probabilities(score, target, clip, protocol)[protocol]
    shifted = loco_probabilities(score, target, clip, protocol, fit=fit_shift)[protocol]
    rng = np.random.default_rng(seed)
    floor = [metrics.expected_calibration_error(rng.random(len(p)) < p, p) for _ in range(ROUNDS)]
    return {"network": metrics.expected_calibration_error(y, _sigmoid(score[protocol])),
            "platt_val_loco": metrics.expected_calibration_error(y, p),
            "shift_val_loco": metrics.expected_calibration_error(y, shifted),
            "prior_correction": metrics.expected_calibration_error(y, _sigmoid(score[protocol] - np.log(pos_weight))),
            "platt_train": metrics.expected_calibration_error(y, _sigmoid(train_map[0] * score[protocol] + train_map[1])),
            "floor": float(np.mean(floor))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path)
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    index = index_shards(args.shards)
    tracks, fps = read_tracks(index), index.fps()
    spec = next(ws.spec for ws in window_sets(PTINET, fps) if ws.label == "1.5s")
    if spec.stride != STRIDES[0]:
        raise SystemExit(f"the ptinet protocol's stride is {spec.stride}, this table assumes {STRIDES[0]}")
    windows = cut_windows(tracks, replace(spec, stride=STRIDES[-1]), scheme="default", split="val")
    train = cut_windows(tracks, spec, scheme="default", split="train")
    train_target = metrics.window_targets(train.future_crossing)
    target = metrics.window_targets(windows.future_crossing)
    known = target != -1
    clip, start = np.asarray(windows.clip)[known], np.asarray(windows.start)[known]
    header = ["network", *(f"Platt, stride {s}" for s in STRIDES), "temperature, stride 2", "Platt on train", "floor"]
    lines = ["| checkpoint | " + " | ".join(header) + " |", "|---|" + "---|" * len(header)]
    loco_header = ["network", "Platt on val, leave one clip out", "shift on val, leave one clip out",
                   "logit - log(pos_weight)", "Platt on train", "floor"]
    loco_lines = ["| checkpoint | " + " | ".join(loco_header) + " |", "|---|" + "---|" * len(loco_header)]
    for path in args.checkpoints:
        model, config = model_from_checkpoint(load_checkpoint(path))
        model.set_calibration(1.0, 0.0)  # the network's own logits, whatever the checkpoint records
        logit = predict_windows(model, config, windows, horizon=spec.horizon).crossing_logit
        score = metrics.window_scores(logit)[known]
        train_score = metrics.window_scores(predict_windows(model, config, train, horizon=spec.horizon).crossing_logit)
        train_map = calibration.fit_platt(train_score, train_target)
        result = held_out(score, target[known], clip, start, train_map)
        cells = [f"{np.nanmean(v):.3f} ± {np.nanstd(v):.3f}" for v in result.values()]
        lines.append(f"| {path.name} | " + " | ".join(cells) + " |")
        loco = leave_one_clip_out(score, target[known], clip, start, train_map, pos_weight=config.loss.pos_weight)
        loco_lines.append(f"| {path.name} | " + " | ".join(f"{v:.3f}" for v in loco.values()) + " |")
    n16 = int((start % STRIDES[0] == 0).sum())
    text = ("# Choosing the crossing calibration on val (ptinet protocol, JAAD default split, 1.5 s windows)\n\n"
            + __doc__.split("\n\n")[2].strip().replace("\n", " ") + "\n\n"
            + f"Val: {n16} protocol windows ({int(known.sum())} at stride 2, {len(np.unique(clip))} clips), "
            f"positive rate {float(target[known][start % STRIDES[0] == 0].mean()):.3f}; held-out ECE mean ± sd over "
            f"{ROUNDS} clip halves (`python experiments/jaad/calibration_val.py`).\n\n" + "\n".join(lines) + "\n\n"
            + __doc__.split("\n\n")[3].strip().replace("\n", " ") + "\n\n"
            + f"ECE over the {n16} val protocol windows; floor: mean of {ROUNDS} draws.\n\n"
            + "\n".join(loco_lines) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
