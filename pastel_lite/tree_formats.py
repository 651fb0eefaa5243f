"""Conversions of tree policies: dict/JSON, scikit-learn, text rules, Python source, DOT.

JSON documents carry a schema name and version; with an env id they also carry the env's
observation and action names, so a saved tree reads on its own. Readers reject anything
unexpected with a `ValueError` naming the JSON location (`tree.left.right: ...`).
"""

from __future__ import annotations

import json
import keyword
import math
from typing import Any, NamedTuple, Sequence

import numpy as np

from pastel_lite.envs import EnvInfo, env_info
from pastel_lite.trees import Leaf, Split, Tree, features_used

SCHEMA, TREES_SCHEMA, VERSION = "pastel_lite/tree", "pastel_lite/trees", 1
ACTION_COLORS = ("#56B4E9", "#E69F00", "#009E73", "#F0E442", "#CC79A7", "#0072B2", "#D55E00")
"""Fill colour of action `a`'s leaves: `ACTION_COLORS[a % 7]` (Okabe–Ito, colour-blind safe)."""
_SPLIT_KEYS, _LEAF_KEYS = ("feature", "threshold", "left", "right"), ("action",)
_MAX_NESTING = 64


class TreeBundle(NamedTuple):
    """What `trees_from_json` returns: the trees, the env id they were saved for, extra data."""

    trees: list[Tree]
    env_id: str | None
    extra: dict[str, Any]


# --- dict / JSON ------------------------------------------------------------------------------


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
        problem = f"unknown field(s) {unknown}" if unknown else f"missing field(s) {missing}"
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


def _load(text: str | bytes, schema: str, body: str, optional: tuple[str, ...] = ()) -> dict[str, Any]:
    if not isinstance(text, (str, bytes, bytearray)):
        raise ValueError(f"expected JSON text (str or bytes), got {type(text).__name__}")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"malformed JSON: the bytes are not UTF-8 text ({e.reason} at byte {e.start})") from None
    if not isinstance(doc, dict) or doc.get("schema") not in (SCHEMA, TREES_SCHEMA):
        raise ValueError(f'not a pastel_lite tree document: expected an object with "schema": "{schema}"')
    if doc["schema"] != schema:
        reader = "trees_from_json" if doc["schema"] == TREES_SCHEMA else "from_json"
        raise ValueError(f"this document holds {doc['schema']!r}, not {schema!r}; read it with {reader}")
    version = doc.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(f"version: expected a positive integer, got {version!r}")
    if version > VERSION:
        raise ValueError(
            f"version: the document has schema version {version}, this pastel_lite reads up to "
            f"{VERSION}; upgrade pastel_lite to read it"
        )
    allowed = ("schema", "version", "env_id", "obs_names", "action_names", body, *optional)
    unknown = [k for k in doc if k not in allowed]
    if unknown:
        raise ValueError(f"unknown top-level field(s) {unknown}; allowed: {list(allowed)}")
    if body not in doc:
        raise ValueError(f'missing top-level field "{body}"')
    return doc


def _env_of(doc: dict[str, Any], env_id: str | None) -> str | None:
    saved = doc.get("env_id")
    if saved is not None and env_id is not None and saved != env_id:
        raise ValueError(f"env_id: the document was saved for {saved!r}, not {env_id!r}")
    env = saved if saved is not None else env_id
    if env is None:
        return None
    info = env_info(env)
    for key, names in (("obs_names", info.obs_names), ("action_names", info.action_names)):
        if key in doc and doc[key] != list(names):
            raise ValueError(f"{key}: the document says {doc[key]!r} but {env} has {list(names)!r}")
    return env


def _index(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{where}: expected a non-negative integer, got {value!r}")
    return int(value)


def _threshold(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where}: threshold must be finite, got {value!r}")
    return float(value)


def _obs_of(info: EnvInfo) -> str:
    return f"{info.env_id} observations have {info.obs_dim} ({', '.join(info.obs_names)})"


def _actions_of(info: EnvInfo) -> str:
    return f"{info.env_id} has {info.n_actions} actions ({', '.join(info.action_names)})"


# --- scikit-learn -----------------------------------------------------------------------------


def from_sklearn(clf: Any) -> Tree:
    """Return the tree policy of a fitted `sklearn.tree.DecisionTreeClassifier` with integer labels.

    Leaves take the class `clf.predict` would (argmax of the leaf's class weights, mapped
    through `clf.classes_`). sklearn compares `float32(x) <= threshold`, we compare `x` itself,
    so the two can differ only for `x` within float32 rounding of a threshold.
    """
    t = getattr(clf, "tree_", None)
    if t is None or not hasattr(clf, "classes_"):
        raise ValueError("expected a fitted sklearn DecisionTreeClassifier (call clf.fit first)")
    if t.n_outputs != 1:
        raise ValueError(f"expected a single-output classifier, got {t.n_outputs} outputs")
    classes = np.asarray(clf.classes_)
    if classes.dtype.kind not in "iuf" or not np.all(classes == np.round(classes)) or classes.min() < 0:
        raise ValueError(f"class labels must be non-negative integer actions, got {classes.tolist()}")

    # Each `tree_` attribute access builds a new array: read every node array once.
    left, right = t.children_left.tolist(), t.children_right.tolist()
    feature, threshold = t.feature.tolist(), t.threshold.tolist()
    action = [int(c) for c in classes[np.argmax(t.value[:, 0, :], axis=1)]]

    def build(i: int) -> Tree:
        if left[i] == right[i]:  # sklearn marks leaves with -1 for both
            return Leaf(action[i])
        return Split(feature[i], threshold[i], build(left[i]), build(right[i]))

    return build(0)


# --- text, Python, DOT ------------------------------------------------------------------------


def _namer(names: Sequence[str] | None, kind: str, default: str) -> Any:
    def name(i: int) -> str:
        if names is None:
            return default.format(i)
        if i >= len(names):
            raise ValueError(f"tree uses {kind} {i} but only {len(names)} {kind} names were given")
        return str(names[i])

    return name


def to_text(tree: Tree, obs_names: Sequence[str] | None = None, action_names: Sequence[str] | None = None,
            digits: int = 4) -> str:
    """Return the tree as indented rules like sklearn's `export_text` (thresholds to `digits` digits).

    >>> print(to_text(Split(0, 12.5, Leaf(0), Leaf(2)), ["x"], ["lane 0", "lane 1", "lane 2"]), end="")
    |--- x <= 12.5
    |   |--- action: lane 0
    |--- x >  12.5
    |   |--- action: lane 2
    """
    to_dict(tree)  # raises on invalid nodes
    obs, action = _namer(obs_names, "feature", "obs[{}]"), _namer(action_names, "action", "{}")
    lines: list[str] = []

    def walk(node: Tree, level: int) -> None:
        bar = "|   " * level + "|--- "
        if isinstance(node, Leaf):
            lines.append(f"{bar}action: {action(node.action)}")
            return
        t = f"{node.threshold:.{digits}g}"
        lines.append(f"{bar}{obs(node.feature)} <= {t}")
        walk(node.left, level + 1)
        lines.append(f"{bar}{obs(node.feature)} >  {t}")
        walk(node.right, level + 1)

    walk(tree, 0)
    return "\n".join(lines) + "\n"


def to_python(tree: Tree, obs_names: Sequence[str] | None = None, action_names: Sequence[str] | None = None,
              name: str = "policy") -> str:
    """Return the source of a plain function `name(obs) -> int` acting like `tree` on one observation.

    Thresholds are written exactly (`repr`), so the function agrees with `act` everywhere.
    """
    if not name.isidentifier() or keyword.iskeyword(name):
        raise ValueError(f"name must be a Python identifier, got {name!r}")
    to_dict(tree)  # raises on invalid nodes
    obs, action = _namer(obs_names, "feature", "obs[{}]"), _namer(action_names, "action", "{}")
    used = sorted(features_used(tree))
    named = [obs(i) for i in used]
    as_vars = obs_names is not None and len(set(named)) == len(named) and all(
        v.isidentifier() and not keyword.iskeyword(v) and v not in ("obs", name) for v in named)
    lines = [f"def {name}(obs):", '    """Return the action (an int) of the tree policy for one observation."""']
    if as_vars:
        lines += [f"    {v} = obs[{i}]" for i, v in zip(used, named)]

    def walk(node: Tree, level: int) -> None:
        pad = "    " * level
        if isinstance(node, Leaf):
            note = f"  # {action(node.action)}" if action_names is not None else ""
            lines.append(f"{pad}return {node.action}{note}")
            return
        var = obs(node.feature) if as_vars else f"obs[{node.feature}]"
        note = f"  # {obs(node.feature)}" if obs_names is not None and not as_vars else ""
        lines.append(f"{pad}if {var} <= {float(node.threshold)!r}:{note}")
        walk(node.left, level + 1)
        lines.append(f"{pad}else:")
        walk(node.right, level + 1)

    walk(tree, 1)
    return "\n".join(lines) + "\n"


def to_dot(tree: Tree, obs_names: Sequence[str] | None = None, action_names: Sequence[str] | None = None,
           digits: int = 4) -> str:
    """Return a Graphviz DOT description: boxed tests, leaves filled with `ACTION_COLORS[action]`.

    The edge labelled "true" leads to the subtree for `obs[feature] <= threshold`.
    """
    to_dict(tree)  # raises on invalid nodes
    obs, action = _namer(obs_names, "feature", "obs[{}]"), _namer(action_names, "action", "action {}")
    lines = [
        "digraph tree {",
        "  ordering=out;",
        '  node [shape=box, style="rounded,filled", fillcolor="white", fontname="Helvetica"];',
        '  edge [fontname="Helvetica", fontsize=10];',
    ]
    count = 0

    def walk(node: Tree) -> str:
        nonlocal count
        nid, count = f"n{count}", count + 1
        if isinstance(node, Leaf):
            color = ACTION_COLORS[node.action % len(ACTION_COLORS)]
            lines.append(f'  {nid} [label="{_escape(action(node.action))}", fillcolor="{color}"];')
            return nid
        lines.append(f'  {nid} [label="{_escape(obs(node.feature))} <= {node.threshold:.{digits}g}"];')
        for child, label in ((node.left, "true"), (node.right, "false")):
            lines.append(f'  {nid} -> {walk(child)} [label="{label}"];')
        return nid

    walk(tree)
    return "\n".join(lines + ["}"]) + "\n"


def _escape(label: str) -> str:
    return label.replace("\\", "\\\\").replace('"', '\\"')
