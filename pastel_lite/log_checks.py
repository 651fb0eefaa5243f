"""Field-by-field checks of a session log's lines, and the header's config read back.

Each check returns why a value is not what the log format allows ("field 'o': expected ..."), so
`scan_log` can name the line and the field; nothing here reads or writes a file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing

from pastel_lite.envs import ENV_IDS
from pastel_lite.log_format import CHOICES, MAX_SEED, SCHEMA, SCHEMA_VERSION, answer_o, library_version
from pastel_lite.strict_json import JSONRefused, loads as strict_loads
from pastel_lite.tree_json import from_json

_MAX_NESTING = 100  # a tree of the deepest allowed depth nests about 2 * depth + 3 levels
_MAX_DIGITS = 40  # longer integers are no seed, index or threshold a session writes


def _loads(raw: bytes) -> typing.Any:
    """One JSON value (`strict_json.loads`): no duplicate keys, NaN/Infinity, huge numbers, deep nesting."""
    try:
        return strict_loads(raw, max_nesting=_MAX_NESTING, max_digits=_MAX_DIGITS, finite=True)
    except JSONRefused as exc:
        if exc.kind == "nesting":
            raise ValueError(f"values nested more than {_MAX_NESTING} levels deep") from None
        if exc.kind == "syntax":
            raise ValueError(f"{exc.problem} (column {exc.column})") from None
        raise ValueError(exc.problem) from None


def _short(value: typing.Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _start_of(raw: bytes) -> str:
    """The start of a raw line, for an error message."""
    return f"it starts {raw[:40].decode('utf-8', errors='replace')!r}"


def _is_int(value: typing.Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: typing.Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _header_problem(header: typing.Any) -> str | None:
    """Why `header` is not a session header ("line 1, field 'seed': expected ..."), or None."""
    if not isinstance(header, dict) or header.get("schema") != SCHEMA:
        return f"is not a pastel_lite session log: its first line should carry schema {SCHEMA!r}"
    version = header.get("version")
    if not _is_int(version) or version < 1:
        return f"line 1, field 'version': expected a positive integer, got {_short(version)}"
    if version > SCHEMA_VERSION:
        return (
            f"uses session-log schema version {version}, but this pastel_lite "
            f"({library_version()}) reads up to {SCHEMA_VERSION}; upgrade pastel_lite to resume it"
        )
    if header.get("env_id") not in ENV_IDS:
        return f"line 1, field 'env_id': expected one of {list(ENV_IDS)}, got {_short(header.get('env_id'))}"
    seed = header.get("seed")
    if not _is_int(seed) or not 0 <= seed <= MAX_SEED:
        return f"line 1, field 'seed': expected an integer from 0 to 2**63 - 1, got {_short(seed)}"
    if not isinstance(header.get("config"), dict):
        return (
            f"line 1, field 'config': expected an object of config fields, got {_short(header.get('config'))}"
        )
    for key in ("library_version", "created"):
        if key in header and not isinstance(header[key], str):
            return f"line 1, field {key!r}: expected a string, got {_short(header[key])}"
    return None


_TREE_ERRORS = (ValueError, TypeError, KeyError, AttributeError, IndexError, RecursionError, OverflowError)
"""What a tree reader may raise on a hand-edited tree; caught so the message names the log line."""


def _answer_problem(record: typing.Any, t: int, env_id: str) -> str | None:
    """Why `record` is not answer `t` of a log for `env_id` ("field 'o': expected ..."), or None."""
    if not isinstance(record, dict):
        return f"expected an answer record (a JSON object), got {_short(record)}"
    if record.get("type") != "answer":
        return f"field 'type': expected 'answer', got {_short(record.get('type'))}"
    missing = [k for k in ("t", "pair", "left", "right", "left_is", "choice", "o", "time") if k not in record]
    if missing:
        return (
            f"field {missing[0]!r}: missing (an answer record has t, pair, left, right, left_is, "
            "choice, o, time)"
        )
    if not _is_int(record["t"]) or record["t"] != t:
        return (
            f"field 't': expected {t} (answers are numbered 1, 2, 3, ... in order), got {_short(record['t'])}"
        )
    pair = record["pair"]
    if not (
        isinstance(pair, list)
        and len(pair) == 2
        and all(_is_int(i) and i >= 0 for i in pair)
        and pair[0] != pair[1]
    ):
        return f"field 'pair': expected two different candidate indices >= 0, got {_short(pair)}"
    for side in ("left", "right"):
        try:
            from_json(json.dumps(record[side]), env_id=env_id)
        except _TREE_ERRORS as exc:
            return f"field {side!r}: expected a {env_id} tree document, but {exc}"
    if record["left_is"] not in ("a", "b"):
        return f"field 'left_is': expected 'a' or 'b', got {_short(record['left_is'])}"
    if record["choice"] not in CHOICES:
        return f"field 'choice': expected one of {CHOICES}, got {_short(record['choice'])}"
    o = answer_o(record["choice"], record["left_is"] == "a")
    if not _is_number(record["o"]) or record["o"] != o:
        return (
            f"field 'o': expected {o} (choice {record['choice']!r} with left_is "
            f"{record['left_is']!r}), got {_short(record['o'])}"
        )
    if not _is_number(record["time"]):
        return f"field 'time': expected a finite number (Unix time), got {_short(record['time'])}"
    return None


ADDED_FIELDS: dict[str, dict[str, typing.Any]] = {
    "PastelConfig": {
        "estimator": "sgd",
        "prior_scale": 3.0,
        "nonnegative": False,
        "recommendation": "vote",
        "distinct": False,
        "forget": 1.0,
        "satisficers": 0.0,
        "library": False,
    },
    "AdaptiveConfig": {"first": None},
    "EvolveConfig": {"group_rebuild": 0.0, "fringe": 0.0},
}
"""Config fields added after logs of schema version 1 were first written, with the value that
reproduces such a log (the behaviour before the field existed), by config class name."""


def config_from_dict(cls: type, data: typing.Any, where: str = "config") -> typing.Any:
    """Rebuild a (nested) frozen config dataclass from `dataclasses.asdict` output.

    A field the log predates (`ADDED_FIELDS`) takes the value that reproduces the log, not the
    current default, so an older session replays exactly. A value of the wrong type raises a
    `ValueError` naming the field (`where` names the root, e.g. "config.evolve.population").
    """
    if not isinstance(data, dict):
        raise ValueError(f"field {where!r}: expected an object of {cls.__name__} fields, got {_short(data)}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(
            f"field {where!r}: {cls.__name__} has no field(s) {sorted(unknown)}; the log "
            "was written by a different pastel_lite version"
        )
    kwargs = {k: v for k, v in ADDED_FIELDS.get(cls.__name__, {}).items() if k in names and k not in data}
    for name, value in data.items():
        kwargs[name] = _config_value(hints[name], value, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"field {where!r}: {exc}") from None


def _config_value(hint: typing.Any, value: typing.Any, where: str) -> typing.Any:
    """`value` as the config field of type `hint` wants it (lists become tuples), or `ValueError`."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _config_value(inner[0], value, where) if len(inner) == 1 else value
    if dataclasses.is_dataclass(hint):
        return config_from_dict(hint, value, where)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list):
            raise ValueError(f"field {where!r}: expected a list, got {_short(value)}")
        items = [args[0]] * len(value) if args[-1:] == (Ellipsis,) else list(args)
        if len(value) != len(items):
            raise ValueError(f"field {where!r}: expected a list of {len(items)} values, got {_short(value)}")
        return tuple(_config_value(h, v, f"{where}[{i}]") for i, (h, v) in enumerate(zip(items, value)))
    checks = {
        int: (_is_int, "an integer"),
        float: (_is_number, "a finite number"),
        bool: (lambda v: isinstance(v, bool), "true or false"),
        str: (lambda v: isinstance(v, str), "a string"),
    }
    if hint in checks and not checks[hint][0](value):
        raise ValueError(f"field {where!r}: expected {checks[hint][1]}, got {_short(value)}")
    return value
