"""``python experiments/make_cards.py [--check]``: the model zoo's cards (``zoo/NAME.json``) from the lab's reports.

Each zoo model is one checkpoint of a study in ``experiments/jaad`` (:data:`ENTRIES`: the study, the role, why
val chose it). Its card takes the file's own test figures from the study's report whose ``checkpoint.sha256``
is the zoo file's, and the study's mean [min, max] over its seeds from all of the study's reports
(``experiments/jaad/benchmarks/eval_<protocol>_<inputs>_<study>-s<seed>.json``, the rows benchmarks.md
tabulates); the code commit from the checkpoint's own record (``code``), else the report's, else the entry's
note. Rerun it whenever those reports are rescored: the cards follow. ``--check`` writes nothing and exits 1
when a card differs from what the reports give (experiments/tests/test_make_cards.py runs the same check).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import NamedTuple

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from model.network.checkpoint import load_checkpoint  # noqa: E402
from model.serving.online import Predictor  # noqa: E402
from model.zoo import ZOO  # noqa: E402
from pipeline.atomic import write_text_atomic  # noqa: E402
from pipeline.resume import sha256_file  # noqa: E402

REPORTS = REPO / "experiments" / "jaad" / "benchmarks"


class Entry(NamedTuple):
    """One zoo model: ``name``, the study ``run`` (benchmarks.py's name for it) whose reports score it, and what the
    card says of it in words. ``code_note`` stands in for the code commit where neither the checkpoint nor its
    report records one."""

    name: str
    protocol: str
    inputs: str
    run: str
    task: str
    predicts: str
    role: str
    chosen: str
    code_note: str | None = None


PTINET_TASK = ("trajectory + crossing", "future boxes and per-step crossing probability of each tracked pedestrian")
ENTRIES = (
    Entry("ptinet-annotated", "ptinet", "annotated", "ptinet", *PTINET_TASK,
          "the joint model on the ptinet protocol from annotated inputs (the paper's setting, without frames or flow)",
          "main's set-up (the lean preset on ptinet windows), seeds 0-2; of the annotated tries on val at seeds 0 and 1 "
          "(experiments/jaad/tries_ptinet.md), each with a lower mean ADE at 1.5 s had a lower mean window AUC"),
    Entry("ptinet-observable", "ptinet", "observable", "ptinet-e20es-rc", *PTINET_TASK,
          "the same joint model from what a car has online (boxes and its own motion), its path following its "
          "crossing head",
          "ptinet-e20es (20 epochs, encoder features at every decoder step) with the trajectory decoder reading the "
          "crossing head (trajectory_reads_crossing), seed 1, the lowest val ADE at 1.5 s of its 3 seeds (30.77 px); "
          "the 3 seeds' val ADE 19.37 / 31.35 px at 1.0 / 1.5 s, against ptinet-e20es's 19.77-19.97 / 32.42-32.43 "
          "at seeds 0 and 1 (experiments/jaad/reads_crossing.md, tries_ptinet.md)"),
    Entry("realtime-observable", "ptinet", "observable", "realtime", *PTINET_TASK,
          "the real-time observable model, the one recommended for `ptinet stream` (64 units, one layer per encoder)",
          "--preset realtime's set-up on observable inputs, 3 seeds (experiments/jaad/run.sh realtime)"),
    Entry("pcpa-all-observable", "pcpa", "observable", "pcpa-all-e20jus", "crossing",
          "crossing of each tracked pedestrian within the next 60 frames (PCPA's sample score: the highest per-step "
          "crossing probability)",
          "the crossing model on the PCPA benchmark, trained on JAAD_all's samples from observable inputs",
          "pcpa-all-e20jus (one crossing logit a sample): mean val F1 on JAAD_all 0.734 against pcpa-all-e20ju's 0.732 "
          "at seeds 0 and 1 (experiments/jaad/tries.md), a difference well inside e20ju's own spread over seeds 0-3 "
          "(0.682-0.745)"),
    Entry("pie-observable", "pie", "observable", "pie-e30es", "trajectory",
          "future boxes of every tracked pedestrian",
          "the pie-protocol trajectory model from observable inputs",
          "30 epochs, encoder features at every decoder step (pie-e30es), seed 0, the best of its 3 seeds on val: val "
          "MSE@45 865, 875 and 901 against pie-e20es's 921-963 over seeds 0-3 (experiments/jaad/val_pie-e30es.md, "
          "val_spread.md)",
          code_note="not recorded: trained at 8d1b5f6 from a git archive; experiments/jaad/checks/same_training.sh "
                    "finds that commit's training bit-equal to d03f603's, at which seed 2 was trained"),
)

# (card metric name, window set, where in the result row, key, unit, digits): the columns benchmarks.md shows
PTINET_SETS = ("0.5s", "1.0s", "1.5s")
METRICS = {
    "ptinet": [*((f"{m} {s}", s, "trajectory", m, "px", 2) for m in ("ADE", "FDE") for s in PTINET_SETS),
               *((f"{label} window 1.5s", "1.5s", "per_window", k, "", 2)
                 for k, label in (("roc_auc", "AUC"), ("f1", "F1"), ("f1_at_0.5", "F1@0.5"), ("ece", "ECE")))],
    "pie": [(m, "45f", "trajectory", m, "px²", 0) for m in ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE")],
    "pcpa": [*((f"{label} {s}", s, "per_window", k, "", 2) for s in ("JAAD_beh", "JAAD_all")
               for k, label in (("roc_auc", "AUC"), ("f1", "F1"))),
             *((f"{label} JAAD_all", "JAAD_all", "per_window", k, "", 2)
               for k, label in (("f1_at_0.5", "F1@0.5"), ("ece", "ECE")))],
}
HEADLINE = {"ptinet": ["ADE 1.5s", "AUC window 1.5s"], "pie": ["MSE@45", "CF_MSE"],
            "pcpa": ["AUC JAAD_all", "F1 JAAD_all"]}


def study_reports(entry: Entry, folder: Path = REPORTS) -> dict[int, tuple[Path, dict]]:
    """seed -> (path, report) of every test report of ``entry``'s study."""
    name = re.compile(rf"eval_{entry.protocol}_{entry.inputs}_{re.escape(entry.run)}-s(\d+)\.json")
    found = {}
    for path in sorted(folder.glob("eval_*.json")):
        m = name.fullmatch(path.name)
        if m:
            found[int(m[1])] = (path, json.loads(path.read_text(encoding="utf-8")))
    if not found:
        raise SystemExit(f"{entry.name}: no report of study {entry.run!r} in {folder}")
    return found


def model_row(report: dict, window_set: str) -> dict:
    """The report's row of its checkpoint (deterministic decoding) on ``window_set``, as benchmarks.py reads it."""
    return next(r for r in report["results"] if r["source"] == "checkpoint" and r["window_set"] == window_set
                and r["decoding"] == "deterministic")


def figure(report: dict, window_set: str, where: str, key: str) -> float:
    row = model_row(report, window_set)
    return float(row["trajectory"][key] if where == "trajectory" else row["intention"][where][key])


def reads_online(predictor: Predictor) -> dict:
    """What an update must carry for the model, in the raw codes' widths (model/serving/online.py)."""
    per_track_frame = {"box": 4, **{g: len(c) for g, c in predictor.groups.items()}}
    return {"observed_frames": predictor.obs_len,
            "per_track_and_frame": per_track_frame,
            "per_track": {"attributes": len(predictor.attributes)} if predictor.attributes is not None else {},
            "per_frame": {"ego": len(predictor.ego)} if predictor.ego is not None else {},
            "image_size": [int(v) for v in predictor.image_size],
            "predicts_frames": predictor.horizon}


def _relative(path: Path) -> str:
    return path.resolve().relative_to(REPO).as_posix()


def card(entry: Entry, zoo: Path = ZOO, folder: Path = REPORTS) -> dict:
    """``entry``'s card from its zoo file and its study's reports."""
    path = zoo / f"{entry.name}.pt"
    sha = sha256_file(path)
    reports = study_reports(entry, folder)
    own = [(seed, p, r) for seed, (p, r) in reports.items() if r["checkpoint"]["sha256"] == sha]
    if len(own) != 1:
        raise SystemExit(f"{entry.name}: {len(own)} reports of study {entry.run!r} score {path} (sha256 {sha}); "
                         "expected exactly one")
    seed, own_path, own_report = own[0]
    ckpt = load_checkpoint(path)
    config = ckpt["config"]
    if (config["protocol"], config["inputs"]) != (entry.protocol, entry.inputs):
        raise SystemExit(f"{entry.name}: {path} was trained on protocol {config['protocol']!r} with inputs "
                         f"{config['inputs']!r}, expected {entry.protocol!r} and {entry.inputs!r}")
    metrics = []
    for name, window_set, where, key, unit, digits in METRICS[entry.protocol]:
        values = [figure(r, window_set, where, key) for _, (_, r) in sorted(reports.items())]
        metrics.append({"name": name, "window_set": window_set, "where": where, "key": key, "unit": unit,
                        "digits": digits, "file": figure(own_report, window_set, where, key),
                        "study": {"mean": sum(values) / len(values), "min": min(values), "max": max(values)}})
    # a record without a commit (a run from a git archive) says nothing the entry's note does not say better
    recorded = [(c, where) for c, where in ((ckpt.get("code"), "checkpoint"),
                                            (own_report["checkpoint"].get("trained_code"), "report"))
                if c and c.get("commit")]
    code, source = recorded[0] if recorded else (None, None)
    data = own_report["data"]
    return {
        "name": entry.name,
        "file": path.name,
        "sha256": sha,
        "bytes": path.stat().st_size,
        "task": entry.task,
        "predicts": entry.predicts,
        "role": entry.role,
        "dataset": ckpt.get("dataset") or data["dataset"],
        "protocol": entry.protocol,
        "split": {"scheme": config["scheme"], "trained_on": config["train_split"], "chosen_on": config["val_split"],
                  "scored_on": data["split"]},
        "inputs": entry.inputs,
        "reads_online": reads_online(Predictor.from_checkpoint(path, device="cpu")),
        "calibrated": ckpt.get("calibration") is not None,
        "seed": config["seed"],
        "test": {"report": _relative(own_path), "split": data["split"], "scheme": data["split_scheme"],
                 "windows": {w["label"]: {"n": w["n_windows"][data["split"]], "index_hash": w["index_hash"][data["split"]]}
                             for w in own_report["window_sets"]}},
        "metrics": metrics,
        "headline": HEADLINE[entry.protocol],
        "study": {"name": entry.run, "seeds": sorted(reports), "reports": [_relative(p) for _, (p, _) in sorted(reports.items())],
                  "chosen": entry.chosen},
        "code": ({**{k: code.get(k) for k in ("commit", "dirty", "package")}, "recorded_in": source} if code
                 else {"commit": None, "note": entry.code_note}),
        "made_by": "experiments/make_cards.py",
    }


def text(c: dict) -> str:
    return json.dumps(c, indent=1, ensure_ascii=False) + "\n"


def stale(zoo: Path = ZOO, folder: Path = REPORTS) -> list[str]:
    """The zoo cards that differ from what the reports give (or are missing), by name."""
    out = []
    for entry in ENTRIES:
        path = zoo / f"{entry.name}.json"
        if not path.is_file() or path.read_text(encoding="utf-8") != text(card(entry, zoo, folder)):
            out.append(entry.name)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 when a card is not what the reports give")
    args = ap.parse_args()
    if args.check:
        names = stale()
        if names:
            raise SystemExit(f"stale zoo cards: {', '.join(names)}; run python experiments/make_cards.py")
        print(f"{len(ENTRIES)} zoo cards match the reports")
        return
    for entry in ENTRIES:
        write_text_atomic(ZOO / f"{entry.name}.json", text(card(entry)))
        print(f"{ZOO / entry.name}.json")


if __name__ == "__main__":
    main()
