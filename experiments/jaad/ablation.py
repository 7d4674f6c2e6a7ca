"""The ablation table: ``python experiments/jaad/ablation.py EVAL_DIR RUNS_DIR --out ablation.md``.

EVAL_DIR holds one ``ptinet evaluate --json`` file per run (``<run>.json``, the default split's
validation set, ptinet protocol, deterministic decoding); RUNS_DIR the run folders, whose
``metrics.jsonl`` give wall time and samples/s. Each row says what changed against the row it
is compared with; constant velocity is scored on the same windows in each file.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.atomic import write_text_atomic

ROWS = (  # run, what it is, compared with
    ("p0_paper", "the paper's set-up at CPU size: VAE encoders, velocity output, RMSE, stride 16, "
                 "crossing-in-obs windows dropped", None),
    ("p1_residual", "+ output = correction to constant velocity", "p0_paper"),
    ("p2_novae", "+ plain LSTM encoders (no VAE)", "p1_residual"),
    ("p3_dense", "+ train stride 8, crossing-in-obs windows kept", "p2_novae"),
    ("p4_displacement", "+ displacement loss instead of RMSE", "p3_dense"),
    ("p5_onset", "+ intention BCE on onset windows only, positives x4", "p4_displacement"),
    ("p6_mirror", "+ mirror augmentation", "p5_onset"),
    ("p7_weight", "+ trajectory loss weight 10", "p6_mirror"),
    ("reference", "+ best.pt by val ADE: the reference of the one-change rows below", "p7_weight"),
    ("default", "+ train stride 2 (4x the windows): **the chosen configuration**", "reference"),
    ("c_vae", "reference, VAE encoders", "reference"),
    ("c_multihorizon", "reference, multi-horizon training (futures down to 0.5 s)", "reference"),
    ("c_box_last", "reference, encoder boxes relative to the last observed box", "reference"),
    ("c_velocity", "reference, velocity output (no constant-velocity base)", "reference"),
    ("c_dropout", "reference, dropout 0.2 on the features", "reference"),
    ("c_noego", "reference, no ego-vehicle input", "reference"),
    ("c_nobehaviour", "reference, no behaviour input", "reference"),
    ("c_noscene", "reference, no scene input", "reference"),
    ("c_noattributes", "reference, no attributes input", "reference"),
    ("c_nocontext", "reference, no context at all (trajectory only)", "reference"),
    ("c_appearance", "reference, appearance input (facing left/right/front/back, clothes, bags)", "reference"),
    ("c_all_pedestrians", "reference, bystanders added to the training windows (2.7x the windows)", "reference"),
    ("c_lr2", "reference, Adam lr 2e-3", "reference"),
    ("c_weight_decay0", "reference, no weight decay (1e-4 otherwise)", "reference"),
    ("c_batch64", "reference, batch 64 at lr 2e-3", "reference"),
    ("c_hidden64", "reference, hidden 64 (encoders and decoders)", "reference"),
    ("c_seed1", "reference, seed 1 (run-to-run spread)", "reference"),
    ("c_seed2", "reference, seed 2 (run-to-run spread)", "reference"),
    ("c_loss_horizons", "reference, trajectory loss averaged over the first 0.5 s, 1.0 s and 1.5 s", "reference"),
    ("c_loss_horizons_seed1", "the same, seed 1", "c_seed1"),
    ("c_loss_horizons_seed2", "the same, seed 2", "c_seed2"),
    ("default_h05", "default, trained for 0.5 s (`--horizon 0.5`): **the 0.5 s figures**; past 0.5 s its decoder "
                    "runs beyond its training", "default"),
    ("d_horizon10", "default, trained for 1.0 s; past 1.0 s beyond its training", "default"),
    ("d_epochs15", "default, 15 epochs", "default"),
    ("d_seed1", "default, seed 1 (run-to-run spread)", "default"),
    ("d_horizon10_seed1", "d_horizon10, seed 1", "d_seed1"),
    ("default_lh", "default, trajectory loss averaged over the first 0.5 s, 1.0 s and 1.5 s (`--loss-horizon 0.5 "
                   "--loss-horizon 1.0`): **the 1.0 s figures** where val chose it (summary.md)", "default"),
    ("d_loss_horizons_seed1", "the same, seed 1", "d_seed1"),
    ("d_noscene", "default, no scene input", "default"),
    ("d_noscene_seed1", "the same, seed 1", "d_seed1"),
    ("d_every_step", "default, F fed to the decoders at every step (`--decoder-feature every_step`)", "default"),
    ("d_every_step_seed1", "the same, seed 1", "d_seed1"),
    ("d_lambda30", "default, trajectory loss weight 30", "default"),
    ("d_lambda30_seed1", "the same, seed 1", "d_seed1"),
    ("d_every_step_epochs5", "d_every_step in 5 epochs, as its val ADE rose after epoch 4 of 10", "default"),
    ("d_every_step_epochs5_seed1", "the same, seed 1", "d_seed1"),
)
SETS = ("0.5s", "1.0s", "1.5s")


def scores(path: Path) -> dict:
    """{(method, window_set): row} of the deterministic rows of one evaluation."""
    data = json.loads(path.read_text(encoding="utf-8"))
    out = {}
    for r in data["results"]:
        if r["decoding"] != "deterministic":
            continue
        name = "model" if r["source"] == "checkpoint" else r["method"]
        out[(name, r["window_set"])] = r
    return out


def timing(run: Path) -> tuple[float, float]:
    """(wall seconds of all epochs, mean samples/s) from a run's metrics.jsonl."""
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text(encoding="utf-8").splitlines()]
    wall = sum(r["time_s"] for r in rows)
    return wall, sum(r["samples_per_s"] for r in rows) / len(rows)


def fmt(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def table(eval_dir: Path, runs: Path) -> str:
    header = ["run", "change", *(f"ADE {s}" for s in SETS), *(f"FDE {s}" for s in SETS), "F1 step 1.5s",
              "AUC step 1.5s", *(f"vs compared: ADE {s}" for s in SETS), "wall s", "samples/s"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    found = {name: scores(eval_dir / f"{name}.json") for name, _, _ in ROWS if (eval_dir / f"{name}.json").exists()}
    cv = next(iter(found.values()), {})
    cells = ["constant_velocity", "baseline, same windows"]
    cells += [fmt(cv.get(("constant_velocity", s), {}).get("trajectory", {}).get("ADE")) for s in SETS]
    cells += [fmt(cv.get(("constant_velocity", s), {}).get("trajectory", {}).get("FDE")) for s in SETS]
    lines.append("| " + " | ".join(cells + ["-"] * 7) + " |")
    for name, what, base in ROWS:
        if name not in found:
            lines.append(f"| {name} | {what} | not run |" + " |" * (len(header) - 3))
            continue
        s = found[name]
        ade = [s[("model", w)]["trajectory"]["ADE"] for w in SETS]
        fde = [s[("model", w)]["trajectory"]["FDE"] for w in SETS]
        intent = (s[("model", "1.5s")].get("intention") or {}).get("per_step", {})
        delta = ["-"] * len(SETS)
        if base in found:
            for j, w in enumerate(SETS):
                ref = found[base][("model", w)]["trajectory"]["ADE"]
                delta[j] = f"{100 * (ade[j] - ref) / ref:+.1f} %"
        wall, sps = timing(runs / name)
        cells = [name, what, *map(fmt, ade), *map(fmt, fde), fmt(intent.get("f1")), fmt(intent.get("roc_auc")), *delta,
                 f"{wall:.0f}", f"{sps:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("eval_dir", type=Path)
    parser.add_argument("runs", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    text = ("# Ablations (JAAD default split, validation set, ptinet protocol, deterministic)\n\n"
            "2-core CPU, no GPU, two runs at a time (timings swing); every run 10 epochs unless named, hidden 128, "
            "batch 32, lr 1e-3, seed 0 unless named, 1 thread. Chosen by validation only; the test set never chose anything "
            "(it was scored for the reference while that was the chosen run, then for the final choice). "
            "Intention F1 at each run's own threshold of best F1 on this same val set "
            "(optimistic; test uses the val threshold). \"vs compared\": the change in ADE against the run named "
            "in ROWS (ablation.py); the seed rows show how much of a change is run-to-run spread.\n\n" + table(args.eval_dir, args.runs) + "\n")
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
