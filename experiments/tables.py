"""``python experiments/tables.py --write`` / ``--check``: the README's headline tables, one per protocol, from
the ``ptinet evaluate`` reports in experiments/jaad.

Each table sits in README.md between ``<!-- table:NAME -->`` and ``<!-- /table -->``. ``--write`` puts the
tables made from the reports there; ``--check`` exits 1, naming each table that differs, when the README's are
not those; with neither it prints the tables. Which reports make which row is the ``TABLES`` list below: every
row names the input set its model read and the files of its seeds, and the script refuses a report of another
protocol, split, input set or window set than its table's, so a row cannot say more than its reports do.
Published figures (``model.evaluation.report.PUBLISHED``) join a table only when they were made on its protocol and a split
that is not another one (a paper's split that docs/PROTOCOLS.md does not state is said so in the caption)."""

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from model.evaluation.report import PUBLISHED
from model.zoo import models as zoo_models
from pipeline.atomic import write_text_atomic

REPO = Path(__file__).resolve().parents[1]
REPORTS = REPO / "experiments" / "jaad"
README = REPO / "README.md"


@dataclass(frozen=True)
class Column:
    """One figure: ``metric`` of the rows at window set ``window_set``, headed ``head``; ``published`` is the
    key of the same figure in ``PUBLISHED``."""
    head: str
    window_set: str
    metric: str
    published: str


@dataclass(frozen=True)
class Row:
    """A model's row: ``label``, the input set its checkpoint read, its seeds' reports (paths or glob patterns
    under the reports folder) and the window sets it is shown at (None: every column's)."""
    label: str
    inputs: str
    reports: tuple[str, ...]
    window_sets: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Table:
    """A protocol's headline table on one split scheme of JAAD's test set."""
    name: str
    protocol: str
    split_scheme: str
    caption: str
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]
    baselines: tuple[str, ...]
    digits: int


def _ptinet_columns() -> tuple[Column, ...]:
    return tuple(Column(f"{m} {s} s", f"{s}s", m, f"{m} {s}s") for m in ("ADE", "FDE") for s in ("0.5", "1.0", "1.5"))


def _pcpa_columns() -> tuple[Column, ...]:
    return tuple(Column(f"{label} {s}", s, metric, f"{label} {s}") for s in ("JAAD_beh", "JAAD_all")
                 for metric, label in (("roc_auc", "AUC"), ("f1", "F1")))


def _seeds(stem: str) -> tuple[str, ...]:
    """The reports of seeds 0, 1 and 2 as summary.py names them: ``eval_<stem>_ptinet.json`` is seed 0."""
    split, _, run = stem.partition("_")
    run = f"_{run}" if run else ""
    return (f"eval_{split}{run}_ptinet.json", *(f"eval_{split}{run}_s{k}_ptinet.json" for k in (1, 2)))


TABLES = (
    Table("ptinet", "ptinet", "ptinet70",
          "`ptinet` protocol (the paper's: behavioural pedestrians, 16 frames observed, windows already crossing "
          "dropped), JAAD test of the `ptinet70` split (the one the PTINet code uses), ADE / FDE of box centres "
          "in px, deterministic. Each horizon is also shown for the model validation chose for it.",
          _ptinet_columns(),
          (Row("ours, lean preset, trained for 1.5 s", "annotated", _seeds("ptinet70")),
           Row("ours, lean preset, trained for 0.5 s", "annotated", _seeds("ptinet70_h05"), ("0.5s",)),
           Row("ours, lean preset, loss over 0.5 / 1.0 / 1.5 s", "annotated", _seeds("ptinet70_lh"), ("1.0s",)),
           Row("ours, lean preset, also trained on the bystanders' trajectories", "annotated",
               _seeds("ptinet70_all"))),
          ("constant_velocity",), 2),
    Table("pie", "pie", "default",
          "`pie` protocol (PIEPredict's, also BiTraP's and SGNet's: every pedestrian, 15 frames observed, 45 "
          "predicted), JAAD test of the `default` split, MSE in px².",
          tuple(Column(m, "45f", m, m) for m in ("MSE@15", "MSE@30", "MSE@45", "C_MSE", "CF_MSE")),
          (Row("ours (`pie-observable`): pie windows, 30 epochs, encoder features at every decoder step", "observable",
               ("benchmarks/eval_pie_observable_pie-e30es-s*.json",)),
           Row("ours, the same trained 20 epochs", "observable", ("benchmarks/eval_pie_observable_pie-e20es-s*.json",)),
           Row("ours, pie windows", "annotated", ("benchmarks/eval_pie_annotated_s*.json",))),
          ("constant_velocity", "linear_regression"), 0),
    Table("pcpa", "pcpa", "default",
          "PCPA crossing benchmark (Kotseruba et al., WACV 2021: 16 frames observed, ending 1-2 s before the "
          "crossing point; one label a pedestrian), JAAD test of the `default` split; AUC and F1 per sample, F1 at "
          "each method's threshold of best F1 on val.",
          _pcpa_columns(),
          (Row("ours (`pcpa-all-observable`): JAAD_all samples, 20 epochs, one crossing logit a sample",
               "observable", ("benchmarks/eval_pcpa_observable_pcpa-all-e20jus-s*.json",)),
           Row("ours: JAAD_beh samples, fine-tuned from a 20-epoch JAAD_all model", "observable",
               ("benchmarks/eval_pcpa_observable_pcpa-beh-ft-e20j-s*.json",)),
           Row("ours, JAAD_all samples", "annotated", ("benchmarks/eval_pcpa_annotated_pcpa-all-s*.json",))),
          ("majority_class", "logistic_regression_observable", "logistic_regression"), 2),
)

class TableError(ValueError):
    """A report that does not fit its table, or a README without a table's markers."""


def _files(folder: Path, row: Row) -> list[Path]:
    found = []
    for pattern in row.reports:
        matched = sorted(folder.glob(pattern))
        if not matched:
            raise TableError(f"{folder / pattern}: no report for the row {row.label!r}")
        found += matched
    return found


def _load(path: Path, table: Table) -> dict:
    report = json.loads(path.read_text(encoding="utf-8"))
    protocol, scheme = report["protocol"]["name"], report["data"].get("split_scheme")
    if (protocol, scheme, report["data"]["split"]) != (table.protocol, table.split_scheme, "test"):
        raise TableError(f"{path}: expected a {table.protocol} report on the test split of {table.split_scheme}, "
                         f"got {protocol} on {report['data']['split']} of {scheme}")
    if not report["protocol"].get("published", True):  # a cut of our own never sits beside published figures
        raise TableError(f"{path}: its windows are not the published protocol's cut (protocol published: false)")
    return report


def _results(report: dict, source: str, method: str | None = None) -> dict[str, dict]:
    """window set -> the deterministic result of the checkpoint (``source`` "checkpoint") or of a baseline."""
    return {r["window_set"]: r for r in report["results"] if r["decoding"] == "deterministic"
            and r["source"] == source and (method is None or r["method"] == method)}


def _value(result: dict | None, metric: str) -> float | None:
    if result is None:
        return None
    if result.get("trajectory") and metric in result["trajectory"]:
        return result["trajectory"][metric]
    return ((result.get("intention") or {}).get("per_window") or {}).get(metric)


def spread(values: list[float], digits: int) -> str:
    """One value, or the mean with the smallest and largest beside it (as experiments/jaad/benchmarks.md)."""
    mean = sum(values) / len(values)
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


def _windows(report: dict) -> dict[str, tuple[int, str]]:
    return {w["label"]: (w["n_windows"]["test"], w["index_hash"]["test"]) for w in report["window_sets"]}


def render(table: Table, folder: Path = REPORTS) -> list[str]:
    """The table's caption and Markdown rows from the reports in ``folder``."""
    head = ["method", "inputs", "runs", *(c.head for c in table.columns)]
    rows, windows, first = [], None, None
    for row in table.rows:
        reports = [(p, _load(p, table)) for p in _files(folder, row)]
        cells = []
        for path, report in reports:
            if windows is None:
                windows, first = _windows(report), report
            elif _windows(report) != windows:
                raise TableError(f"{path}: its test windows {_windows(report)} are not the table's {windows}")
            got = {r["inputs"] for r in _results(report, "checkpoint").values()}
            if got != {row.inputs}:
                raise TableError(f"{path}: the row {row.label!r} says {row.inputs} inputs, the report's "
                                 f"checkpoint read {', '.join(sorted(got)) or 'nothing'}")
        for c in table.columns:
            if row.window_sets is not None and c.window_set not in row.window_sets:
                cells.append("-")
                continue
            values = [_value(_results(r, "checkpoint").get(c.window_set), c.metric) for _, r in reports]
            if any(v is None for v in values):
                raise TableError(f"{row.label!r}: a report has no {c.metric} at {c.window_set}")
            cells.append(spread(values, table.digits))
        rows.append([row.label, row.inputs, str(len(reports)), *cells])
    for name in table.baselines:
        found = _results(first, "baseline", name)
        values = [_value(found.get(c.window_set), c.metric) for c in table.columns]
        label = f"{name} (always crossing)" if name == "majority_class" else name
        rows.append([label, next(iter(found.values()))["inputs"], "-",
                     *("-" if v is None else f"{v:.{table.digits}f}" for v in values)])
    unstated, elsewhere = [], []
    for method, pub in PUBLISHED["jaad"].items():
        split = pub["split"]
        if pub["protocol"] != table.protocol:
            continue
        if "not stated" in split:
            unstated.append(method)
        elif table.split_scheme not in split.replace("`", "").split():
            elsewhere.append(f"{method} (split: {split})")
            continue
        metrics = pub["metrics"]
        rows.append([f"published: {method}" + ("" if pub["decoding"] == "deterministic" else f" ({pub['decoding']})"),
                     pub["inputs"], "-", *(f"{metrics[c.published]:.{table.digits}f}" if c.published in metrics
                                           else "-" for c in table.columns)])
    counts = "; ".join(f"{label}: {n}" for label, (n, _) in windows.items())
    caption = f"{table.caption} Test windows: {counts}. Ours: mean [min, max] over the runs (seeds)."
    if unstated:
        caption += (f" The split behind the published figures of {', '.join(unstated)} (and on JAAD their "
                    "pedestrian selection) is not known: docs/PROTOCOLS.md.")
    if elsewhere:
        caption += f" Published on another split, so not shown: {'; '.join(elsewhere)}."
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return [caption, "", *lines, *("| " + " | ".join(r) + " |" for r in rows)]


def _reads(card: dict) -> str:
    online = card["reads_online"]
    groups = [*online["per_track_and_frame"], *online["per_track"], *online["per_frame"]]
    return f"{' + '.join(groups)}, {online['observed_frames']} frames"


def render_zoo() -> list[str]:
    """The README's zoo table from the cards (experiments/make_cards.py writes them from the reports): each
    model's headline figures on its own test report beside its study's mean [min, max] over seeds."""
    lines = ["| name | task | protocol | inputs | reads online | JAAD test, default split: this file "
             "(its study over seeds: mean [min, max]) |", "|---|---|---|---|---|---|"]
    for name, model in zoo_models().items():
        card = model.card
        by_name = {m["name"]: m for m in card["metrics"]}
        figures = []
        for metric in card["headline"]:
            m = by_name[metric]
            unit = f" {m['unit']}" if m["unit"] else ""
            study = m["study"]
            d = m["digits"]
            figures.append(f"{metric} {m['file']:.{d}f}{unit} ({study['mean']:.{d}f} [{study['min']:.{d}f}, "
                           f"{study['max']:.{d}f}], {len(card['study']['seeds'])} seeds)")
        lines.append(f"| `{name}` | {card['task']} | `{card['protocol']}` | {card['inputs']} | {_reads(card)} | "
                     f"{'; '.join(figures)} |")
    return lines


NAMES = (*(t.name for t in TABLES), "zoo")  # every table the README holds


def markers(name: str) -> tuple[str, str]:
    return f"<!-- table:{name} -->", "<!-- /table -->"


def put(readme: str, name: str, body: list[str]) -> str:
    """``readme`` with ``body`` between table ``name``'s markers in place of what was there."""
    start, end = markers(name)
    if readme.count(start) != 1:
        raise TableError(f"README: expected the marker {start} once, found it {readme.count(start)} times")
    before, rest = readme.split(start, 1)
    if end not in rest:
        raise TableError(f"README: no {end} after {start}")
    _, after = rest.split(end, 1)
    return before + start + "\n" + "\n".join(body) + "\n" + end + after


def generated(readme: str, folder: Path = REPORTS, tables=TABLES) -> str:
    """``readme`` with every table of ``tables`` made from the reports in ``folder``."""
    for table in tables:
        readme = put(readme, table.name, render(table, folder))
    return put(readme, "zoo", render_zoo())


def differing(readme: str, folder: Path = REPORTS, tables=TABLES) -> list[str]:
    """The names of the tables whose README copy is not what the reports give."""
    stale = [t.name for t in tables if put(readme, t.name, render(t, folder)) != readme]
    return stale + (["zoo"] if put(readme, "zoo", render_zoo()) != readme else [])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="put the tables made from the reports in the README")
    mode.add_argument("--check", action="store_true", help="exit 1 when the README's tables are not those")
    ap.add_argument("--readme", type=Path, default=README)
    ap.add_argument("--reports", type=Path, default=REPORTS, help="the folder the rows' report paths are under")
    args = ap.parse_args(argv)
    try:
        if not (args.write or args.check):
            for t in TABLES:
                print("\n".join([*markers(t.name)[:1], *render(t, args.reports), markers(t.name)[1], ""]))
            return 0
        readme = args.readme.read_text(encoding="utf-8")
        if args.check:
            stale = differing(readme, args.reports)
            if stale:
                print(f"{args.readme}: tables {', '.join(stale)} differ from what the reports give; "
                      "run python experiments/tables.py --write", file=sys.stderr)
                return 1
            return 0
        write_text_atomic(args.readme, generated(readme, args.reports))
    except TableError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
