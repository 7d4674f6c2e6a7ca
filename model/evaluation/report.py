"""Reports of an evaluation: JSON with every number, Markdown tables, and the published figures.

:func:`write_json` keeps everything (protocol, data, window counts and index
hashes, checkpoint path and SHA-256, every metric); undefined values are
written as ``null``. :func:`results_table` is our numbers as Markdown;
:func:`comparison_table` places them beside :data:`PUBLISHED`, each row with
the protocol it was measured under.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from pipeline.atomic import write_text_atomic

from model.network import calibration
from .evaluate import EvaluationResult
from model.windows.protocols import ReportRows, get_protocol

PUBLISHED_SOURCE = (
    "Munir & Kucner, 'Context-aware Multi-task Learning for Pedestrian Intent and Trajectory Prediction' "
    "(PTINet), results tables; the `pie`-protocol rows are other papers' figures as the PTINet paper quotes them. "
    "BiTraP-NP's are best-of-20; BiTraP-D and SGNet-ED are deterministic (SGNet-ED's JAAD C_MSE of 996 from "
    "Wang et al., 'Stepwise Goal-Driven Networks for Trajectory Prediction', RA-L 2022). The `pcpa` rows are "
    "Kotseruba et al., 'Benchmark for Evaluating Pedestrian Action Prediction', WACV 2021: PCPA's own JAAD_all "
    "figures and the best of its JAAD_beh table."
)

_H = ("0.5s", "1.0s", "1.5s")


# Input sets of the published methods (model.network.config.INPUT_SETS): PTINet reads the annotated behaviour,
# scene and attributes besides frames and optical flow; the trajectory peers read the tracked boxes alone.
PTINET_INPUTS = "annotated + frames + flow"


def _ptinet_row(ade, fde, f1, acc, split="ptinet70 (what the PTINet code uses)"):
    return {"protocol": "ptinet", "decoding": "deterministic", "split": split, "inputs": PTINET_INPUTS,
            "metrics": {**{f"ADE {h}": v for h, v in zip(_H, ade)}, **{f"FDE {h}": v for h, v in zip(_H, fde)},
                        "F1": f1, "accuracy": acc}}


def _pie_row(mse, cf_mse, decoding="deterministic", c_mse=None):
    metrics = {"MSE@15": mse[0], "MSE@30": mse[1], "MSE@45": mse[2], "CF_MSE": cf_mse}
    if c_mse is not None:
        metrics["C_MSE"] = c_mse
    return {"protocol": "pie", "decoding": decoding, "split": "not stated in docs/PROTOCOLS.md",
            "inputs": "observable (boxes)", "metrics": metrics}


def _pcpa_row(metrics: dict) -> dict:
    """A figure of the PCPA benchmark's paper (Kotseruba et al., WACV 2021), JAAD's default split."""
    return {"protocol": "pcpa", "decoding": "deterministic", "split": "test of `default`",
            "inputs": "observable + frames + poses", "metrics": metrics}


# dataset -> method -> row. Numbers as printed in the PTINet paper (see PUBLISHED_SOURCE).
PUBLISHED: dict[str, dict[str, dict]] = {
    "jaad": {
        "PTINet": _ptinet_row((11.25, 22.26, 42.05), (20.60, 46.30, 98.23), 0.92, 0.96),
        "Linear": _pie_row((233, 857, 2303), 6111),
        "PIEPredict": _pie_row((110, 399, 1248), 4780),
        "BiTraP-D": _pie_row((93, 378, 1206), 4565),
        "BiTraP-NP": _pie_row((38, 94, 222), 565, "best_of_20"),
        "SGNet-ED": _pie_row((82, 328, 1049), 4076, c_mse=996),
        "PCPA (JAAD_all)": _pcpa_row({"AUC JAAD_all": 0.86, "F1 JAAD_all": 0.68}),
        "best of PCPA's table (JAAD_beh)": _pcpa_row({"AUC JAAD_beh": 0.60, "F1 JAAD_beh": 0.75}),
    },
    "pie": {
        "PTINet": _ptinet_row((4.246, 9.495, 16.942), (9.012, 23.154, 49.025), 0.965, 0.98),
        "Linear": _pie_row((123, 477, 1365), 3983),
        "PIEPredict": _pie_row((58, 200, 636), 2477),
        "BiTraP-D": _pie_row((41, 161, 511), 1949),
        "BiTraP-NP": _pie_row((23, 48, 102), 261, "best_of_20"),
        "SGNet-ED": _pie_row((34, 133, 442), 1761),
    },
    "titan": {
        "PTINet": _ptinet_row((16.977, 37.786, 56.412), (28.79, 71.596, 115.924), 0.96, 0.975,
                              split="not stated in docs/PROTOCOLS.md"),
    },
}



def _clean(obj):
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python numbers, paths -> str."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_json(result: EvaluationResult) -> str:
    return json.dumps(_clean(result.to_dict()), indent=1, sort_keys=True, allow_nan=False)


def write_json(result: EvaluationResult, path: Path) -> None:
    write_text_atomic(path, to_json(result) + "\n")


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, int):
        return str(value)
    value = float(value)
    if abs(value) >= 100:
        return f"{value:.0f}"
    if abs(value) >= 1:
        return f"{value:.2f}"
    return f"{value:.3f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


TRAJECTORY_LEGEND = {
    "ADE": "ADE: mean Euclidean distance between predicted and true box centres over every future step of every "
           "window, in pixels of the original image (px)",
    "FDE": "FDE: the same distance at the last future step only (px)",
    "MSE@15": "MSE@k: mean squared error of the four box corners over the first k future frames, in px²",
    "C_MSE": "C_MSE: mean squared error of the box centres (x and y) over every future step, px²",
    "CF_MSE": "CF_MSE: the same at the last future step only, px²",
}


def family(protocol: dict) -> str:
    """The benchmark a report's protocol belongs to (``pie_segments`` to ``pie``); a report written before
    protocols had families names its own."""
    return protocol.get("family") or protocol["name"]


def published(protocol: dict) -> bool:
    """Whether a report's protocol is the one behind the published figures (older reports: their name's)."""
    return protocol.get("published", True)


def _rows(result: EvaluationResult) -> ReportRows:
    """How the result's protocol lays out its rows (the registered protocol of the report's name)."""
    return get_protocol(result.protocol["name"]).report


def table_legend(result: EvaluationResult) -> str:
    """What the columns of :func:`results_table` measure and in what units (printed under it)."""
    metrics = list(result.protocol["trajectory_metrics"])
    lines = [TRAJECTORY_LEGEND[m] for m in metrics if m in TRAJECTORY_LEGEND]
    lines.append(f"{_rows(result).n_legend}; window set: the future horizon scored; decoding: "
                 "deterministic, or best_of_K (each window's best of K sampled futures)")
    if result.protocol["intention"]:
        lines.append("crossing columns: (step) pooled over every future step with a known label of every window; "
                     "(window) one target per window (crossing if any future step crosses) scored by its highest "
                     "per-step probability; a step or window counts as crossing where the probability >= threshold; "
                     "F1, accuracy, balanced_accuracy decide at the threshold, roc_auc and average_precision use "
                     "the probabilities alone; positive_rate: share of crossing targets; f1_at_0.5: F1 deciding "
                     "at probability >= 0.5 whatever the threshold; ece: expected calibration error over 15 "
                     "equal-width probability bins (sum over bins of the bin's share times |observed crossing "
                     "rate - mean probability|); brier: mean squared difference between probability and target")
    spread = [f"{r['method']} {r['window_set']} {r['decoding']}: {_fmt(r['endpoint_diversity_px'])} px"
              for r in result.results if "endpoint_diversity_px" in r]
    if spread:
        lines.append("endpoint diversity of the sampled futures (each window's mean distance between the last box "
                     "centres of every pair of samples, averaged over windows): " + "; ".join(spread))
    lines.append("formulas: docs/PROTOCOLS.md, Metrics")
    return "\n".join(f"- {line}" for line in lines)


def results_table(result: EvaluationResult) -> str:
    """Our numbers: one row per method, decoding and window set."""
    metrics = list(result.protocol["trajectory_metrics"])
    intention = bool(result.protocol["intention"])
    header = ["method", "inputs", "decoding", "window set", "N", *metrics]
    columns = _rows(result).intention_columns
    if intention:
        header += ["threshold"] + [f"{name} ({'step' if level == 'per_step' else 'window'})" for level, name in columns]
    rows = []
    for r in result.results:
        row = [r["method"], r.get("inputs", "-"), r["decoding"], r["window_set"], str(r["n_windows"])]
        row += [_fmt(r["trajectory"][m]) if r["trajectory"] else "-" for m in metrics]
        if intention:
            row += [_fmt(r.get("threshold")) if r["intention"] else "-"]
            row += [_fmt(r["intention"][lvl][k]) if r["intention"] else "-" for lvl, k in columns]
        rows.append(row)
    d = result.data
    counts = ", ".join(f"{w['label']}: {w['n_windows'][d['split']]} ({w['index_hash'][d['split']]})" for w in result.window_sets)
    unpublished = "" if published(result.protocol) else " (not a published protocol)"
    title = (f"**{result.protocol['name']}** protocol{unpublished}, {d['dataset']} `{d['split']}` split "
             f"(scheme `{d['split_scheme']}`); windows (index hash): {counts}")
    return title + "\n\n" + _table(header, rows) + "\n\n" + table_legend(result)


def _ours_by_method(result: EvaluationResult) -> dict[tuple[str, str, str], dict]:
    """(method, input set, decoding) -> its figures under the comparison's column names."""
    out: dict[tuple[str, str, str], dict] = {}
    layout = _rows(result)
    for r in result.results:
        out.setdefault((r["method"], r.get("inputs", "-"), r["decoding"]), {}).update(layout.figures(r))
    return out


def comparison_table(result: EvaluationResult) -> str:
    """Our numbers beside the published ones of the same dataset and protocol; a protocol that is not
    published (``pie_segments``, ``pcpa_short``) gets none beside it."""
    name, dataset, layout = family(result.protocol), result.data["dataset"], _rows(result)
    shown = published(result.protocol)
    ours = _ours_by_method(result)
    columns = list(layout.columns) or list(dict.fromkeys(c for flat in ours.values() for c in flat))
    split = f"{result.data['split']} of `{result.data['split_scheme']}`"
    rows = []
    for (method, inputs, decoding), flat in ours.items():
        rows.append([f"ours: {method}", inputs, result.protocol["name"], decoding, split,
                     *(_fmt(flat.get(c)) if c in flat else "-" for c in columns)])
    for method, pub in PUBLISHED.get(dataset, {}).items():
        if pub["protocol"] != name or not shown:
            continue
        rows.append([f"published: {method}", pub["inputs"], pub["protocol"], pub["decoding"], pub["split"],
                     *(_fmt(pub["metrics"].get(c)) if c in pub["metrics"] else "-" for c in columns)])
    other = sorted({p["protocol"] for p in PUBLISHED.get(dataset, {}).values()} - ({name} if shown else set()))
    note = [*([layout.units] if layout.units else []), *([f"Published figures: {PUBLISHED_SOURCE}"] if shown else []),
            *layout.notes]
    if not shown:
        note.append(f"`{result.protocol['name']}` is not a published protocol: its windows are not the ones behind "
                    f"any published figure, so none is shown; run with `--protocol {name}` to compare with them.")
    elif other:
        note.append(f"Published {dataset} rows under the {', '.join(other)} protocol are not comparable with these "
                    f"and are left out; run with `--protocol {other[0]}` to compare with them.")
    return _table(["method", "inputs", "protocol", "decoding", "split", *columns], rows) + "\n\n" + "\n".join(f"- {n}" for n in note)


def synthetic_note(result: EvaluationResult) -> str | None:
    """What the report says at its top when its shards are not the dataset's own (the built-in sample),
    else None. Such a report carries no published figures: they were measured on other data."""
    sources = result.data.get("source") or []
    if not sources:
        return None
    return (f"**Synthetic data, not {result.data['dataset'].upper()}.** These shards are marked "
            f"\"{'; '.join(sources)}\": rendered figures walking on straight or simple paths, a few clips. "
            "The numbers below test that the pipeline runs end to end; they say nothing about the method on "
            "real data and are not comparable with any published figure, so none is shown.")


def markdown(result: EvaluationResult) -> str:
    """The whole Markdown report: results, comparison (left out on synthetic shards), audit and notes."""
    a = result.data["audit"]
    ws_lines = [
        f"- {w['label']}: windows per split {w['n_windows']}; index hash {w['index_hash']}; "
        f"dropped for crossing during observation {w['dropped_crossing_in_obs']}; kept with crossing during "
        f"observation {w['kept_with_crossing_in_obs']}"
        for w in result.window_sets
    ]
    ckpt = result.checkpoint
    synthetic = synthetic_note(result)
    top = ["# Evaluation (synthetic sample)", "", synthetic] if synthetic else ["# Evaluation"]
    compared = [] if synthetic else ["## Beside the published figures", "", comparison_table(result), ""]
    parts = [
        *top, "", results_table(result), "", *compared, "## Data and leakage audit", "",
        f"- shards: `{result.data['shards']}` ({result.data['n_shards']} shards, {result.data['dataset']}, "
        f"{result.data['fps']:g} fps)",
        f"- split scheme `{a['scheme']}`: clips per split {a['clips']}, shards per split {a['shards']}; no clip is in two splits",
        *ws_lines,
        f"- checkpoint: `{ckpt['path']}` (sha256 {ckpt['sha256']}); {probabilities_line(ckpt)}" if ckpt
        else "- checkpoint: none (baselines only)",
    ]
    if result.notes:
        parts += ["", "## Notes", "", *(f"- {n}" for n in result.notes)]
    return "\n".join(parts) + "\n"


def probabilities_line(ckpt: dict) -> str:
    """What the checkpoint's crossing probabilities were when scored: its calibration, or raw."""
    if ckpt["calibration"] is None:
        return "raw crossing probabilities (no calibration in the checkpoint)"
    return calibration.describe(calibration.from_record(ckpt["calibration"]))


def write_markdown(result: EvaluationResult, path: Path) -> None:
    write_text_atomic(path, markdown(result))
