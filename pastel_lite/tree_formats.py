"""Conversions of tree policies: dict/JSON, scikit-learn, text rules, Python source, DOT.

JSON documents carry a schema name and version; with an env id they also carry the env's
observation and action names, so a saved tree reads on its own. Readers reject anything
unexpected with a `ValueError` naming the JSON location (`tree.left.right: ...`): malformed or
non-UTF-8 text, nesting deeper than any tree document needs (checked before parsing, so no
`RecursionError`), duplicate keys, numbers that do not fit, wrong types. The renderers write names
only as identifiers or inside string literals and refuse names with control characters.
"""

from __future__ import annotations

import json
import keyword
import math
import re
import unicodedata
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from pastel_lite.envs import EnvInfo, env_info, reads_as_obs_names
from pastel_lite.trees import _MAX_INDEX, Leaf, Split, Tree, features_used

SCHEMA, TREES_SCHEMA, VERSION = "pastel_lite/tree", "pastel_lite/trees", 1
ACTION_COLORS = ("#56B4E9", "#E69F00", "#009E73", "#F0E442", "#CC79A7", "#0072B2", "#D55E00")
"""Fill colour of action `a`'s leaves: `ACTION_COLORS[a % 7]` (Okabe–Ito, colour-blind safe)."""
_SPLIT_KEYS, _LEAF_KEYS = ("feature", "threshold", "left", "right"), ("action",)
_MAX_NESTING = 64
_MAX_JSON_DEPTH = 2 * _MAX_NESTING + 8
"""Brackets a document may nest: a tree 64 levels deep nests 2 + 64 objects; `extra` gets some room."""
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"?', re.S)
"""A JSON string literal (an unterminated one runs to the end): linear, never re-scans."""
_CONTROL = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}
"""Unicode categories a name may not hold: control, format (bidi overrides), line and paragraph breaks."""
_BRACKET_STEP = np.zeros(256, dtype=np.int8)
_BRACKET_STEP[[ord("["), ord("{")]], _BRACKET_STEP[[ord("]"), ord("}")]] = 1, -1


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


def _json_depth(text: str) -> int:
    """Return the deepest nesting of `[`/`{` in JSON `text`, brackets inside strings not counted.

    A scan without recursion, so it is safe on input `json.loads` would recurse on too deeply.
    """
    code = np.frombuffer(_STRING.sub("", text).encode("ascii", "ignore"), dtype=np.uint8)
    return int(np.cumsum(_BRACKET_STEP[code], dtype=np.int64).max(initial=0))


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


def loads(text: str | bytes) -> Any:
    """Return the JSON value of UTF-8 `text`; raise `ValueError` (never `RecursionError`) on anything bad.

    Rejects malformed JSON, bytes that are not UTF-8, nesting deeper than `_MAX_JSON_DEPTH` and
    objects with a repeated key, each with a message saying where.
    """
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(
                f"malformed JSON: the bytes are not UTF-8 text ({e.reason} at byte {e.start}); "
                "save the file as UTF-8"
            ) from None
    if not isinstance(text, str):
        raise ValueError(f"expected JSON text (str or bytes), got {type(text).__name__}")
    opened = text.count("[") + text.count("{")  # an upper bound of the nesting, counted fast
    nesting = _json_depth(text) if opened > _MAX_JSON_DEPTH else opened
    if nesting > _MAX_JSON_DEPTH:
        raise ValueError(
            f"JSON nested {nesting} levels deep, more than the {_MAX_JSON_DEPTH} a tree "
            f"document can need (trees are at most {_MAX_NESTING} levels deep); "
            "this is not a tree file"
        )
    found: list[bool] = []
    try:
        doc = json.loads(text, object_pairs_hook=lambda pairs: _flag_duplicates(pairs, found))
    except json.JSONDecodeError as e:
        raise ValueError(f"malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except (ValueError, RecursionError) as e:  # json.loads refuses integers of more than 4,300 digits
        problem = "a number has more than 4,300 digits" if "digits" in str(e) else str(e)
        raise ValueError(f"malformed JSON: {problem}; no tree document needs that") from None
    if found:
        where, key = _find_duplicate(doc)
        raise ValueError(
            f"{where}: duplicate key {_show(key)}; each field may appear once in an object "
            "(remove one of them)"
        )
    return doc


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


def _show(value: Any, limit: int = 60) -> str:
    """`repr(value)`, shortened for a message: a 401-digit number or a long string is not printed whole."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        return f"an integer with {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _index(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < _MAX_INDEX:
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
    if names is not None:
        names = [str(n) for n in names]
        for i, n in enumerate(names):
            bad = next((c for c in n if unicodedata.category(c) in _CONTROL), None)
            if bad is not None:
                raise ValueError(
                    f"{kind} name {i} ({_show(n)}) holds the control character {bad!r}; a name "
                    "must be one line of printable text (remove the character)"
                )

    def name(i: int) -> str:
        if names is None:
            return default.format(i)
        if i >= len(names):
            raise ValueError(f"tree uses {kind} {i} but only {len(names)} {kind} names were given")
        return names[i]

    return name


def _identifier(text: str) -> bool:
    """True if `text` is a Python identifier and no keyword (what source may use as a variable)."""
    return text.isidentifier() and not keyword.iskeyword(unicodedata.normalize("NFKC", text))


def to_text(
    tree: Tree,
    obs_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    digits: int = 4,
) -> str:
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


def to_python(
    tree: Tree,
    obs_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    name: str = "policy",
) -> str:
    """Return the source of a plain function `name(obs) -> int` acting like `tree` on one observation.

    Thresholds are written exactly (`repr`), so the function agrees with `act` everywhere. Names
    become code only as variables, when every used obs name is an identifier (else `obs[i]`);
    in comments an identifier stands as it is and any other name as a string literal (`repr`).
    Names with control characters (a newline could end a comment) raise `ValueError`.
    """
    if not isinstance(name, str) or not _identifier(name):
        raise ValueError(f"name must be a Python identifier, got {_show(name)}")
    to_dict(tree)  # raises on invalid nodes
    obs, action = _namer(obs_names, "feature", "obs[{}]"), _namer(action_names, "action", "{}")
    used = sorted(features_used(tree))
    named = [obs(i) for i in used]
    python = [unicodedata.normalize("NFKC", v) for v in named]  # the names Python sees (`ﬁ` is `fi`)
    as_vars = (
        obs_names is not None
        and len(set(python)) == len(python)
        and all(_identifier(v) for v in named)
        and not {"obs", unicodedata.normalize("NFKC", name)} & set(python)
    )
    label = lambda text: text if _identifier(text) else repr(text)  # noqa: E731  (a comment's text)
    lines = [
        f"def {name}(obs):",
        '    """Return the action (an int) of the tree policy for one observation."""',
    ]
    if as_vars:
        lines += [f"    {v} = obs[{i}]" for i, v in zip(used, named)]

    def walk(node: Tree, level: int) -> None:
        pad = "    " * level
        if isinstance(node, Leaf):
            note = f"  # {label(action(node.action))}" if action_names is not None else ""
            lines.append(f"{pad}return {node.action}{note}")
            return
        var = obs(node.feature) if as_vars else f"obs[{node.feature}]"
        note = f"  # {label(obs(node.feature))}" if obs_names is not None and not as_vars else ""
        lines.append(f"{pad}if {var} <= {float(node.threshold)!r}:{note}")
        walk(node.left, level + 1)
        lines.append(f"{pad}else:")
        walk(node.right, level + 1)

    walk(tree, 1)
    return "\n".join(lines) + "\n"


def to_dot(
    tree: Tree,
    obs_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    digits: int = 4,
) -> str:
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
