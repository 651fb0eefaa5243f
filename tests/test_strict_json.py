"""The one strict JSON reader: what it refuses, how it locates it, and that both callers use it."""

import json

import pytest

from pastel_lite import log_checks, tree_json
from pastel_lite.strict_json import JSONRefused, json_depth, loads, shown


def refusal(text, **limits) -> JSONRefused:
    with pytest.raises(JSONRefused) as info:
        loads(text, **{"max_nesting": 10, **limits})
    return info.value


def test_plain_json_reads_as_json_loads_does():
    text = '{"a": [1, -2.5, true, null, "x"], "b": {"c": 10000000000000000000000}}'
    assert loads(text, max_nesting=3) == json.loads(text)
    assert loads(text.encode(), max_nesting=3, max_digits=40, finite=True) == json.loads(text)
    assert loads(bytearray(b"[1]"), max_nesting=1) == [1]


def test_each_refusal_names_its_check_and_where():
    e = refusal('{"a": 1,\n "b": }')
    assert (e.kind, e.line, e.column, e.problem) == ("syntax", 2, 7, "Expecting value")
    assert str(e) == "Expecting value at line 2, column 7"
    e = refusal('{"a": [{"b": 1, "b": 2}], "c": {"d": 0, "d": 0}}')
    assert (e.kind, e.path, e.problem) == (
        "duplicate",
        "a[0]",
        "duplicate key 'b'",
    )  # the first in document order
    assert str(e).startswith("a[0]: duplicate key 'b'; each field may appear once")
    assert refusal('{"k": 1, "k": 1}').path == "the top level"
    e = refusal(b"[\xff]")
    assert e.kind == "encoding" and e.problem == "the bytes are not UTF-8 text (invalid start byte at byte 1)"
    assert refusal(3).kind == "type"


def test_nesting_is_counted_before_parsing_and_strings_do_not_count():
    e = refusal("[" * 5000 + "]" * 5000)  # json.loads alone would raise RecursionError
    assert (e.kind, e.nesting, e.limit) == ("nesting", 5000, 10)
    assert loads("[" * 10 + "]" * 10, max_nesting=10) == loads("[" * 10 + "]" * 10, max_nesting=11)
    assert refusal("[" * 11 + "]" * 11).nesting == 11
    assert loads('["' + "[{" * 50 + '"]', max_nesting=1) == ["[{" * 50]
    assert json_depth('{"a": [1, {"b": "]]]["}], "c": []}') == 3


def test_numbers_are_refused_only_when_asked():
    assert loads("[NaN, 1e999, -Infinity]", max_nesting=1)[1] == float("inf")
    assert refusal("[NaN]", finite=True).problem == "NaN is not a number JSON allows"
    assert refusal("[1e999]", finite=True).problem == "the number 1e999 is out of range"
    assert refusal("[" + "9" * 41 + "]", max_digits=40).problem == "an integer with 41 digits"
    assert loads("[-" + "9" * 40 + "]", max_digits=40, max_nesting=1) == [-int("9" * 40)]
    assert refusal("[" + "9" * 5000 + "]").problem == "a number has more than 4,300 digits"


def test_shown_shortens_long_values():
    assert shown("abc") == "'abc'"
    assert shown(10**400) == "an integer with 401 digits"
    assert shown("x" * 100) == repr("x" * 100)[:60] + "... (102 characters)"


def test_tree_documents_and_log_lines_read_through_it(monkeypatch):
    calls = []

    def spy(text, **limits):
        calls.append(limits)
        raise JSONRefused("duplicate", "duplicate key 'q'", "top: duplicate key 'q'; remove one", path="top")

    monkeypatch.setattr(tree_json, "strict_loads", spy)
    monkeypatch.setattr(log_checks, "strict_loads", spy)
    with pytest.raises(ValueError, match="^top: duplicate key 'q'; remove one$"):
        tree_json.from_json("{}")
    with pytest.raises(ValueError, match="^duplicate key 'q'$"):
        log_checks._loads(b"{}")
    assert calls == [
        {"max_nesting": tree_json._MAX_JSON_DEPTH},
        {"max_nesting": log_checks._MAX_NESTING, "max_digits": log_checks._MAX_DIGITS, "finite": True},
    ]
