"""pipeline.userinput: every reader gives a value or an InputError naming the source, whatever the bytes."""
from __future__ import annotations

import io
import json
import tracemalloc

import pytest

from pipeline.userinput import (MAX_LINE_BYTES, InputError, check_fields, parse_json, read_card, read_config_file,
                                read_json_lines, read_lines)

TEN_MB = 10 << 20

# Every class of bad JSON text and the reason it is refused with (the same for every JSON reader).
BAD_JSON = {
    "utf8": (b'{"a": "caf\xe9"}', r"not UTF-8 text \(invalid continuation byte at byte 11\)"),
    "nul": (b'{"a": 1,\x00 "b": 2}', "not valid JSON: unexpected character"),
    "nul_in_string": (b'{"a": "x\x00y"}', "not valid JSON: unexpected control character in string"),
    "deep": (b"[" * 100_000 + b"]" * 100_000, "nested deeper than 64 levels"),
    "deep_65": (b"[" * 65 + b"]" * 65, "nested deeper than 64 levels"),
    "huge": (b'{"a": 1e400}', "a number beyond float64's range"),
    "huge_int": (b'{"a": ' + b"9" * 400 + b"}", "a number beyond float64's range"),
    "nan": (b'{"a": NaN}', "NaN is not a JSON number at character 7 \\(write null"),
    "infinity": (b'{"a": [1, Infinity]}', "Infinity is not a JSON number"),
    "duplicate": (b'{"a": 1, "b": {"c": 1, "c": 2}}', "duplicate key 'c'"),
    "truncated": (b'{"a": [1, 2', "not valid JSON"),
    "surrogate": (b'{"a": "\\ud800"}', "not valid JSON: no low surrogate"),
}


def ids(table):
    return list(table)


@pytest.mark.parametrize("case", ids(BAD_JSON))
def test_parse_json_refuses_each_class_of_bad_text_naming_source_and_line(case):
    data, reason = BAD_JSON[case]
    with pytest.raises(InputError, match=reason) as e:
        parse_json(data, source="feed.jsonl", line=7)
    assert str(e.value).startswith("feed.jsonl line 7: ") and e.value.line == 7 and e.value.source == "feed.jsonl"


def test_parse_json_keeps_what_is_valid_exactly():
    assert parse_json(b'{"frame": 1180591620717411303424, "x": -0.1, "s": "\\u0000"}') == {
        "frame": 2 ** 70, "x": -0.1, "s": "\x00"}  # beyond 64 bits, an integer stays exact
    assert parse_json("[" * 64 + "]" * 64) is not None
    assert parse_json(b"  12 \r") == 12


def test_read_lines_refuses_a_long_line_without_reading_it_whole():
    """A 64 MiB line, made as it is read: the reader's peak memory stays near the 1 MiB limit."""

    class Flood(io.RawIOBase):
        def __init__(self, size):
            self.left, self.tail = size, b'\n{"frame": 2}\n'

        def readable(self):
            return True

        def readinto(self, buf):
            if self.left:
                n = min(len(buf), self.left)
                buf[:n] = b"[" * n
                self.left -= n
                return n
            n = min(len(buf), len(self.tail))
            buf[:n], self.tail = self.tail[:n], self.tail[n:]
            return n

    tracemalloc.start()
    lines = [(ln.number, ln.data, ln.size) for ln in read_lines(io.BufferedReader(Flood(64 << 20)))]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert lines == [(1, None, 64 << 20), (2, b'{"frame": 2}', 12)]
    assert peak < 3 * MAX_LINE_BYTES, peak


def test_read_lines_limit_is_exact_and_counts_without_the_newline():
    stream = io.BytesIO(b"abcd\nabcde\n\nabc")
    got = [(ln.number, ln.data, ln.size, ln.blank) for ln in read_lines(stream, max_line_bytes=4)]
    assert got == [(1, b"abcd", 4, False), (2, None, 5, False), (3, b"", 0, True), (4, b"abc", 3, False)]
    assert [ln.data for ln in read_lines(["ab\n", b"c"], max_line_bytes=4)] == [b"ab", b"c"]
    assert "line of 5 bytes, over the limit of 4 bytes" in list(read_lines([b"abcde"], max_line_bytes=4))[0].too_long(4)


def _write_lines(path, body: bytes):
    good = b'{"clip": "video_0001"}'
    path.write_bytes(b"\n".join([good, body, b"", good]) + b"\n")
    return path


@pytest.mark.parametrize("case", ids(BAD_JSON))
def test_a_json_lines_file_gives_each_bad_line_its_error_and_reads_on(tmp_path, case):
    data, reason = BAD_JSON[case]
    path = _write_lines(tmp_path / "w.jsonl", data)
    got = list(read_json_lines(path))
    assert [n for n, _ in got] == [1, 2, 4]  # the blank line 3 is not a row
    assert got[0][1] == got[2][1] == {"clip": "video_0001"}
    err = got[1][1]
    assert isinstance(err, InputError) and err.line == 2 and str(err).startswith(f"{path} line 2: ")
    assert __import__("re").search(reason, err.reason), err.reason


def test_a_json_lines_file_refuses_a_10_mb_line_and_names_its_length(tmp_path):
    path = _write_lines(tmp_path / "w.jsonl", b'{"clip": "' + b"a" * TEN_MB + b'"}')
    err = list(read_json_lines(path))[1][1]
    assert isinstance(err, InputError)
    assert err.reason == f"line of {TEN_MB + 12} bytes, over the limit of {MAX_LINE_BYTES} bytes; not read"
    with pytest.raises(InputError, match="cannot read the file"):
        list(read_json_lines(tmp_path / "missing.jsonl"))


TOML_BAD = {
    "utf8": (b'name = "caf\xe9"\n', "not UTF-8 text"),
    "nul": (b'name = "a\x00b"\n', "not valid TOML: Illegal character"),
    "deep": (b"a = " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "nested deeper than 64 levels"),
    "deep_tables": (b"a = " + b"{b = " * 70 + b"1" + b"}" * 70 + b"\n", "nested deeper than 64 levels"),
    "dotted": (b"a." * 10_000 + b"b = 1\n", "a key nested deeper than 64 levels"),
    "dotted_table": (b"[" + b"a." * 10_000 + b"b]\nc = 1\n", "a key nested deeper than 64 levels"),
    "huge": (b"a = " + b"9" * 5000 + b"\n", "not valid TOML: Exceeds the limit"),
    "inf": (b"lr = inf\n", "lr: expected a finite number, got NaN or infinity"),
    "nan": (b"[train]\nlr = [0.1, nan]\n", r"train.lr\[1\]: expected a finite number"),
    "duplicate": (b"a = 1\na = 2\n", "not valid TOML: Cannot overwrite a value"),
    "syntax": (b"a = = 1\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", ids(TOML_BAD))
def test_a_toml_config_refuses_each_class_of_bad_bytes_naming_the_file(tmp_path, case):
    data, reason = TOML_BAD[case]
    path = tmp_path / "run.toml"
    path.write_bytes(data)
    with pytest.raises(InputError, match=reason) as e:
        read_config_file(path)
    assert str(e.value).startswith(f"{path}: ")


@pytest.mark.parametrize("case", ids(BAD_JSON))
def test_a_json_config_refuses_each_class_of_bad_text_naming_the_file(tmp_path, case):
    data, reason = BAD_JSON[case]
    path = tmp_path / "run.json"
    path.write_bytes(data)
    with pytest.raises(InputError, match=reason) as e:
        read_config_file(path)
    assert str(e.value).startswith(f"{path}: ")


def test_a_config_file_reads_toml_and_json_alike_and_refuses_other_shapes(tmp_path):
    (tmp_path / "a.toml").write_text('epochs = 3\n[model]\nhidden = 64\nlr = 1e-3\n')
    (tmp_path / "a.json").write_text('{"epochs": 3, "model": {"hidden": 64, "lr": 0.001}}')
    assert read_config_file(tmp_path / "a.toml") == read_config_file(tmp_path / "a.json") == {
        "epochs": 3, "model": {"hidden": 64, "lr": 1e-3}}
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="list.json: expected a JSON object at the top, got list"):
        read_config_file(tmp_path / "list.json")
    (tmp_path / "a.yaml").write_text("a: 1")
    with pytest.raises(InputError, match=r"a.yaml: expected a .toml or .json config file, got '.yaml'"):
        read_config_file(tmp_path / "a.yaml")
    with pytest.raises(InputError, match="nope.toml: cannot read the file"):
        read_config_file(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="cannot read the file \\(embedded null byte\\)"):
        read_config_file(tmp_path / "a\x00.toml")
    with pytest.raises(InputError, match="cannot read the file \\(Is a directory\\)"):
        read_card(tmp_path)
    (tmp_path / "big.json").write_bytes(b'{"a": "' + b"a" * TEN_MB + b'"}')
    with pytest.raises(InputError, match="big.json: over 1048576 bytes"):
        read_config_file(tmp_path / "big.json", max_bytes=1 << 20)


CARD = {"name": str, "checkpoint": str, "obs_len": int}


@pytest.mark.parametrize("case", ids(BAD_JSON))
def test_a_card_refuses_each_class_of_bad_text_naming_the_file(tmp_path, case):
    data, reason = BAD_JSON[case]
    path = tmp_path / "card.json"
    path.write_bytes(data)
    with pytest.raises(InputError, match=reason):
        read_card(path, required=CARD)


@pytest.mark.parametrize("card, reason", [
    ({"checkpoint": "a.pt", "obs_len": 15}, "missing key 'name' \\(a string\\)"),
    ({"name": "", "checkpoint": "a.pt", "obs_len": 15}, "key 'name': expected a non-empty string, got ''"),
    ({"name": 3, "checkpoint": "a.pt", "obs_len": 15}, "key 'name': expected a non-empty string, got 3"),
    ({"name": "x", "checkpoint": ["a.pt"], "obs_len": 15}, "key 'checkpoint': expected a non-empty string, got list"),
    ({"name": "x", "checkpoint": "a.pt", "obs_len": True}, "key 'obs_len': expected an integer, got True"),
    ({"name": "x", "checkpoint": "a.pt", "obs_len": 15.0}, "key 'obs_len': expected an integer, got 15.0"),
    ({"name": "x", "checkpoint": "a.pt", "obs_len": 15, "auc": "0.9"}, "key 'auc': expected a number, got '0.9'"),
], ids=["missing", "empty", "int", "list", "bool", "float", "optional"])
def test_a_card_of_wrong_types_names_the_key(tmp_path, card, reason):
    path = tmp_path / "card.json"
    path.write_text(json.dumps(card))
    with pytest.raises(InputError, match=f"card.json: {reason}"):
        read_card(path, required=CARD, optional={"auc": float})


def test_a_good_card_is_its_dict_and_a_10_mb_card_is_refused(tmp_path):
    card = {"name": "x", "checkpoint": "a.pt", "obs_len": 15, "auc": 1, "extra": [1]}
    (tmp_path / "card.json").write_text(json.dumps(card))
    assert read_card(tmp_path / "card.json", required=CARD, optional={"auc": float}) == card
    (tmp_path / "big.json").write_bytes(b'{"name": "' + b"a" * TEN_MB + b'"}')
    with pytest.raises(InputError, match="over 1048576 bytes"):
        read_card(tmp_path / "big.json", max_bytes=1 << 20)
    with pytest.raises(InputError, match="x: key 'a': expected a list, got 1"):
        check_fields({"a": 1}, {"a": list}, source="x")
