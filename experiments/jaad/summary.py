"""``python experiments/jaad/summary.py RESULTS_DIR``: experiments/jaad/summary.md from the ``ptinet evaluate``
JSON files (``eval_<split>_ptinet.json``, ``eval_<split>_pie.json``): the model beside constant velocity
(same windows, same run) and the paper's figures, and the intention metrics beside the baselines.

One training run is one draw (issue 20), so the 1.5 s model's figures are the mean [min, max] over its
seeds: seed 0 is ``eval_<split>_<protocol>.json`` / ``val_<split>_ptinet.json``, seed k (the studies ``default``,
``ptinet70``) ``eval_<split>_s<k>_<protocol>.json`` / ``val_<split>_s<k>_ptinet.json``; every table says how many
seeds a row has, and changes against constant velocity are those of the mean.

The model is the one trained for 1.5 s; an alternative trained for one horizon (ALTERNATIVES:
``eval_<split>_<run>[_s<k>]_ptinet.json`` on test, ``val_<split>_<run>[_s<k>]_ptinet.json`` on val, seeds as
above: the studies ``<split>_h05``, ``<split>_lh``) gives that horizon's figures of a split where the mean of its
seeds' val ADE there is lower than the 1.5 s model's mean: validation chooses, by this rule, and the table of val
figures says how and on how many seeds."""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from pipeline.atomic import write_text_atomic

SPLITS = ("default", "ptinet70")
SETS = ("0.5s", "1.0s", "1.5s")
PAPER = {"ADE": (11.25, 22.26, 42.05), "FDE": (20.60, 46.30, 98.23)}  # PTINet, JAAD, full model
INTENTION = ("majority_class", "logistic_regression", "model")
# ``eval_<split>_all[_s<k>]_ptinet.json``: the 1.5 s set-up also trained on the bystanders' windows (the study ptinet70_all)
ALL = "also trained on the bystanders' trajectories (--train-all-pedestrians)"
ALTERNATIVES = (  # run suffix, what it is, the window set it is for
    ("h05", "trained for 0.5 s", "0.5s"),  # `ptinet train --horizon 0.5`
    ("lh", "trained on the loss over 0.5, 1.0 and 1.5 s", "1.0s"),  # `--loss-horizon 0.5 --loss-horizon 1.0`
)


def rows(path: Path) -> dict:
    out = {}
    for r in json.loads(path.read_text(encoding="utf-8"))["results"]:
        if r["decoding"] == "deterministic":
            out[("model" if r["source"] == "checkpoint" else r["method"], r["window_set"])] = r
    return out


def seed_files(res: Path, stem: str, split: str, protocol: str) -> list[tuple[int, Path]]:
    """(seed, path) of a model's ``<stem>_<split>[_s<k>]_<protocol>.json``, by seed; [] where there are none. Seed 0's
    file names the row (a half-written family would otherwise show as fewer seeds), so the others need it."""
    first = res / f"{stem}_{split}_{protocol}.json"
    pattern = re.compile(rf"{stem}_{split}_s(\d+)_{protocol}\.json")
    more = [(int(m[1]), p) for p in res.glob(f"{stem}_{split}_s*_{protocol}.json") if (m := pattern.fullmatch(p.name))]
    if not first.exists():
        if more:
            raise ValueError(f"{res}: {', '.join(sorted(p.name for _, p in more))} without seed 0's {first.name}")
        return []
    return [(0, first), *sorted(more)]


def seed_rows(res: Path, stem: str, split: str, protocol: str) -> tuple[list[int], list[dict]]:
    """The seeds and their ``rows``; every seed's file must hold the same windows as seed 0's."""
    files = seed_files(res, stem, split, protocol)
    out = [rows(p) for _, p in files]
    for (_, p), r in zip(files[1:], out[1:]):
        for key, row in out[0].items():
            if key not in r or r[key]["n_windows"] != row["n_windows"]:
                got = r[key]["n_windows"] if key in r else "no row"
                raise ValueError(f"{p}: {key[0]} at {key[1]}: expected {row['n_windows']} windows as in "
                                 f"{files[0][1].name}, got {got}")
    return [seed for seed, _ in files], out


def evaluations(res: Path, protocol: str):
    """(split, seeds, their rows) of each split whose seed-0 ``eval_<split>_<protocol>.json`` exists."""
    for split in SPLITS:
        seeds, rs = seed_rows(res, "eval", split, protocol)
        if seeds:
            yield split, seeds, rs


def seeds_text(seeds: list[int]) -> str:
    return f"{len(seeds)} seed{'s' if len(seeds) > 1 else ''}: {', '.join(map(str, seeds))}"


def mean(vs: list[float]) -> float:
    return sum(vs) / len(vs)


def spread(vs: list, digits=2) -> str:
    """One value where all seeds agree (or there is one), else mean [min, max]."""
    if any(v is None for v in vs):
        return "n/a"
    if len(set(vs)) == 1:
        return f(vs[0], digits)
    return f"{f(mean(vs), digits)} [{f(min(vs), digits)}, {f(max(vs), digits)}]"


def table_row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def table_head(head: list[str]) -> list[str]:
    return [table_row(head), "|" + "|".join("---" for _ in head) + "|"]


def f(v, digits=2) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def with_change(vs: list[float], ref: float) -> str:
    """``vs`` over the seeds (``spread``) and the change of their mean against ``ref`` in per cent."""
    return f"{spread(vs)} ({100 * (mean(vs) - ref) / ref:+.1f} %)"


def trajectory_of(rs: list[dict], name: str, metric: str, s: str) -> list[float]:
    return [r[(name, s)]["trajectory"][metric] for r in rs]


def against_cv(rs: list[dict], metric: str, s: str) -> str:
    """The model's ``metric`` at window set ``s`` over the seeds, and the change of its mean against the mean
    of constant velocity in the same files."""
    return with_change(trajectory_of(rs, "model", metric, s), mean(trajectory_of(rs, "constant_velocity", metric, s)))


def inputs(r: dict, name: str) -> str:
    """The input set a method's rows name (``model.network.config.INPUT_SETS``)."""
    return next((row.get("inputs", "n/a") for (n, _), row in r.items() if n == name), "n/a")


def trajectory(res: Path) -> list[str]:
    head = ["split", "method", "inputs", "seeds", *(f"ADE {s}" for s in SETS), *(f"FDE {s}" for s in SETS)]
    out = table_head(head)
    for split, seeds, rs in evaluations(res, "ptinet"):
        out.append(table_row([split, "constant_velocity", inputs(rs[0], "constant_velocity"), "",
                              *(spread(trajectory_of(rs, "constant_velocity", m, s)) for m in ("ADE", "FDE")
                                for s in SETS)]))
        out.append(table_row([split, "model", inputs(rs[0], "model"), seeds_text(seeds),
                              *(against_cv(rs, m, s) for m in ("ADE", "FDE") for s in SETS)]))
        all_seeds, all_rs = seed_rows(res, "eval", f"{split}_all", "ptinet")
        if all_seeds:  # the set-up val chose for the trajectory (issue 27, tries_ptinet.md): one more row
            out.append(table_row([split, f"model {ALL}", inputs(all_rs[0], "model"), seeds_text(all_seeds),
                                  *(against_cv(all_rs, m, s) for m in ("ADE", "FDE") for s in SETS)]))
        for run, what, chosen_at in chosen(res, split):  # only where validation chose it
            alt_seeds, alt_rs = seed_rows(res, "eval", f"{split}_{run}", "ptinet")
            out.append(table_row([split, f"model {what}", inputs(alt_rs[0], "model"), seeds_text(alt_seeds), *(
                against_cv(alt_rs, m, s) if s == chosen_at else "-" for m in ("ADE", "FDE") for s in SETS)]))
        n = ", ".join(f"{s}: {rs[0][('model', s)]['n_windows']}" for s in SETS)
        out.append(f"| {split} | windows | | | {n} |" + " |" * 5)
    out.append("| ptinet70 (paper) | PTINet full model | annotated + frames + flow | | "
               + " | ".join(f(v) for m in ("ADE", "FDE") for v in PAPER[m]) + " |")
    return out


def compared(res: Path, split: str):
    """(run, what, window set, its seeds and their val figures there, the 1.5 s model's seeds and theirs, whether
    validation chose it: the mean val ADE below the 1.5 s model's) for each alternative with val and test files."""
    seeds, base_rows = seed_rows(res, "val", split, "ptinet")
    for run, what, s in ALTERNATIVES:
        alt_seeds, alt_rows = seed_rows(res, "val", f"{split}_{run}", "ptinet")
        test_seeds = [seed for seed, _ in seed_files(res, "eval", f"{split}_{run}", "ptinet")]
        if alt_seeds and test_seeds and alt_seeds != test_seeds:  # chosen on some seeds, shown on others
            raise ValueError(f"{res}: {split}_{run} has val files for seeds {alt_seeds}, test files for {test_seeds}")
        if alt_seeds and seeds and test_seeds:
            base = {m: trajectory_of(base_rows, "model", m, s) for m in ("ADE", "FDE")}
            alt = {m: trajectory_of(alt_rows, "model", m, s) for m in ("ADE", "FDE")}
            yield run, what, s, alt_seeds, alt, seeds, base, mean(alt["ADE"]) < mean(base["ADE"])


def chosen(res: Path, split: str):
    """(run, what, window set) of the alternatives validation chose."""
    return [(run, what, s) for run, what, s, *_, is_chosen in compared(res, split) if is_chosen]


def validation(res: Path) -> list[str]:
    """What chose each alternative, or not: its val figures and the 1.5 s model's at its window set."""
    out = table_head(["split", "horizon", "model", "seeds", "val ADE (vs the 1.5 s model's mean)",
                      "val FDE (vs the 1.5 s model's mean)", "chosen", "judged on"])
    for split in SPLITS:
        for run, what, s, alt_seeds, alt, seeds, base, alt_chosen in compared(res, split):
            judged = (f"val ADE at {s}: {'1 seed' if len(alt_seeds) == 1 else f'the mean of {len(alt_seeds)} seeds'} "
                      f"against the mean of {len(seeds)}")
            out.append(table_row([split, s, "trained for 1.5 s", seeds_text(seeds), *(
                f"{spread(base[m])} (+0.0 %)" for m in ("ADE", "FDE")), "no" if alt_chosen else "yes", judged]))
            out.append(table_row([split, s, what, seeds_text(alt_seeds), *(
                with_change(alt[m], mean(base[m])) for m in ("ADE", "FDE")), "yes" if alt_chosen else "no", judged]))
    return out


def intention(res: Path) -> list[str]:
    head = ["split", "horizon", "method", "inputs", "seeds", "threshold", "F1 step", "F1 window", "bal. acc. step",
            "ROC-AUC step", "AP step", "positive rate step", "positive rate window"]
    out = table_head(head)
    for split, seeds, rs in evaluations(res, "ptinet"):
        for s in SETS:
            for name in INTENTION:
                per = [(r[(name, s)]["intention"]["per_step"], r[(name, s)]["intention"]["per_window"]) for r in rs]
                out.append(table_row([
                    split, s, name, inputs(rs[0], name), seeds_text(seeds) if name == "model" else "",
                    spread([r[(name, s)].get("threshold") for r in rs], 3),
                    spread([st["f1"] for st, _ in per], 3), spread([w["f1"] for _, w in per], 3),
                    *(spread([st[k] for st, _ in per], 3) for k in ("balanced_accuracy", "roc_auc", "average_precision",
                                                                    "positive_rate")),
                    spread([w["positive_rate"] for _, w in per], 3)]))
    return out


def pie(res: Path) -> list[str]:
    head = ["split", "method", "inputs", "seeds", "N", "MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"]
    out = table_head(head)
    for split, seeds, rs in evaluations(res, "pie"):
        for (name, s), r in rs[0].items():
            if r.get("trajectory"):
                out.append(table_row([split, name, r.get("inputs", "n/a"), seeds_text(seeds) if name == "model" else "",
                                      str(r["n_windows"]), *(spread([x[(name, s)]["trajectory"][k] for x in rs], 0)
                                                             for k in ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE"))]))
    return out


def main() -> None:
    res = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("experiments/jaad")
    text = "\n".join([
        "# JAAD, annotations only (trajectory + context, no frames or flow)", "",
        "Test sets, deterministic decoding; constant velocity on the same windows in the same run "
        "(percentages: the model against it). Paper figures: PTINet full model (frames + flow), ptinet70 split.", "",
        "One training run is one draw: the model trained for 1.5 s is given as the mean [min, max] over the seeds "
        "named in its row (the same command with `--seed k`), and its change against constant velocity is that of "
        "the mean; a single value is one all seeds agree on. The alternatives trained for one horizon are given the "
        "same way, over the seeds in their rows.", "",
        "## Trajectory (ptinet protocol, pixels)", "", *trajectory(res), "",
        "Each horizon's model is the one of lower ADE there on the val split (ptinet protocol), an alternative "
        "being chosen where the mean of its seeds' val ADE is below the mean of the 1.5 s model's seeds:", "",
        *validation(res), "",
        "## Intention (ptinet protocol, pooled over the whole test set)", "",
        "Each method's crossing threshold is the one of best per-step F1 on the val split "
        "(`ptinet evaluate --threshold val`), then applied to test unchanged.", "", *intention(res), "",
        "## pie protocol (obs 15, 45 frames, all pedestrians)", "", *pie(res), ""])
    out = res / "summary.md"
    write_text_atomic(out, text)
    print(text)


if __name__ == "__main__":
    main()
