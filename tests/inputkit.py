"""Generated user input for the readers' tests and ``bench/fuzz_readers.py``: valid stream frames,
lines that must be refused whole, bad tracks inside good lines, unknown fields, and mutations of
``--windows`` rows, run configs and cards.

The stream's rule is checked against a *shadow*: a second predictor fed only what the first
accepted (each line with its rejected tracks and unknown fields removed, the refused lines left
out); the answers for the tracks that were good must be the same (:class:`StreamCheck`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from hypothesis import strategies as st

from model.zoo import resolve

REPO = Path(__file__).resolve().parents[1]
OBSERVABLE = resolve("pie-observable")  # the zoo's: boxes and ego; obs 15
LIMIT_BYTES = 4096  # the campaign's --max-line-bytes: over-long lines stay small enough to generate by thousands
LIMIT_TRACKS = 20  # the campaign's --max-tracks

TOKENS = [b"NaN", b"-Infinity", b"Infinity", b"1e400", b"-1e400", b"9" * 400, b"\x00", b"\xff", b"\xc3", b"\xed\xa0\x80",
          b'"', b"\\", b"{", b"}", b"[", b"]", b",", b":", b"null", b"true", b'"\\ud800"', b"-", b"1_000", b"0x10",
          b"01", b"1.", b".5", b"\t", b"\r", b"\x7f", b"'"]
VALUES = st.sampled_from(["", "abc", -1, 0, 1.5, 1e308, 2 ** 70, -(2 ** 63), None, True, False, [], {}, [1, 2],
                          {"a": 1}, "\u0000", "\u00e9t\u00e9", "1e400"]) | st.text(max_size=6) | st.integers()


def _index(data, n: int) -> int:
    """A position in ``0 .. n`` drawn with constraints that do not depend on ``n``: hypothesis requires
    the same draws at the same point of every example, and ``n`` follows the stream's state."""
    return min(n, data.draw(st.integers(0, 1 << 16)) * (n + 1) >> 16)


def tiny_checkpoint(out: Path, *, horizon: int = 8, **model) -> Path:
    """:data:`OBSERVABLE` (boxes and ego) with an 8-unit random model and a ``horizon``-frame future: the
    readers' checks need a model, not a good one, and this one answers a frame in about a millisecond.
    Its trajectory decoder is the plain one, whatever the zoo file's is; ``model``: other model fields
    (``trajectory_reads_crossing=True``)."""
    import torch

    from model.network.checkpoint import load_checkpoint, save_checkpoint
    from model.network.config import TrainConfig
    from model.network.ptinet import build_ptinet

    ckpt = load_checkpoint(OBSERVABLE)
    config = TrainConfig.from_dict(ckpt["config"])
    changes = {"hidden": 8, "latent": 4, "decoder_hidden": 8, "attributes_hidden": 4, "trajectory_reads_crossing": False,
               **model}
    small = replace(config.model, **changes)
    torch.manual_seed(0)
    ckpt["config"]["model"].update(changes)
    ckpt["model"] = build_ptinet(small).state_dict()
    ckpt["horizon"] = horizon
    ckpt.pop("calibration", None)
    save_checkpoint(out, ckpt)
    return out


def crossing_reading_checkpoint(out: Path, *, horizon: int = 8) -> Path:
    """:func:`tiny_checkpoint` whose trajectory decoder reads the crossing probability, with random (non-zero)
    trajectory and crossing-velocity heads and :data:`OBSERVABLE`'s velocity scale, so that the probability
    moves its predicted boxes by pixels, not by images."""
    import torch

    from model.network.checkpoint import load_checkpoint, save_checkpoint

    tiny_checkpoint(out, horizon=horizon, trajectory_reads_crossing=True)
    ckpt, g = load_checkpoint(out), torch.Generator().manual_seed(0)
    state = ckpt["model"]
    for name in [k for k in state if k.startswith(("trajectory_decoder.head.", "trajectory_decoder.crossing_velocity."))]:
        state[name] = torch.randn(state[name].shape, generator=g) * 0.05
    state["vel_std"] = load_checkpoint(OBSERVABLE)["model"]["vel_std"]
    save_checkpoint(out, ckpt)
    return out


def box(f: int, k: int) -> list[float]:
    """Track ``k``'s box at frame ``f``: a pedestrian walking 3 px a frame, each track in its own column."""
    x = 40.0 + 90 * (k % 20) + 3 * (f % 40)
    return [x, 400.0 + 7 * k % 50, x + 50.0, 520.0 + 7 * k % 50]


def frame_line(f: int, tracks: int = 3, jitter: float = 0.0) -> dict:
    """A valid update of frame ``f`` for the observable model (boxes and ego), its boxes moved
    ``jitter`` px sideways (a tracker's noise)."""
    return {"frame": f, "tracks": {str(k): [v + jitter * (i % 2 == 0) for i, v in enumerate(box(f, k))]
                                   for k in range(tracks)}, "ego": [1]}


def dumps(msg) -> bytes:
    return json.dumps(msg).encode()


# Boxes a track may not have: each is rejected alone (model/serving/online.py check_box).
BAD_BOXES = [[1.0, 2.0, 3.0], None, "680,400,730,520", [50.0, 2.0, 40.0, 9.0], [True, 400, 730, 520],
             [5000.0, 400.0, 5050.0, 520.0], [[1, 2], [3, 4]], {"x": 1}, ["680", 400, 730, 520], [1, None, 3, 4], 7]


def refused_line(data, base: dict, last: int | None) -> tuple[str, bytes]:
    """A line that must be refused whole, of a kind drawn from ``data``: (kind, bytes). ``base`` is the
    next valid frame, ``last`` the last frame number accepted (None before the first)."""
    f = base["frame"]
    kind = data.draw(st.sampled_from(["utf8", "nul", "deep", "huge", "nan", "duplicate", "types", "stale", "truncate",
                                      "long", "tracks", "ego"]))
    good = dumps(base)
    if kind in ("utf8", "nul"):
        at = _index(data, len(good))
        ins = data.draw(st.sampled_from([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x80"])) if kind == "utf8" else b"\x00"
        return kind, good[:at] + ins + good[at:]
    if kind == "deep":
        n = data.draw(st.sampled_from([65, 100, 1025, 5000, 100_000]))
        return kind, data.draw(st.sampled_from([b"[", b'{"a":'])) * n
    if kind in ("huge", "nan"):
        token = data.draw(st.sampled_from([b"1e400", b"-1e999", b"9" * 400] if kind == "huge" else
                                          [b"NaN", b"Infinity", b"-Infinity"]))
        return kind, good.replace(b"[1]", b"[" + token + b"]")
    if kind == "duplicate":
        return kind, good.replace(b'{"frame": ', b'{"frame": %d, "frame": ' % f, 1)
    if kind == "types":
        msg = json.loads(good)
        spoil = data.draw(st.sampled_from(["frame", "tracks", "ego", "context", "top"]))
        if spoil == "top":
            return kind, dumps(data.draw(st.sampled_from([[1, 2], 3, "frame", None, True, [base]])))
        bad = {"frame": [str(f), f + 0.5, True, None, [f]], "tracks": [[1, 2], "7", 3],
               "ego": ["1", [9], [1, 1], True], "context": [[1], "x", 3]}[spoil]
        msg[spoil] = data.draw(st.sampled_from(bad))
        return kind, dumps(msg)
    if kind == "stale":  # before any frame, every number is new: a frame that is no number instead
        stale = "0" if last is None else last - _index(data, max(last, 0))
        return kind, dumps({**base, "frame": stale})
    if kind == "truncate":
        return kind, good[: 1 + _index(data, len(good) - 2)]
    if kind == "long":
        pad = LIMIT_BYTES - len(good) + data.draw(st.integers(1, 3 * LIMIT_BYTES))
        return kind, good[:-1] + b', "pad": "' + b"a" * pad + b'"}'
    if kind == "tracks":
        return kind, dumps(frame_line(f, tracks=LIMIT_TRACKS + data.draw(st.integers(1, 20))))
    return kind, dumps({**base, "ego": [data.draw(st.sampled_from([9, -2, 1.5]))]})


def spoiled_line(data, base: dict) -> tuple[bytes, set[str], set[str]]:
    """The valid frame ``base`` with bad tracks of fresh ids and unknown fields added: (bytes, the ids
    that must be rejected, the unknown top-level fields)."""
    msg = json.loads(dumps(base))
    bad = set()
    for i in range(data.draw(st.integers(0, 3))):
        tid = f"bad{i}"
        if data.draw(st.booleans()):
            msg["tracks"][tid] = data.draw(st.sampled_from(BAD_BOXES))
        else:  # context for a track with no box
            msg.setdefault("context", {})[tid] = {}
        bad.add(tid)
    unknown = set()
    for name in data.draw(st.lists(st.sampled_from(["timestamp", "scores", "camera", "frame_id"]), max_size=2,
                                   unique=True)):
        msg[name] = data.draw(VALUES)
        unknown.add(name)
    if data.draw(st.booleans()):  # a context group this model does not read: a warning for that track
        msg.setdefault("context", {})["0"] = {"behaviour": [0, 1, 0, 2, 1], "speed": 3}
    return dumps(msg), bad, unknown


def mutate_bytes(data, raw: bytes) -> bytes:
    """``raw`` with one generic mutation: truncation, an inserted token or bytes, a dropped or doubled
    slice, a replaced value, deep nesting or a 10x padding."""
    kind = data.draw(st.sampled_from(["truncate", "token", "bytes", "drop", "double", "deep", "pad", "value"]))
    at = _index(data, len(raw))
    if kind == "truncate":
        return raw[:at]
    if kind == "token":
        return raw[:at] + data.draw(st.sampled_from(TOKENS)) + raw[at:]
    if kind == "bytes":
        return raw[:at] + data.draw(st.binary(min_size=1, max_size=6)) + raw[at:]
    if kind in ("drop", "double"):
        end = min(len(raw), at + data.draw(st.integers(0, 40)))
        return raw[:at] + (raw[at:end] * 2 if kind == "double" else b"") + raw[end:]
    if kind == "deep":
        n = data.draw(st.sampled_from([10, 65, 1025, 100_000]))
        return raw[:at] + b"[" * n + raw[at:]
    if kind == "pad":
        return raw[:at] + b" " * (10 * len(raw)) + raw[at:]
    return raw[:at] + json.dumps(data.draw(VALUES)).encode() + raw[at:]


def answers_equal(a: dict, b: dict) -> bool:
    """Whether two answers (decoded JSON) give the same predictions."""
    return a.get("frame") == b.get("frame") and a.get("predictions") == b.get("predictions")


@dataclass
class StreamCheck:
    """One stream run and its shadow (see the module docstring). :meth:`feed` takes one line and
    returns its answer's kind (``"ok"``, ``"rejected"``, ``"failed"``, ``"blank"``); a broken rule is an
    AssertionError naming the line."""

    main: object
    shadow: object
    max_line_bytes: int = LIMIT_BYTES
    max_tracks: int = LIMIT_TRACKS
    lines: list[bytes] = field(default_factory=list)
    answers: list[str] = field(default_factory=list)
    shadow_lines: list[bytes] = field(default_factory=list)

    def _serve(self, predictor, raw: bytes) -> list[str]:
        import io

        from model.serving.online import serve

        out: list[str] = []
        serve(predictor, io.BytesIO(raw + b"\n"), out.append, max_line_bytes=self.max_line_bytes,
              max_tracks=self.max_tracks)
        return out

    def feed(self, raw: bytes, *, refused: bool = False, bad: set[str] | None = None,
             unknown: set[str] | None = None) -> str:
        """Answer ``raw`` (one line, no newline); ``refused``: it must be refused whole; ``bad``: these
        track ids must be rejected and no other; ``unknown``: these fields must be warned of."""
        self.lines.append(raw)
        if b"\n" in raw:  # a mutation that made two lines: each is answered on its own
            for part in raw.split(b"\n"):
                self._one(part, refused=refused, bad=None, unknown=None)
            return "split"
        return self._one(raw, refused=refused, bad=bad, unknown=unknown)

    def _one(self, raw: bytes, *, refused: bool, bad: set[str] | None, unknown: set[str] | None) -> str:
        from pipeline.userinput import json_reason

        out = self._serve(self.main, raw)
        if not raw.strip():
            assert out == [], f"a blank line was answered: {out}"
            return "blank"
        assert len(out) == 1, f"{len(out)} answers to one line {raw[:80]!r}"
        self.answers.append(out[0])
        got = json.loads(out[0])
        if "error" in got:
            assert got["error"].startswith("input line 1: "), got
            return "failed"
        assert not refused, f"a line that must be refused was answered: {raw[:120]!r} -> {out[0][:200]}"
        rejected = set(got.get("errors", {}))
        if bad is not None:
            assert rejected == bad, f"rejected {sorted(rejected)}, expected {sorted(bad)}: {raw[:120]!r}"
        warned = {k[1:] for k in got.get("warnings", {}) if k.startswith("/")}
        if unknown is not None:
            assert warned == unknown, f"warned of {sorted(warned)}, expected {sorted(unknown)}"
        msg, _ = json_reason(raw)
        clean = {k: v for k, v in msg.items() if k in ("frame", "tracks", "ego", "context")}
        for part in ("tracks", "context"):
            if isinstance(clean.get(part), dict):
                clean[part] = {t: v for t, v in clean[part].items() if t not in rejected}
        line = json.dumps(clean).encode()
        self.shadow_lines.append(line)
        shadow = self._serve(self.shadow, line)
        assert len(shadow) == 1 and "error" not in json.loads(shadow[0]), f"the shadow refused {line[:120]!r}: {shadow}"
        assert answers_equal(got, json.loads(shadow[0])), (
            f"the answer differs from the one without the bad input: {raw[:120]!r}\n{out[0][:300]}\n{shadow[0][:300]}")
        return "rejected" if rejected else "ok"


def stream_example(data, check: StreamCheck) -> tuple[str, str]:
    """One generated stream line through ``check``: a valid frame (or one with bad tracks and unknown
    fields beside the good), a line that must be refused, or a generic mutation of a valid frame.
    Returns (what was generated, the answer's kind)."""
    last = check.main.frame
    f = 0 if last is None else last + 1
    roll = data.draw(st.integers(0, 99))
    # a drawn jitter makes every example's choices new: hypothesis stops drawing choice sequences it
    # has run, and a valid line would otherwise be one of a hundred
    base = frame_line(f, jitter=data.draw(st.integers(-2000, 2000)) / 1000)
    if roll < 60:
        raw, bad, unknown = spoiled_line(data, base) if roll >= 30 else (dumps(base), set(), set())
        return ("valid" if roll < 30 else "spoiled"), check.feed(raw, bad=bad, unknown=unknown)
    if roll < 85:
        kind, raw = refused_line(data, base, last)
        return f"refused:{kind}", check.feed(raw, refused=True)
    return "mutated", check.feed(mutate_bytes(data, dumps(base)))


# --- files: --windows rows, run configs, cards ---------------------------------------------------

GOOD_ROW = {"clip": "video_0001", "ped_id": "0_1_3b", "current_frame": 120}
GOOD_TOML = b"""# a run config
epochs = 3
protocol = "ptinet"
lr = 1e-3
inputs = ["boxes", "ego"]

[model]
hidden = 64
use_vae = false
"""
GOOD_CONFIG = {"epochs": 3, "protocol": "ptinet", "lr": 1e-3, "inputs": ["boxes", "ego"],
               "model": {"hidden": 64, "use_vae": False}}
CARD_KEYS = {"name": str, "checkpoint": str, "dataset": str, "obs_len": int}
GOOD_CARD = {"name": "jaad-observable", "checkpoint": "zoo/a.pt", "dataset": "jaad", "obs_len": 15,
             "metrics": {"ade": 12.5}}


def json_mutation(data, value: dict) -> bytes:
    """``value`` as JSON with one mutation: a byte-level one (:func:`mutate_bytes`), a duplicated key, or
    a key's value of another type."""
    raw = dumps(value)
    kind = data.draw(st.sampled_from(["bytes", "bytes", "duplicate", "type"]))
    if kind == "bytes":
        return mutate_bytes(data, raw)
    key = data.draw(st.sampled_from(sorted(value)))
    if kind == "duplicate":
        return raw.replace(b"{", b"{%s: %s, " % (json.dumps(key).encode(), dumps(data.draw(VALUES))), 1)
    return dumps({**value, key: data.draw(VALUES)})


def toml_mutation(data, raw: bytes) -> bytes:
    """``raw`` (a TOML file) with one mutation: a byte-level one, a doubled line (a duplicate key), a
    deeply dotted key, deep arrays, or a NaN, infinite or 5000-digit value."""
    kind = data.draw(st.sampled_from(["bytes", "bytes", "dup_line", "dotted", "deep", "value"]))
    if kind == "bytes":
        return mutate_bytes(data, raw)
    lines = raw.split(b"\n")
    i = _index(data, len(lines) - 1)
    if kind == "dup_line":
        lines[i:i + 1] = [lines[i]] * 2
    elif kind == "dotted":
        lines.insert(i, b"a." * data.draw(st.sampled_from([3, 64, 1000, 10_000])) + b"b = 1")
    elif kind == "deep":
        n = data.draw(st.sampled_from([10, 65, 1000, 100_000]))
        lines.insert(i, b"deep = " + b"[" * n + b"]" * n)
    else:
        value = data.draw(st.sampled_from([b"nan", b"inf", b"-inf", b"9" * 5000, b"1e400", b'"\\ud800"', b"0x",
                                           b"1979-05-27T07:32:00Z", b"{a = 1, a = 2}"]))
        lines.insert(i, b"x = " + value)
    return b"\n".join(lines)


@dataclass
class FileCheck:
    """One file reader's examples in a folder: each writes the (maybe mutated) bytes and reads them."""

    name: str
    folder: Path

    def run(self, data) -> str:
        """One example; returns ``"value"`` or ``"InputError"`` (an error that does not name the file
        is an AssertionError; any other exception escapes)."""
        from model.serving.predict import read_window_rows
        from pipeline.userinput import InputError, read_card, read_config_file

        mutate = data.draw(st.integers(0, 9)) < 7  # mostly mutated, else the valid file
        if self.name == "windows":
            path = self.folder / "w.jsonl"
            row = json_mutation(data, GOOD_ROW) if mutate else dumps(GOOD_ROW)
            path.write_bytes(b"\n".join([dumps(GOOD_ROW), row, dumps(GOOD_ROW)]) + b"\n")
            rows, bad = read_window_rows(path)
            assert rows and rows[0].line == 1 and rows[-1].line == len(path.read_bytes().split(b"\n")) - 1, rows
            assert all(isinstance(b.reason, str) and b.reason for b in bad)
            assert mutate or (len(rows) == 3 and not bad)
            return "InputError" if bad else "value"
        if self.name == "card":
            path = self.folder / "card.json"
            path.write_bytes(json_mutation(data, GOOD_CARD) if mutate else dumps(GOOD_CARD))
            read = lambda: read_card(path, required=CARD_KEYS)  # noqa: E731
        else:
            path = self.folder / ("run.toml" if self.name == "config_toml" else "run.json")
            if self.name == "config_toml":
                path.write_bytes(toml_mutation(data, GOOD_TOML) if mutate else GOOD_TOML)
            else:
                path.write_bytes(json_mutation(data, GOOD_CONFIG) if mutate else dumps(GOOD_CONFIG))
            read = lambda: read_config_file(path)  # noqa: E731
        try:
            value = read()
        except InputError as e:
            assert str(e).startswith(f"{path}: ") and e.reason, f"an error that does not name the file: {e}"
            assert mutate, f"the valid file was refused: {e}"
            return "InputError"
        assert isinstance(value, dict)
        assert mutate or value == (GOOD_CARD if self.name == "card" else GOOD_CONFIG), value
        return "value"


FILE_READERS = ("windows", "config_toml", "config_json", "card")


def run_stream_process(checkpoint: Path, lines: list[bytes], *, flood_bytes: int = 0, max_line_bytes: int,
                       max_tracks: int) -> tuple[int, list[str], str, int]:
    """``ptinet stream`` in a child process fed ``lines`` through a pipe, with one line of ``flood_bytes``
    bytes (made as it is written) in the middle when > 0. Returns (exit status, stdout lines, stderr,
    the child's peak RSS in KiB: its VmHWM at exit, which unlike ru_maxrss starts afresh at exec)."""
    import os
    import subprocess
    import sys
    import tempfile
    import threading

    peak = tempfile.NamedTemporaryFile(suffix=".status", delete=False)
    peak.close()
    report = (f"import atexit, cli; atexit.register(lambda: open({peak.name!r}, 'w')"
              ".write(open('/proc/self/status').read())); cli.main()")
    cmd = [sys.executable, "-c", report, "stream", str(checkpoint), "--threads", "1", "--device",
           "cpu", "--max-line-bytes", str(max_line_bytes), "--max-tracks", str(max_tracks)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        p = subprocess.Popen(cmd, cwd=REPO, env=env, stdin=subprocess.PIPE, stdout=out, stderr=err)

        def write():
            try:
                half = len(lines) // 2
                p.stdin.write(b"\n".join(lines[:half]) + b"\n")
                if flood_bytes:
                    chunk = b"[" * (1 << 20)
                    for start in range(0, flood_bytes, len(chunk)):
                        p.stdin.write(chunk[: flood_bytes - start])
                    p.stdin.write(b"\n")
                p.stdin.write(b"\n".join(lines[half:]) + b"\n")
            except BrokenPipeError:
                pass
            finally:
                p.stdin.close()

        writer = threading.Thread(target=write, daemon=True)
        writer.start()
        p.wait()
        writer.join()
        out.seek(0)
        err.seek(0)
        status = Path(peak.name).read_text()
        os.unlink(peak.name)
        hwm = next((int(x.split()[1]) for x in status.splitlines() if x.startswith("VmHWM:")), 0)
        return p.returncode, out.read().decode().splitlines(), err.read().decode(errors="replace"), hwm
