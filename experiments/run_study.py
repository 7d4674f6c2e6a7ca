"""``python experiments/run_study.py STUDY...``: train a study (``experiments/studies/STUDY.toml``) at its seeds, score
its checkpoints as the study says (val always, test only where it may look at test), write its reports and regenerate
the tables it feeds. ``--dry-run`` prints the commands instead. experiments/README.md describes the study files.

Runs go to ``WORK/runs/RUN`` (a finished one, marked ``done``, is kept; a killed one resumes from its last.pt), the
committed checkpoints to ``--ckpt`` (default results/jaad, outside the lab record), reports to ``--res`` (default
experiments/jaad). A study whose reports all exist is left alone unless ``--redo``; ``--score-only`` scores its
existing checkpoints again without training. Each look at a test split appends a line to the test-look record.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the product, run from a checkout

from pipeline.userinput import InputError, read_config_file  # noqa: E402
STUDIES = REPO / "experiments" / "studies"

# Study keys that are config fields themselves, passed to every run.
STUDY_FIELDS = ("scheme", "protocol", "inputs")
KEYS = {"extends", "preset", "overrides", "seeds", "folds", "scheme", "protocol", "inputs", "group", "run",
        "checkpoint", "fallback_checkpoint", "calibrate", "curves", "may_look_at_test", "score", "copy", "tables", "note", "needs",
        "retired"}


def train_args(fields: dict) -> list[str]:
    """The `ptinet train` options that set each config field of ``fields`` (in order): one ``--set
    FIELD=VALUE`` a field, as `ptinet train` takes every field (a list is comma-separated, a bool true/false)."""
    out: list[str] = []
    for name, value in fields.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, list):
            value = ",".join(str(v) for v in value)
        out += ["--set", f"{name}={value}"]
    return out


class StudyError(ValueError):
    pass


def _read_toml(path: Path) -> dict:
    try:
        return read_config_file(path)  # the product's reader of config files: any bytes, a named error
    except InputError as e:
        raise StudyError(str(e)) from None


def bases() -> dict:
    return _read_toml(STUDIES / "bases.toml")


def resolve_base(name: str, table: dict, seen: tuple = ()) -> tuple[str, dict]:
    """The preset and the fields of base ``name`` (bases.toml), its ``extends`` chain first."""
    if name not in table:
        raise StudyError(f"{STUDIES / 'bases.toml'}: no base {name!r} (bases: {', '.join(sorted(table))})")
    if name in seen:
        raise StudyError(f"{STUDIES / 'bases.toml'}: base {name!r} extends itself")
    base = table[name]
    preset, fields = (resolve_base(base["extends"], table, seen + (name,)) if "extends" in base
                      else (base.get("preset", "lean"), {}))
    return base.get("preset", preset), {**fields, **base.get("overrides", {})}


@dataclass
class Study:
    name: str
    path: Path
    preset: str
    fields: dict
    seeds: list
    folds: list
    spec: dict = field(repr=False)

    @property
    def may_look_at_test(self) -> bool:
        return bool(self.spec.get("may_look_at_test", False))

    @property
    def retired(self) -> str | None:
        """Why the study can no longer be trained (an option it needs left the product), or None."""
        return self.spec.get("retired")


def load(name: str) -> Study:
    """Study ``name`` (experiments/studies/NAME.toml), its base's fields merged under its overrides."""
    path = STUDIES / f"{name}.toml"
    if not path.is_file():
        raise StudyError(f"no study {name!r}: {path} does not exist (`--list` lists them)")
    spec = _read_toml(path)
    unknown = set(spec) - KEYS
    if unknown:
        raise StudyError(f"{path}: unknown keys {sorted(unknown)} (expected some of {sorted(KEYS)})")
    preset, fields = resolve_base(spec["extends"], bases()) if "extends" in spec else ("lean", {})
    preset = spec.get("preset", preset)
    fields = {**fields, **spec.get("overrides", {})}
    for key in STUDY_FIELDS:
        if key in spec:
            fields[key] = spec[key]
    for entry in spec.get("score", []):
        if entry["split"] == "test" and not spec.get("may_look_at_test", False):
            raise StudyError(f"{path}: scores {entry['report']} on test, but the study may not look at test "
                             "(may_look_at_test = true says it may)")
    return Study(name, path, preset, fields, list(spec.get("seeds", [0])), list(spec.get("folds", [None])), spec)


def all_studies() -> list[str]:
    return sorted(p.stem for p in STUDIES.glob("*.toml") if p.stem not in ("bases", "tables"))


@dataclass
class Dirs:
    res: str = "experiments/jaad"
    work: str = "experiments/jaad/work"
    ckpt: str = "results/jaad"
    shards: str = ""
    test_log: str = ""

    def __post_init__(self):
        self.shards = self.shards or f"{self.work}/shards_all"
        self.test_log = self.test_log or f"{self.res}/test_log.jsonl"

    @property
    def runs(self) -> str:
        return f"{self.work}/runs"


def fill(template, dirs: Dirs, seed: int | None = None, fold: int | None = None, name: str = "", run: str = ""):
    """``template`` with {seed}, {s} ("" for seed 0, "_sK"), {seedname} ("" for seed 0, "_seedK"), {fold}, {name},
    {run} and the folders {res}, {work}, {runs}, {ckpt}, {shards} filled in; lists and tables element-wise."""
    if isinstance(template, list):
        return [fill(t, dirs, seed, fold, name, run) for t in template]
    if isinstance(template, dict):
        return {k: fill(v, dirs, seed, fold, name, run) for k, v in template.items()}
    if not isinstance(template, str):
        return template
    return template.format(seed=seed, s="" if not seed else f"_s{seed}", seedname="" if not seed else f"_seed{seed}",
                           fold=fold, name=name, run=run, res=dirs.res, work=dirs.work, runs=dirs.runs,
                           ckpt=dirs.ckpt, shards=dirs.shards)


@dataclass
class Run:
    """One training of a study: a seed (and fold), its folder, its `ptinet train` command and what is scored."""
    study: Study
    seed: int
    fold: int | None
    name: str
    train: list[str]
    checkpoint: str          # what is scored: the slim copy where the study keeps one, else the run's best.pt
    slim: str | None
    fallback: str | None
    scores: list[dict]
    copies: list[tuple[str, str]]


def runs_of(study: Study, dirs: Dirs) -> list[Run]:
    spec, out = study.spec, []
    for fold in study.folds:
        for seed in study.seeds:
            def f(t):
                return fill(t, dirs, seed, fold, study.name, name)
            name = fill(spec.get("run", "{name}_s{seed}"), dirs, seed, fold, study.name)
            fields = {k: f(v) for k, v in study.fields.items()}
            train = ["ptinet", "train", dirs.shards, "--out", f"{dirs.runs}/{name}", "--preset", study.preset,
                     *train_args(fields), "--seed", str(seed)]
            slim = f(spec["checkpoint"]) if "checkpoint" in spec else None
            scores = []
            for entry in spec.get("score", []):
                if seed not in entry.get("seeds", study.seeds):
                    continue
                md = f(entry["markdown"]) if "markdown" in entry and seed == study.seeds[0] else None
                scores.append({"checkpoint": f(entry.get("checkpoint", slim or f"{dirs.runs}/{name}/best.pt")),
                               "scheme": f(entry.get("scheme", fields.get("scheme", "default"))),
                               "protocol": entry.get("protocol", fields.get("protocol", "ptinet")),
                               "split": entry["split"], "report": f(entry["report"]), "markdown": md,
                               "extra": entry.get("extra", []),
                               "kept_in": f(entry["kept_in"]) if "kept_in" in entry else None})
            copies = [(f(c["from"]), f(c["to"])) for c in spec.get("copy", []) if seed in c.get("seeds", study.seeds)]
            fallback = f(spec["fallback_checkpoint"]) if "fallback_checkpoint" in spec else None
            out.append(Run(study, seed, fold, name, train, slim or f"{dirs.runs}/{name}/best.pt", slim, fallback,
                           scores, copies))
    return out


def evaluate_args(score: dict, dirs: Dirs) -> list[str]:
    """The `ptinet evaluate` command of one score entry, as the committed reports were made."""
    md = ["--out", score["markdown"]] if score["markdown"] else []  # --out's format is its suffix's
    return ["ptinet", "evaluate", dirs.shards, "--checkpoint", score["checkpoint"], "--split-scheme", score["scheme"],
            "--protocol", score["protocol"], "--split", score["split"], "--samples", "0", "--threshold", "val",
            "--no-progress", *score["extra"], "--out", score["report"], *md]


def table_commands(names: list[str], dirs: Dirs) -> list[list[str]]:
    table = _read_toml(STUDIES / "tables.toml")
    out = []
    for name in names:
        if name not in table:
            raise StudyError(f"{STUDIES / 'tables.toml'}: no table {name!r} (tables: {', '.join(sorted(table))})")
        out += [fill(c, dirs) for c in table[name]["commands"]]
    return out


class Runner:
    def __init__(self, dirs: Dirs, dry_run: bool, nice: bool):
        self.dirs, self.dry_run, self.nice = dirs, dry_run, nice

    def say(self, argv: list[str], stdout: str | None = None) -> None:
        print(shlex.join(argv) + (f" > {stdout}" if stdout else ""), flush=True)

    def call(self, argv: list[str], stdout: str | None = None) -> None:
        """Run ``argv`` (python: this interpreter; nice where asked), its output to ``stdout`` or discarded."""
        self.say(argv, stdout)
        if self.dry_run:
            return
        argv = [sys.executable, *argv[1:]] if argv[0] == "python" else argv
        argv = ["nice", *argv] if self.nice else argv
        sink = open(stdout, "w", encoding="utf-8") if stdout else subprocess.DEVNULL
        try:
            done = subprocess.run(argv, cwd=REPO, stdout=sink, stderr=subprocess.STDOUT if stdout else None)
        finally:
            if stdout:
                sink.close()
        if done.returncode:
            raise SystemExit(f"failed ({done.returncode}): {shlex.join(argv)}" + (f"; see {stdout}" if stdout else ""))

    def shards(self) -> None:
        if Path(REPO, self.dirs.shards).is_dir():
            return
        for argv in table_commands(["shards"], self.dirs):
            self.call(argv)

    def train(self, run: Run) -> None:
        folder = Path(REPO, self.dirs.runs, run.name)
        if (folder / "done").exists():
            return
        if run.study.retired:
            raise StudyError(f"{run.study.name}: retired, it cannot be trained again: {run.study.retired}")
        argv = run.train + (["--resume"] if (folder / "last.pt").exists() else [])
        if not self.dry_run:
            start = argv[argv.index("--init-from") + 1] if "--init-from" in argv else None
            if start and not Path(REPO, start).exists():
                raise StudyError(f"{run.study.name}: starts from {start}, which does not exist: run "
                                 f"{', '.join(run.study.spec.get('needs', [])) or 'the study that makes it'} first")
            folder.parent.mkdir(parents=True, exist_ok=True)
        self.call(argv, stdout=f"{self.dirs.runs}/{run.name}.log")
        if not self.dry_run:
            (folder / "done").touch()

    def evaluate(self, run: Run, score: dict) -> None:
        if not self.dry_run:
            Path(REPO, score["report"]).parent.mkdir(parents=True, exist_ok=True)
        self.call(evaluate_args(score, self.dirs))
        if score["split"] == "test":
            self.log_test(run, score)

    def log_test(self, run: Run, score: dict) -> None:
        """One line of the test-look record: when, which report, protocol, split, scheme, checkpoint, study."""
        if self.dry_run:
            print(f"# test look: {score['report']} >> {self.dirs.test_log}")
            return
        ckpt = Path(REPO, score["checkpoint"])
        report, where = Path(score["report"]), {}
        if report.is_absolute():  # a --res outside the checkout: logged as the lab's path, said to be elsewhere
            if report.is_relative_to(REPO):
                report = report.relative_to(REPO)
            else:
                report = Path(Dirs.res) / report.resolve().relative_to(Path(self.dirs.res).resolve())
                where = {"where": f"reports written outside the checkout (--res {Path(self.dirs.res).name})"}
        line = {"when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "report": report.as_posix(), **where,
                "protocol": score["protocol"], "scheme": score["scheme"], "checkpoint": ckpt.name,
                "sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest()[:12], "split": score["split"],
                "study": run.study.name, "source": "run_study.py"}
        with open(Path(REPO, self.dirs.test_log), "a", encoding="utf-8") as log:
            log.write(json.dumps(line) + "\n")

    def copy(self, src: str, dst: str) -> None:
        self.say(["cp", src, dst])
        if not self.dry_run:
            Path(REPO, dst).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(Path(REPO, src), Path(REPO, dst))

    def study(self, study: Study, redo: bool, score_only: bool, calibrate: bool, split: str | None,
              protocol: str | None) -> None:
        """Train (unless ``score_only``), keep, calibrate, score and copy each run of ``study``."""
        for run in runs_of(study, self.dirs):
            scores = [s for s in run.scores if (split is None or s["split"] == split)
                      and (protocol is None or s["protocol"] == protocol)]
            if not (redo or score_only):  # a report made is not made again (a test split is not looked at twice)
                scores = [s for s in scores if not _reported(s)]
                if all(_reported(s) for s in run.scores):
                    continue
            if score_only:
                ckpt = run.checkpoint
                if not Path(REPO, ckpt).exists() and run.fallback and (Path(REPO, run.fallback).exists()
                                                                       or self.dry_run):
                    ckpt = run.fallback  # the same weights, trained again under a benchmark row's name
                if not Path(REPO, ckpt).exists() and not self.dry_run:
                    print(f"{study.name}: no {ckpt}; its reports keep what they were scored with", file=sys.stderr)
                    continue
                scores = [{**s, "checkpoint": ckpt} if s["checkpoint"] == run.checkpoint else s for s in scores]
                if calibrate and run.slim and study.spec.get("calibrate"):
                    self.call(["ptinet", "calibrate", run.slim, self.dirs.shards, "--no-progress"])
            else:
                self.train(run)
                if run.slim:
                    if not self.dry_run:
                        Path(REPO, run.slim).parent.mkdir(parents=True, exist_ok=True)
                    self.call(["python", "experiments/jaad/slim_checkpoint.py",
                               f"{self.dirs.runs}/{run.name}/best.pt", run.slim])
                    if study.spec.get("calibrate"):
                        self.call(["ptinet", "calibrate", run.slim, self.dirs.shards, "--no-progress"])
                if "curves" in study.spec and run.seed == study.seeds[0]:
                    curves = fill(study.spec["curves"], self.dirs)
                    self.copy(f"{self.dirs.runs}/{run.name}/metrics.jsonl", f"{self.dirs.res}/metrics_{curves}.jsonl")
                    self.call(["ptinet", "render", "curves", f"{self.dirs.runs}/{run.name}/metrics.jsonl", "--out",
                               f"{self.dirs.res}/curves_{curves}.png"])
            for score in scores:
                self.evaluate(run, score)
            for src, dst in run.copies:
                self.copy(src, dst)


def _reported(score: dict) -> bool:
    """Whether a score's report exists, or its row (named as the report) is kept in its table without it."""
    if Path(REPO, score["report"]).exists():
        return True
    table = Path(REPO, score["kept_in"]) if score["kept_in"] else None
    return bool(table and table.is_file() and f"| {Path(score['report']).stem} |" in table.read_text(encoding="utf-8"))


def order(names: list[str]) -> list[str]:
    """``names`` with each study after the ones it ``needs`` (a fine-tuning starts from their weights)."""
    done: list[str] = []

    def visit(name: str, path: tuple = ()):
        if name in done:
            return
        if name in path:
            raise StudyError(f"study {name!r} needs itself")
        for need in load(name).spec.get("needs", []):
            if need in names:
                visit(need, path + (name,))
        done.append(name)
    for name in names:
        visit(name)
    return done


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("studies", nargs="*", help="study names (experiments/studies/NAME.toml)")
    p.add_argument("--group", action="append", default=[], help="every study of this group as well (e.g. tries)")
    p.add_argument("--all", action="store_true", help="every study")
    p.add_argument("--list", action="store_true", help="list the studies: name, group, seeds, test or not, note")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run none")
    p.add_argument("--redo", action="store_true", help="score (and train where unfinished) even where reports exist")
    p.add_argument("--score-only", action="store_true", help="score the existing checkpoints again, train nothing")
    p.add_argument("--calibrate", action="store_true", help="with --score-only: `ptinet calibrate` the checkpoints "
                   "of studies that keep calibrated ones (calibrate = true) first")
    p.add_argument("--seeds", type=int, nargs="+", help="only these of each study's seeds")
    p.add_argument("--split", choices=("val", "test"), help="score only this split")
    p.add_argument("--protocol", help="score only this protocol")
    p.add_argument("--tables", nargs="*", metavar="TABLE", help="regenerate these tables (tables.toml) and no "
                   "others; with no study, only them; with no name, none")
    p.add_argument("--res", default="experiments/jaad", help="reports and tables [%(default)s]")
    p.add_argument("--work", default=os.environ.get("WORK", "experiments/jaad/work"),
                   help="shards and runs, git-ignored [$WORK or %(default)s]")
    p.add_argument("--ckpt", default="results/jaad", help="the kept (slim) checkpoints [%(default)s]")
    p.add_argument("--shards", default="", help="the shards [WORK/shards_all, extracted there when missing]")
    p.add_argument("--test-log", default="", help="the test-look record [RES/test_log.jsonl]")
    p.add_argument("--nice", action="store_true", help="run every command under nice")
    a = p.parse_args(argv)
    os.chdir(REPO)
    dirs = Dirs(res=a.res, work=a.work, ckpt=a.ckpt, shards=a.shards, test_log=a.test_log)
    try:
        if a.list:
            for name in all_studies():
                s = load(name)
                print(f"{name}\t{s.spec.get('group', '')}\tseeds {s.seeds}\t{'test' if s.may_look_at_test else 'val only'}"
                      f"\t{s.spec.get('note', '')}")
            return
        names = list(a.studies)
        if a.all:
            names += all_studies()
        for group in a.group:
            found = [n for n in all_studies() if load(n).spec.get("group") == group]
            if not found:
                raise StudyError(f"no study in group {group!r}")
            names += found
        names = order(list(dict.fromkeys(names)))
        if not names and a.tables is None:
            p.error("name a study, --group, --all, --list or --tables")
        runner = Runner(dirs, a.dry_run, a.nice)
        if names:
            runner.shards()
        tables: list[str] = []
        for name in names:
            study = load(name)
            if a.seeds is not None:
                study.seeds = [seed for seed in study.seeds if seed in a.seeds]
            runner.study(study, a.redo, a.score_only, a.calibrate, a.split, a.protocol)
            tables += [t for t in study.spec.get("tables", []) if t not in tables]
        for argv in table_commands(tables if a.tables is None else a.tables, dirs):
            runner.call(argv)
    except StudyError as e:
        raise SystemExit(f"run_study: {e}") from None


if __name__ == "__main__":
    main()
