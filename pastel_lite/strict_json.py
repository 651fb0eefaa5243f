"""Strict JSON reading: one value from UTF-8 text, refusing what Python's `json` module lets through.

`loads` is the one reader of untrusted JSON in the package: tree documents (`tree_json.loads`)
and session-log lines (`log_checks`) both go through it, each wording the refusal for its reader.
It refuses, with a `JSONRefused` (a `ValueError`) whose `kind` names the check:

- "type": not `str`, `bytes` or `bytearray`; "encoding": bytes that are not UTF-8;
- "nesting": brackets nested deeper than `max_nesting`, counted before parsing, so deep input
  never reaches the recursive parser (no `RecursionError`);
- "syntax": malformed JSON, with the line and column;
- "duplicate": an object with a repeated key, located by its JSON path (`tree.left`, `extra.a[0]`);
- "number": an integer of more than `max_digits` digits, NaN, Infinity or a float out of range
  (only when asked: `max_digits`, `finite=True`), or one past Python's own limit of 4,300 digits.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any, NoReturn

import numpy as np

_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"?', re.S)
"""A JSON string literal (an unterminated one runs to the end): linear, never re-scans."""
_BRACKET_STEP = np.zeros(256, dtype=np.int8)
_BRACKET_STEP[[ord("["), ord("{")]], _BRACKET_STEP[[ord("]"), ord("}")]] = 1, -1


class JSONRefused(ValueError):
    """Why `loads` refused a text: `kind` names the check, `problem` says what was wrong.

    `str()` is the whole message; callers that word it their own way use the fields: `line` and
    `column` (kind "syntax"), `path` (kind "duplicate"), `nesting` and `limit` (kind "nesting").
    """

    def __init__(
        self,
        kind: str,
        problem: str,
        message: str | None = None,
        *,
        line: int | None = None,
        column: int | None = None,
        path: str | None = None,
        nesting: int | None = None,
        limit: int | None = None,
    ) -> None:
        super().__init__(message or problem)
        self.kind, self.problem = kind, problem
        self.line, self.column, self.path, self.nesting, self.limit = line, column, path, nesting, limit


def shown(value: Any, limit: int = 60) -> str:
    """Return `repr(value)` shortened for a message: a huge integer or a long string is not shown whole."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        return f"an integer with {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def json_depth(text: str) -> int:
    """Return the deepest nesting of `[`/`{` in JSON `text`, brackets inside strings not counted.

    A scan without recursion, so it is safe on input `json.loads` would recurse on too deeply.

    >>> json_depth('{"a": [1, {"b": "[[["}]}')
    3
    """
    code = np.frombuffer(_STRING.sub("", text).encode("ascii", "ignore"), dtype=np.uint8)
    return int(np.cumsum(_BRACKET_STEP[code], dtype=np.int64).max(initial=0))


def loads(text: str | bytes, *, max_nesting: int, max_digits: int | None = None, finite: bool = False) -> Any:
    """Return the JSON value of UTF-8 `text`; raise `JSONRefused` (never `RecursionError`) on anything bad.

    `max_nesting` bounds the brackets open at once; `max_digits` (optional) the digits of an
    integer; `finite=True` refuses NaN, Infinity and numbers beyond the float range (1e999).
    """
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as e:
            problem = f"the bytes are not UTF-8 text ({e.reason} at byte {e.start})"
            raise JSONRefused("encoding", problem, f"{problem}; save the file as UTF-8") from None
    if not isinstance(text, str):
        raise JSONRefused("type", f"expected JSON text (str or bytes), got {type(text).__name__}")
    opened = text.count("[") + text.count("{")  # an upper bound of the nesting, counted fast
    nesting = json_depth(text) if opened > max_nesting else opened
    if nesting > max_nesting:
        raise _too_deep(nesting, max_nesting)
    numbers: dict[str, Any] = {}
    if max_digits is not None:
        numbers["parse_int"] = lambda digits: _integer(digits, max_digits)
    if finite:
        numbers.update(parse_float=_finite_float, parse_constant=_no_constant)
    found: list[bool] = []
    try:
        doc = json.loads(text, object_pairs_hook=lambda pairs: _flag_duplicates(pairs, found), **numbers)
    except json.JSONDecodeError as e:
        message = f"{e.msg} at line {e.lineno}, column {e.colno}"
        raise JSONRefused("syntax", e.msg, message, line=e.lineno, column=e.colno) from None
    except JSONRefused:
        raise
    except ValueError as e:  # json.loads refuses integers of more than 4,300 digits
        problem = "a number has more than 4,300 digits" if "digits" in str(e) else str(e)
        raise JSONRefused("number", problem) from None
    except RecursionError:  # unreachable below the interpreter's recursion limit: nesting is checked first
        raise _too_deep(json_depth(text), max_nesting) from None
    if found:
        path, key = _find_duplicate(doc)
        problem = f"duplicate key {shown(key)}"
        message = f"{path}: {problem}; each field may appear once in an object (remove one of them)"
        raise JSONRefused("duplicate", problem, message, path=path)
    return doc


def _too_deep(nesting: int, limit: int) -> JSONRefused:
    problem = f"JSON nested {nesting} levels deep, more than the {limit} allowed"
    return JSONRefused("nesting", problem, nesting=nesting, limit=limit)


def _integer(digits: str, max_digits: int) -> int:
    """`parse_int` of `loads`: the integer, refused past `max_digits` digits (before converting it)."""
    n = len(digits.lstrip("-"))
    if n > max_digits:
        raise JSONRefused("number", f"an integer with {n} digits")
    return int(digits)


def _finite_float(text: str) -> float:
    """`parse_float` of `loads` with `finite=True`: the float, refused if it overflows to infinity."""
    value = float(text)
    if not math.isfinite(value):
        raise JSONRefused("number", f"the number {text[:30]} is out of range")
    return value


def _no_constant(name: str) -> NoReturn:
    """`parse_constant` of `loads` with `finite=True`: NaN, Infinity and -Infinity are refused."""
    raise JSONRefused("number", f"{name} is not a number JSON allows")


class _Duplicates(dict):
    """A JSON object in which some key appeared twice (`key` is the first such key)."""

    key: str = ""


def _flag_duplicates(pairs: list[tuple[str, Any]], found: list[bool]) -> dict[str, Any]:
    """`object_pairs_hook` of `json.loads`: a dict; a `_Duplicates` (and `found` set) if a key repeats."""
    out = dict(pairs)
    if len(out) == len(pairs):
        return out
    flagged, seen = _Duplicates(out), set()
    flagged.key = next(k for k, _ in pairs if k in seen or seen.add(k))  # type: ignore[func-returns-value]
    found.append(True)
    return flagged


def _find_duplicate(doc: Any) -> tuple[str, str]:
    """Return `(JSON path, key)` of the first object in `doc` flagged by `_flag_duplicates` (no recursion)."""
    stack = [("", doc)]
    while stack:
        where, node = stack.pop()
        if isinstance(node, _Duplicates):
            return where or "the top level", node.key
        if isinstance(node, dict):
            stack += [(f"{where}.{k}" if where else str(k), child) for k, child in reversed(node.items())]
        elif isinstance(node, list):
            stack += [(f"{where}[{k}]", child) for k, child in reversed(list(enumerate(node)))]
    raise AssertionError("no flagged object")  # unreachable: only called when one was flagged
