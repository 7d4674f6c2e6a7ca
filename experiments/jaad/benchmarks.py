"""``python experiments/jaad/benchmarks.py DIR --out benchmarks.md``: the standard benchmarks' table from the
``ptinet evaluate`` JSON files in DIR (``eval_<protocol>_<inputs>_<run>.json``, written by
the studies that score test (``python experiments/run_study.py``); ``<run>`` is ``s<seed>`` for the runs trained on the pie protocol's
windows, ``pcpa-all-s<seed>`` / ``pcpa-beh-s<seed>`` for those trained on the PCPA samples of JAAD_all /
JAAD_beh, or a name such as ``ptinet-windows`` for another model): each model's mean over its seeds with
the smallest and largest beside it, the baselines of the same run, and the published rows with their
input sets. The README's headline tables, chosen rows of these, are experiments/tables.py's."""
from __future__ import annotations

import argparse
import csv
import json
import re
from collections import defaultdict
from pathlib import Path

from model import zoo
from model.network.checkpoint import CheckpointError, load_checkpoint
from model.evaluation.report import PUBLISHED
from pipeline.atomic import write_text_atomic
from pipeline.resume import sha256_file

ROOT = Path(__file__).resolve().parents[2]  # the checkout: run_study.py evaluates from there, so reports name paths from it
PIE_METRICS = ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE")
PCPA_METRICS = ("accuracy", "roc_auc", "f1", "precision", "recall")
PCPA_SETS = ("JAAD_beh", "JAAD_all")
NAME = re.compile(r"eval_(?P<protocol>ptinet|pie|pcpa)_(?P<inputs>observable|annotated)_"
                  r"(?:(?:(?P<on>[a-z0-9-]+)-)?(?P<seed>s\d+)|(?P<name>[a-z0-9-]+))\.json")
TRAINED_ON = {None: "pie windows", "ptinet": "ptinet windows", "pcpa-all": "PCPA samples of JAAD_all", "pcpa-beh": "PCPA samples of JAAD_beh",
              "pcpa-beh-e10t0": "PCPA samples of JAAD_beh, 10 epochs, no trajectory loss (tries.md)",
              "pcpa-all-e10": "PCPA samples of JAAD_all, 10 epochs (tries.md)",
              "pcpa-all-e20": "PCPA samples of JAAD_all, 20 epochs (tries.md)",
              "pcpa-all-obs15": "PCPA samples of JAAD_all observing 15 frames, 20 epochs",
              "pcpa-all-e20j": "PCPA samples of JAAD_all, 20 epochs, intention decoder reads the decoded trajectory (tries.md)",
              "pcpa-all-e20ju": "PCPA samples of JAAD_all, 20 epochs, intention decoder reads the decoded trajectory, "
                                "crossing BCE unweighted (tries.md)",
              "pcpa-all-e20jus": "PCPA samples of JAAD_all, 20 epochs, intention decoder reads the decoded trajectory, "
                                 "crossing BCE unweighted, one crossing logit a sample (tries.md)",
              "pcpa-beh-ft-e20j": "PCPA samples of JAAD_beh, fine-tuned at lr 1e-4 from pcpa-all-e20j (tries.md)",
              "pie-e10es": "pie windows, 10 epochs, F at every decoder step (tries.md)",
              "pie-e20es": "pie windows, 20 epochs, F at every decoder step (tries.md)",
              "pie-e30es": "pie windows, 30 epochs, F at every decoder step (val_pie-e30es.md)",
              "ptinet-e20es-rc": "ptinet windows, 20 epochs, F at every decoder step, the trajectory reading the "
                                 "crossing head (reads_crossing.md)",
              "ptinet-e20es": "ptinet windows, 20 epochs, F at every decoder step (tries_ptinet.md)",
              "ptinet-e20esj": "ptinet windows, 20 epochs, F at every decoder step, intention decoder reads the "
                               "decoded trajectory (tries_ptinet.md)",
              "ptinet-all": "ptinet windows and the bystanders' trajectories, --train-all-pedestrians (tries_ptinet.md)",
              "realtime": "ptinet windows, --preset realtime: 64 units, one layer per encoder (tries_ptinet.md)"}


def runs(folder: Path) -> dict[str, dict[tuple[str, str], dict[str, dict]]]:
    """protocol -> (input set, trained on) -> run -> the evaluation's JSON."""
    out: dict = defaultdict(lambda: defaultdict(dict))
    for path in sorted(folder.glob("eval_*.json")):
        m = NAME.fullmatch(path.name)
        if m:
            e = json.loads(path.read_text(encoding="utf-8"))
            if not e["protocol"].get("published", True):  # never beside the published rows (docs/PROTOCOLS.md)
                continue
            trained_on = TRAINED_ON.get(m["on"], str(m["on"])) if m["seed"] else m["name"].replace("-", " ")
            out[m["protocol"]][(m["inputs"], trained_on)][m["seed"] or m["name"]] = e
    return out


def spread(values: list[float], digits: int) -> str:
    """The mean, with min and max beside it when there is more than one value."""
    mean = sum(values) / len(values)
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


def spread_of(rows: list[dict], key: str, digits: int) -> str:
    """:func:`spread` of the per-window intention metric ``key`` over ``rows``; "-" where a report predates it."""
    values = [r["intention"]["per_window"].get(key) for r in rows if r["intention"]]
    if not values or any(v is None for v in values):
        return "-"
    return spread(values, digits)


def first_scored(reports: list[dict], name: str) -> dict:
    """``name``'s rows by window set from the first report that scored it (a baseline added later is in the
    reports made since), or {}."""
    scored = ({r["window_set"]: r for r in e["results"] if r["method"] == name} for e in reports)
    return next(filter(None, scored), {})


# the calibration columns (model/network/calibration.py): F1 at p >= 0.5 beside F1 at the val threshold, and ECE
CALIBRATION = (("f1_at_0.5", "F1@0.5"), ("ece", "ECE"))


def _recorded_calibration() -> dict[str, bool]:
    """sha256 -> whether the checkpoint carries a calibration, for each lab checkpoint in checkpoints.tsv."""
    record = Path(__file__).with_name("checkpoints.tsv")
    if not record.is_file():
        return {}
    with open(record, newline="", encoding="utf-8") as fh:
        return {row["sha256"]: row["calibrated"] == "True" for row in csv.DictReader(fh, delimiter="\t")}


RECORDED_CALIBRATION = _recorded_calibration()


def committed_file(about: dict) -> Path | None:
    """The committed checkpoint a report's ``checkpoint`` record names: the file at its path (from the checkout,
    :data:`ROOT`) with its sha256, or the zoo model of that sha256 (a checkpoint moved into the zoo); else None."""
    path = ROOT / about["path"]
    if path.is_file() and sha256_file(path) == about["sha256"]:
        return path
    return next((m.path for m in zoo.models().values() if m.card["sha256"] == about["sha256"]), None)


def calibrated(e: dict) -> bool | None:
    """Whether the report's checkpoint was scored with a crossing calibration: the report's own record, or,
    for a report from before it kept one, checkpoints.tsv's row or the committed checkpoint of the sha256 it
    names (:func:`committed_file`); None where none says."""
    about = e["checkpoint"]
    if "calibration" in about:
        return about["calibration"] is not None
    recorded = RECORDED_CALIBRATION.get(about["sha256"])
    if recorded is not None:  # a checkpoint that left the tree: checkpoints.tsv kept whether it was calibrated
        return recorded
    path = committed_file(about)
    if path is None:
        return None
    try:
        return load_checkpoint(path).get("calibration") is not None
    except CheckpointError:  # the same bytes, but a format this code no longer reads
        return None


def calibrated_count(evaluations: dict[str, dict]) -> str:
    """"k/n": k of the row's n runs scored with a calibration; "?" when one of them cannot be told."""
    found = [calibrated(e) for e in evaluations.values()]
    return "?" if None in found else f"{sum(found)}/{len(found)}"


CALIBRATED_TEXT = ("calibrated: how many of the row's runs were scored with the crossing calibration fitted on val "
                   "(`ptinet calibrate`; the report's record, or for a report older than that record the committed "
                   "checkpoint of the sha256 it names; '?' where neither tells)")


def table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


def model_rows(evaluations: dict[str, dict], window_set: str) -> list[dict]:
    return [next(r for r in e["results"] if r["source"] == "checkpoint" and r["window_set"] == window_set
                 and r["decoding"] == "deterministic") for _, e in sorted(evaluations.items())]


def windows_line(e: dict) -> str:
    split = e["data"]["split"]
    return "; ".join(f"{w['label']}: {w['n_windows'][split]} windows (index hash {w['index_hash'][split]})"
                     for w in e["window_sets"])


def pie_section(by_inputs: dict) -> list[str]:
    rows, first = [], None
    for (inputs, trained_on), evaluations in sorted(by_inputs.items(), reverse=True):
        first = first or next(iter(evaluations.values()))
        found = model_rows(evaluations, "45f")
        rows.append([f"ours, trained on {trained_on} ({len(found)} run{'s' * (len(found) > 1)})", inputs,
                     "deterministic", *(spread([r["trajectory"][m] for r in found], 0) for m in PIE_METRICS)])
    for r in first["results"]:
        if r["source"] == "baseline" and r["trajectory"] and r["method"] != "stationary":
            rows.append([r["method"], r["inputs"], r["decoding"], *(f"{r['trajectory'][m]:.0f}" for m in PIE_METRICS)])
    for method, pub in PUBLISHED["jaad"].items():
        if pub["protocol"] == "pie":
            rows.append([f"published: {method}", pub["inputs"], pub["decoding"],
                         *(f"{pub['metrics'][m]:.0f}" if m in pub["metrics"] else "-" for m in PIE_METRICS)])
    return ["## pie protocol: JAAD test (default split), every pedestrian, px²", "",
            f"Windows: {windows_line(first)}. Ours: mean over the seeds [min, max].", "",
            *table(["method", "inputs", "decoding", *PIE_METRICS], rows), ""]


def ptinet_section(by_inputs: dict) -> list[str]:
    sets, rows, first = ("0.5s", "1.0s", "1.5s"), [], None
    crossing = (("roc_auc", "AUC"), ("f1", "F1"), *CALIBRATION)
    for (inputs, trained_on), evaluations in sorted(by_inputs.items(), reverse=True):
        first = first or next(iter(evaluations.values()))
        found = {s: model_rows(evaluations, s) for s in sets}
        rows.append([f"ours, trained on {trained_on} ({len(evaluations)} run{'s' * (len(evaluations) > 1)})", inputs,
                     *(spread([r["trajectory"][m] for r in found[s]], 2) for m in ("ADE", "FDE") for s in sets),
                     *(spread_of(found["1.5s"], k, 2) for k, _ in crossing), calibrated_count(evaluations)])
    reports = [e for _, evaluations in sorted(by_inputs.items(), reverse=True) for _, e in sorted(evaluations.items())]
    for name in ("constant_velocity", "majority_class", "logistic_regression_observable", "logistic_regression"):
        found = first_scored(reports, name)
        if not found:
            continue
        rows.append([name + (" (always crossing)" if name == "majority_class" else ""), found["1.5s"]["inputs"], *(
            f"{found[s]['trajectory'][m]:.2f}" if found[s]["trajectory"] else "-" for m in ("ADE", "FDE") for s in sets),
            *(spread_of([found["1.5s"]], k, 2) for k, _ in crossing), "-"])
    head = ["method", "inputs", *(f"{m} {s}" for m in ("ADE", "FDE") for s in sets),
            *(f"{label} window 1.5s" for _, label in crossing), "calibrated"]
    return ["## ptinet protocol: JAAD test (default split), behavioural pedestrians, px", "",
            f"Windows: {windows_line(first)}. The project's own protocol (docs/PROTOCOLS.md); the paper's PTINet "
            "figures are on ptinet70 (README). Ours: mean over the seeds [min, max]. Crossing per window at 1.5 s: "
            "F1 at each method's threshold of best F1 on val, F1@0.5 at probability >= 0.5, ECE over 15 bins "
            f"('-': scored before these metrics existed); {CALIBRATED_TEXT}.", "",
            *table(head, rows), ""]


# PCPA's own samples observe 16 frames; a model that observes fewer (the pie-window models' 15, pcpa-all-obs15)
# is scored on samples of its own length, more of them (model/windows/pcpa.py: the step is 2 at 15 frames, 3 at 16)
PCPA_OBS_LEN = 16


def obs_len(e: dict) -> int:
    return e["window_sets"][0]["spec"]["obs_len"]


def pcpa_section(by_inputs: dict) -> list[str]:
    rows, other_lengths = [], {}
    metrics = (("roc_auc", "AUC"), ("f1", "F1"))
    for (inputs, trained_on), evaluations in sorted(by_inputs.items(), reverse=True):
        cells = [spread_of(model_rows(evaluations, s), k, 2) for s in PCPA_SETS for k, _ in metrics]
        cells += [spread_of(model_rows(evaluations, "JAAD_all"), k, 2) for k, _ in CALIBRATION]
        n, lengths = len(evaluations), sorted({obs_len(e) for e in evaluations.values()})
        scored_on = "".join(f", scored on {k}-frame samples" for k in lengths if k != PCPA_OBS_LEN)
        other_lengths.update({obs_len(e): e for e in evaluations.values() if obs_len(e) != PCPA_OBS_LEN})
        rows.append([f"ours, trained on {trained_on} ({n} run{'s' * (n > 1)}){scored_on}", inputs, *cells,
                     calibrated_count(evaluations)])
    # the baselines are scored on the benchmark's own samples, which most rows share
    reports = [e for _, evaluations in sorted(by_inputs.items(), reverse=True) for _, e in sorted(evaluations.items())
               if obs_len(e) == PCPA_OBS_LEN]
    for name in ("majority_class", "logistic_regression_observable", "logistic_regression"):
        found = {s: r for s, r in first_scored(reports, name).items() if r["intention"]}
        if found:
            rows.append([name, found[PCPA_SETS[0]]["inputs"],
                         *(spread_of([found[s]], k, 2) for s in PCPA_SETS for k, _ in metrics),
                         *(spread_of([found["JAAD_all"]], k, 2) for k, _ in CALIBRATION), "-"])
    for method, pub in PUBLISHED["jaad"].items():
        if pub["protocol"] == "pcpa":
            rows.append([f"published: {method}", pub["inputs"], *(
                f"{pub['metrics'][k]:.2f}" if k in pub["metrics"] else "-"
                for s in PCPA_SETS for k in (f"AUC {s}", f"F1 {s}")), "-", "-", "-"])
    head = ["method", "inputs", *(f"{m} {s}" for s in PCPA_SETS for _, m in metrics),
            *(f"{label} JAAD_all" for _, label in CALIBRATION), "calibrated"]
    samples = f"Samples ({PCPA_OBS_LEN} frames observed, the benchmark's): {windows_line(reports[0])}" + "".join(
        f"; the rows scored on {k}-frame samples: {windows_line(e)}" for k, e in sorted(other_lengths.items()))
    return ["## PCPA crossing benchmark: JAAD test (default split)", "",
            f"{samples}. A sample's score is the highest crossing probability over the next "
            "60 frames; F1 at each method's threshold of best per-sample F1 on val's samples, F1@0.5 at probability "
            f">= 0.5, ECE over 15 bins; {CALIBRATED_TEXT}. Ours: mean over the seeds [min, max].", "",
            *table(head, rows), ""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    found = runs(args.folder)
    parts = ["# Standard benchmarks on JAAD", "",
             "Produced by `python experiments/run_study.py` (the studies that score test; 2-core CPU). Every row names the inputs its method "
             "needs: `observable` is what a vehicle has online (boxes, its own motion), `annotated` adds the "
             "annotated behaviour, scene and attributes.", ""]
    sections = [make(found[p]) for p, make in (("pie", pie_section), ("ptinet", ptinet_section),
                                                 ("pcpa", pcpa_section)) if p in found]
    text = "\n".join(parts + [line for section in sections for line in section])
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
