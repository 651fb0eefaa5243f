"""Fuzz of the tree readers: whatever the input, `from_json`, `trees_from_json` and `from_dict`
return a valid tree or raise `ValueError`, never another exception.

The number of examples per test comes from `PASTEL_FUZZ_EXAMPLES` (default 300); the resolving
run used 10,000: `PASTEL_FUZZ_EXAMPLES=10000 .venv/bin/python -m pytest tests/test_tree_input_fuzz.py`.
"""

from __future__ import annotations

import json
import os

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.tree_formats import from_dict, from_json, to_dict, to_json, trees_from_json, trees_to_json
from pastel_lite.trees import Leaf, Split, act, features_used, validate
from tests.strategies import random_trees

EXAMPLES = int(os.environ.get("PASTEL_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))

# JSON values, including the awkward ones: huge integers, non-finite floats, deep lists.
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(-(10**420), 10**420),
    st.floats(),
    st.text(max_size=8),
    st.sampled_from(["action", "feature", "threshold", "left", "tree", "schema"]),
)
json_values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(
            st.sampled_from(["action", "feature", "threshold", "left", "right", "x"]) | st.text(max_size=4),
            inner,
            max_size=5,
        ),
    ),
    max_leaves=6,
)
node_keys = st.sampled_from(["action", "feature", "threshold", "left", "right", "colour"])


@st.composite
def tree_like(draw: st.DrawFn, level: int = 0) -> object:
    """A dict that looks like an encoded tree node, with any field possibly wrong."""
    if level > 5 or draw(st.booleans()):
        node = {"action": draw(st.one_of(st.integers(-2, 4), json_values))}
    else:
        node = {
            "feature": draw(st.one_of(st.integers(-1, 5), json_values)),
            "threshold": draw(st.one_of(st.floats(), st.integers(-(10**400), 10**400), json_values)),
            "left": draw(tree_like(level + 1)),
            "right": draw(tree_like(level + 1)),
        }
    for _ in range(draw(st.integers(0, 1))):  # sometimes a field too many or too few
        key = draw(node_keys)
        if draw(st.booleans()):
            node.pop(key, None)
        else:
            node[key] = draw(json_values)
    return node


def _valid_text(data: st.DataObject) -> str:
    env_id = data.draw(st.sampled_from([CARTPOLE, POTHOLE]))
    if data.draw(st.booleans()):
        tree = data.draw(random_trees(env_id, max_depth=3))
        return to_json(tree, data.draw(st.sampled_from([env_id, None])))
    forest = data.draw(st.lists(random_trees(env_id, max_depth=2), max_size=3))
    return trees_to_json(forest, env_id, {"k": 1})


def _mutate(data: st.DataObject, text: str) -> str:
    """Apply a few random edits: cut, insert (brackets, quotes, digits, bytes), duplicate a slice."""
    pieces = [
        "{",
        "}",
        "[",
        "]",
        '"',
        ",",
        ":",
        "\\",
        "9" * 400,
        "1e999",
        "NaN",
        "-",
        '"action": 0, ',
        "\x00",
        '{"a":' * 300,
        "\ud800",
        "é",
        '"feature": 1, "feature": 2, ',
    ]
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        j = data.draw(st.integers(i, min(len(text), i + 40)))
        edit = data.draw(st.integers(0, 3))
        if edit == 0:
            text = text[:i] + text[j:]
        elif edit == 1:
            text = text[:i] + data.draw(st.sampled_from(pieces) | st.text(max_size=6)) + text[i:]
        elif edit == 2:
            text = text[:i] + text[i:j] * data.draw(st.integers(2, 200)) + text[j:]
        else:
            text = text[:i] + data.draw(st.sampled_from(pieces)) + text[j:]
    return text


def _read(reader, text) -> object:
    """Call `reader(text)`; return its result, or None when it raised `ValueError` (anything else fails)."""
    try:
        return reader(text)
    except ValueError:
        return None


def _check_tree(tree: object) -> None:
    """A tree a reader returned is a real tree: it serialises back and acts (when its features fit)."""
    assert isinstance(tree, (Leaf, Split))
    assert from_json(to_json(tree)) == tree
    assert from_dict(to_dict(tree)) == tree
    if max(features_used(tree), default=-1) < 64:
        assert act(tree, np.zeros((2, 64))).shape == (2,)


@FUZZ
@given(st.data())
def test_from_json_on_mutated_documents_returns_a_tree_or_raises_value_error(data):
    text = _mutate(data, _valid_text(data))
    if data.draw(st.booleans()):
        text = text.encode("utf-8", "surrogatepass") + data.draw(st.binary(max_size=3))
    for reader in (from_json, lambda t: trees_from_json(t).trees):
        result = _read(reader, text)
        for tree in result if isinstance(result, list) else [result] if result is not None else []:
            _check_tree(tree)


@FUZZ
@given(st.data())
def test_from_json_on_generated_structures_returns_a_tree_or_raises_value_error(data):
    doc = {
        "schema": data.draw(st.sampled_from(["pastel_lite/tree", "pastel_lite/trees", "x"])),
        "version": data.draw(st.one_of(st.just(1), json_values)),
    }
    if data.draw(st.booleans()):
        doc["env_id"] = data.draw(st.sampled_from([CARTPOLE, POTHOLE]) | json_values)
    if data.draw(st.booleans()):
        key = data.draw(st.sampled_from(["obs_names", "action_names", "extra", "junk"]))
        doc[key] = data.draw(json_values)
    doc["tree"] = data.draw(tree_like())
    doc["trees"] = data.draw(st.lists(tree_like(), max_size=2) | json_values)
    text = json.dumps(doc, allow_nan=True)
    for reader in (from_json, lambda t: trees_from_json(t).trees):
        result = _read(reader, text)
        for tree in result if isinstance(result, list) else [result] if result is not None else []:
            _check_tree(tree)
    env_id = data.draw(st.sampled_from([CARTPOLE, POTHOLE, None]))
    tree = _read(lambda node: from_dict(node, env_id), doc["tree"])
    if tree is not None:
        _check_tree(tree)
        if env_id is not None:  # in range for the env: only the depth cap is left to `validate`
            assert validate(tree, env_id, max_depth=64) is tree


@FUZZ
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_from_json_on_arbitrary_text_and_bytes(text):
    assert _read(from_json, text) is None or isinstance(_read(from_json, text), (Leaf, Split))
    assert _read(trees_from_json, text) is None or isinstance(_read(trees_from_json, text), tuple)
