"""Tree documents in JSON: `to_json`/`from_json` for one tree, `trees_to_json`/`trees_from_json` for many.

Documents carry a schema name and version; with an env id they also carry the env's
observation and action names, so a saved tree reads on its own. Readers reject anything
unexpected with a `ValueError` naming the JSON location (`tree.left.right: ...`): malformed or
non-UTF-8 text, nesting deeper than any tree document needs (checked before parsing, so no
`RecursionError`), duplicate keys (all four by `strict_json.loads`), numbers that do not fit,
wrong types, unknown or missing fields.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from pastel_lite.envs import EnvInfo, env_info, reads_as_obs_names
from pastel_lite.strict_json import JSONRefused, loads as strict_loads, shown as _show
from pastel_lite.tree_values import MAX_INDEX, Leaf, Split, Tree

SCHEMA, TREES_SCHEMA, VERSION = "pastel_lite/tree", "pastel_lite/trees", 1
_SPLIT_KEYS, _LEAF_KEYS = ("feature", "threshold", "left", "right"), ("action",)
_MAX_NESTING = 64
_MAX_JSON_DEPTH = 2 * _MAX_NESTING + 8
"""Brackets a document may nest: a tree 64 levels deep nests 2 + 64 objects; `extra` gets some room."""


class TreeBundle(NamedTuple):
    """What `trees_from_json` returns: the trees, the env id they were saved for, extra data."""

    trees: list[Tree]
    env_id: str | None
    extra: dict[str, Any]


def to_dict(tree: Tree, where: str = "tree") -> dict[str, Any]:
    """Return the tree as nested dicts: `{"feature", "threshold", "left", "right"}` or `{"action"}`."""
    if isinstance(tree, Leaf):
        return {"action": _index(tree.action, f"{where}.action")}
    if not isinstance(tree, Split):
        raise ValueError(f"{where}: expected Leaf or Split, got {type(tree).__name__}")
    return {
        "feature": _index(tree.feature, f"{where}.feature"),
        "threshold": _threshold(tree.threshold, f"{where}.threshold"),
        "left": to_dict(tree.left, f"{where}.left"),
        "right": to_dict(tree.right, f"{where}.right"),
    }


def from_dict(node: Any, env_id: str | None = None, where: str = "tree") -> Tree:
    """Return the tree encoded by `to_dict`; with `env_id`, also check feature and action ranges.

    `where` names the root in error messages. The depth cap is not checked: `validate` does that.
    """
    return _decode(node, env_info(env_id) if env_id is not None else None, where, 0)


def _decode(node: Any, info: EnvInfo | None, where: str, level: int) -> Tree:
    if level > _MAX_NESTING:
        raise ValueError(f"{where}: nodes are nested more than {_MAX_NESTING} levels deep")
    if not isinstance(node, dict):
        raise ValueError(
            f'{where}: expected an object, {{"action"}} for a leaf or {{"feature", "threshold", "left", '
            f'"right"}} for a split, got {type(node).__name__}'
        )
    kind, expected = ("leaf", _LEAF_KEYS) if "action" in node else ("split", _SPLIT_KEYS)
    unknown = [k for k in node if k not in expected]
    missing = [k for k in expected if k not in node]
    if unknown or missing:
        problem = f"unknown field(s) {_show(unknown)}" if unknown else f"missing field(s) {missing}"
        raise ValueError(f"{where}: {problem}; a {kind} has exactly the fields {list(expected)}")
    if kind == "leaf":
        action = _index(node["action"], f"{where}.action")
        if info is not None and action >= info.n_actions:
            raise ValueError(f"{where}.action: action {action} is out of range; {_actions_of(info)}")
        return Leaf(action)
    feature = _index(node["feature"], f"{where}.feature")
    if info is not None and feature >= info.obs_dim:
        raise ValueError(f"{where}.feature: feature {feature} is out of range; {_obs_of(info)}")
    return Split(
        feature,
        _threshold(node["threshold"], f"{where}.threshold"),
        _decode(node["left"], info, f"{where}.left", level + 1),
        _decode(node["right"], info, f"{where}.right", level + 1),
    )


def to_json(tree: Tree, env_id: str | None = None, indent: int | None = None) -> str:
    """Return a versioned JSON document of `tree`; with `env_id`, check ranges and add its names."""
    doc = _header(SCHEMA, env_id)
    doc["tree"] = to_dict(tree)
    if env_id is not None:
        from_dict(doc["tree"], env_id)
    return json.dumps(doc, indent=indent, allow_nan=False)


def from_json(text: str | bytes, env_id: str | None = None) -> Tree:
    """Return the tree in a `to_json` document; `env_id` (optional) must match the saved one.

    Feature and action ranges are checked against the env; the depth cap is not (`validate`).
    """
    doc = _load(text, SCHEMA, "tree")
    return from_dict(doc["tree"], _env_of(doc, env_id))


def trees_to_json(
    trees: Sequence[Tree],
    env_id: str | None,
    extra: dict[str, Any] | None = None,
    indent: int | None = None,
) -> str:
    """Return one versioned JSON document holding a list of trees and JSON-able `extra` data."""
    doc = _header(TREES_SCHEMA, env_id)
    doc["extra"] = dict(extra or {})
    doc["trees"] = [to_dict(t, f"trees[{i}]") for i, t in enumerate(trees)]
    if env_id is not None:
        for i, node in enumerate(doc["trees"]):
            from_dict(node, env_id, f"trees[{i}]")
    try:
        return json.dumps(doc, indent=indent, allow_nan=False)
    except TypeError as e:
        raise ValueError(f"extra must hold only JSON values (dict, list, str, number): {e}") from None


def trees_from_json(text: str | bytes, env_id: str | None = None) -> TreeBundle:
    """Return `(trees, env_id, extra)` from a `trees_to_json` document."""
    doc = _load(text, TREES_SCHEMA, "trees", optional=("extra",))
    env = _env_of(doc, env_id)
    if not isinstance(doc["trees"], list):
        raise ValueError(f"trees: expected a list of trees, got {type(doc['trees']).__name__}")
    if not isinstance(doc.get("extra", {}), dict):
        raise ValueError(f"extra: expected an object, got {type(doc['extra']).__name__}")
    trees = [from_dict(node, env, f"trees[{i}]") for i, node in enumerate(doc["trees"])]
    return TreeBundle(trees, env, doc.get("extra", {}))


def _header(schema: str, env_id: str | None) -> dict[str, Any]:
    doc: dict[str, Any] = {"schema": schema, "version": VERSION}
    if env_id is not None:
        info = env_info(env_id)
        doc.update(env_id=env_id, obs_names=list(info.obs_names), action_names=list(info.action_names))
    return doc


def loads(text: str | bytes) -> Any:
    """Return the JSON value of UTF-8 `text`; raise `ValueError` (never `RecursionError`) on anything bad.

    `strict_json.loads` with a tree document's limits, worded for it: rejects malformed JSON,
    bytes that are not UTF-8, nesting deeper than `_MAX_JSON_DEPTH` and objects with a repeated
    key, each with a message saying where.
    """
    try:
        return strict_loads(text, max_nesting=_MAX_JSON_DEPTH)
    except JSONRefused as e:
        raise ValueError(_worded(e)) from None


def _worded(e: JSONRefused) -> str:
    """The message of a tree reader for what `strict_json.loads` refused."""
    if e.kind == "nesting":
        return (
            f"JSON nested {e.nesting} levels deep, more than the {_MAX_JSON_DEPTH} a tree "
            f"document can need (trees are at most {_MAX_NESTING} levels deep); "
            "this is not a tree file"
        )
    if e.kind == "syntax":
        return f"malformed JSON at line {e.line}, column {e.column}: {e.problem}"
    if e.kind == "encoding":
        return f"malformed JSON: {e}"
    if e.kind == "number":
        return f"malformed JSON: {e}; no tree document needs that"
    return str(e)  # "type", "duplicate": already a located message


def _load(text: str | bytes, schema: str, body: str, optional: tuple[str, ...] = ()) -> dict[str, Any]:
    doc = loads(text)
    if not isinstance(doc, dict) or doc.get("schema") not in (SCHEMA, TREES_SCHEMA):
        raise ValueError(f'not a pastel_lite tree document: expected an object with "schema": "{schema}"')
    if doc["schema"] != schema:
        reader = "trees_from_json" if doc["schema"] == TREES_SCHEMA else "from_json"
        raise ValueError(f"this document holds {doc['schema']!r}, not {schema!r}; read it with {reader}")
    version = doc.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(f"version: expected a positive integer, got {_show(version)}")
    if version > VERSION:
        raise ValueError(
            f"version: the document has schema version {_show(version)}, this pastel_lite reads up to "
            f"{VERSION}; upgrade pastel_lite to read it"
        )
    allowed = ("schema", "version", "env_id", "obs_names", "action_names", body, *optional)
    unknown = [k for k in doc if k not in allowed]
    if unknown:
        raise ValueError(f"unknown top-level field(s) {_show(unknown)}; allowed: {list(allowed)}")
    if body not in doc:
        raise ValueError(f'missing top-level field "{body}"')
    return doc


def _env_of(doc: dict[str, Any], env_id: str | None) -> str | None:
    saved = doc.get("env_id")
    if saved is not None and env_id is not None and saved != env_id:
        raise ValueError(f"env_id: the document was saved for {_show(saved)}, not {env_id!r}")
    env = saved if saved is not None else env_id
    if env is None:
        return None
    info = env_info(env)
    if "obs_names" in doc and not reads_as_obs_names(env, doc["obs_names"]):
        raise ValueError(
            f"obs_names: the document says {_show(doc['obs_names'])} but {env} has {list(info.obs_names)!r}"
        )
    if "action_names" in doc and doc["action_names"] != list(info.action_names):
        raise ValueError(
            f"action_names: the document says {_show(doc['action_names'])} but {env} has "
            f"{list(info.action_names)!r}"
        )
    return env


def _index(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < MAX_INDEX:
        raise ValueError(f"{where}: expected a non-negative integer below 2**31, got {_show(value)}")
    return int(value)


def _threshold(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where}: expected a number, got {_show(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ValueError(
            f"{where}: threshold is {_show(value)}, too large for a float (|x| < 1.8e308); "
            "write a finite threshold"
        ) from None
    if not math.isfinite(number):
        raise ValueError(f"{where}: threshold must be finite, got {_show(value)}")
    return number


def _obs_of(info: EnvInfo) -> str:
    return f"{info.env_id} observations have {info.obs_dim} ({', '.join(info.obs_names)})"


def _actions_of(info: EnvInfo) -> str:
    return f"{info.env_id} has {info.n_actions} actions ({', '.join(info.action_names)})"
