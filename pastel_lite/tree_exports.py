"""Trees described for people and programs: indented text rules, Python source, Graphviz DOT.

Each is a pure function of the tree (golden strings in tests/test_tree_formats.py); drawing the
DOT is `render`'s job. Names are written only as identifiers or inside string literals, and
names with control characters (a newline could end a comment) are refused with a `ValueError`.
"""

from __future__ import annotations

import keyword
import unicodedata
from collections.abc import Sequence
from typing import Any

from pastel_lite.strict_json import shown as _show
from pastel_lite.tree_json import to_dict
from pastel_lite.tree_values import Leaf, Tree, features_used

ACTION_COLORS = ("#56B4E9", "#E69F00", "#009E73", "#F0E442", "#CC79A7", "#0072B2", "#D55E00")
"""Fill colour of action `a`'s leaves: `ACTION_COLORS[a % 7]` (Okabe–Ito, colour-blind safe)."""
_CONTROL = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}
"""Unicode categories a name may not hold: control, format (bidi overrides), line and paragraph breaks."""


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

    >>> from pastel_lite.trees import Leaf, Split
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
