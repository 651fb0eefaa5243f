"""Every checked exercise accepts a right answer and rejects wrong ones without raising."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from pastel_lite import exercises
from pastel_lite.exercises import EXERCISES, check
from pastel_lite.experiments import read_rows
from pastel_lite.trees import Leaf, Split
from pastel_lite.users import sigmoid

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
KEY = re.compile(r"""check\(\s*["'](\d{2}\.\d+)["']""")


def _grad(theta, diff, o):
    return (o - sigmoid(theta @ diff)) * diff


def _disagreement(E, F):
    i, k = np.triu_indices(len(F), k=1)
    return sigmoid((F[i] - F[k]) @ E.T).var(axis=1)


def _newton_step(theta, anchor, D, O, s):
    p = sigmoid(D @ theta)
    g = D.T @ (p - O) + (theta - anchor) / s**2
    H = (D * (p * (1 - p))[:, None]).T @ D + np.eye(len(theta)) / s**2
    return theta - np.linalg.solve(H, g)


def _entropy(q):
    return -(q * np.log(q) + (1 - q) * np.log1p(-q))


def _information(p, w):
    return _entropy(p @ w) - _entropy(p) @ w


def _scores(F, thetas, w):
    V = F @ thetas.T
    return ((V - V.min(0)) / (V.max(0) - V.min(0))) @ w


def _counts(env, method, other):
    rows = [r for r in read_rows(exercises.RESULTS) if r["env"] == env and r["regime"] == "beta10"]
    mean = {m: {} for m in (method, other)}
    for m in mean:
        for t in {int(r["theta_index"]) for r in rows}:
            mean[m][t] = np.mean(
                [float(r["score"]) for r in rows if r["method"] == m and int(r["theta_index"]) == t]
            )
    return sum(mean[method][t] > mean[other][t] for t in mean[method])


def _worst_ablation():
    rows = [r for r in read_rows(exercises.RESULTS) if r["env"] == "CartPole-v1" and r["regime"] == "beta10"]
    methods = sorted({r["method"] for r in rows if r["method"].startswith("PASTEL-")})
    return min(methods, key=lambda m: np.mean([float(r["score"]) for r in rows if r["method"] == m]))


def _angle_tree():
    from pastel_lite.rollout import episode_returns

    tree = Split(2, 0.0, Leaf(0), Leaf(1))
    return tree, float(episode_returns(tree, "CartPole-v1", 100, seed=0).mean())


def _best_steady_leaf():
    from pastel_lite.rollout import rollout_trees

    leaves = [Leaf(lane) for lane in range(3)]
    return leaves[int(np.argmax(rollout_trees(leaves, "PotholeWorld-v0", 100, seed=0).returns.mean(axis=1)))]


def _pastel_cartpole_means():
    rows = [
        r
        for r in read_rows(exercises.RESULTS)
        if (r["env"], r["method"], r["regime"]) == ("CartPole-v1", "PASTEL", "beta10")
    ]
    indices = sorted({int(r["theta_index"]) for r in rows})
    return {t: np.mean([float(r["score"]) for r in rows if int(r["theta_index"]) == t]) for t in indices}


def _median_rankings(reverse=False):
    rows = [r for r in read_rows(exercises.RESULTS) if r["regime"] == "beta10"]
    out = {}
    for env in ("CartPole-v1", "PotholeWorld-v0"):
        scores = {}
        for r in rows:
            if r["env"] == env:
                scores.setdefault(r["method"], []).append(float(r["score"]))
        ranking = sorted(scores, key=lambda m: -np.median(scores[m]))
        out[env] = ranking[::-1] if reverse else ranking
    return out


# key -> (a right answer, a wrong answer of the right type), each computed independently of the checker
ANSWERS = {
    "00.1": (lambda: (20, 40), (40, 20)),
    "00.2": (lambda: 1.0, 0.5),
    "01.1": (lambda: _angle_tree(), (Split(2, 0.0, Leaf(1), Leaf(0)), 9.0)),
    "01.3": (lambda: _best_steady_leaf(), Leaf(2)),
    "02.1": (lambda: math.log(9) / 10, 0.1),
    "02.2": (lambda: 0.5, 2.0),
    "02.3": (lambda: 0.5, 1.0),
    "02.4": (
        lambda: (lambda v: math.log(3) / (v.max() - v.min()))(np.random.default_rng(0).random((40, 4))[:, 1]),
        1.0,
    ),
    "03.1": (lambda: _grad, lambda theta, diff, o: (o - sigmoid(theta @ diff)) * theta),
    "03.2": (lambda: _disagreement, lambda E, F: _disagreement(E, F) + 0.01),
    "03.3": (
        lambda: _newton_step,
        lambda theta, anchor, D, O, s: theta - 0.01 * (D.T @ (sigmoid(D @ theta) - O)),
    ),
    "04.1": (lambda: 1.0, 0.5),
    "04.2": (
        lambda: (np.array([-1.0, 0.0]), np.array([[0.0, 0.0], [1.0, 0.0]])),
        (np.array([1.0, 0.0]), np.array([[0.0, 0.0], [1.0, 0.0]])),
    ),
    "04.3": (lambda: 4.0, 2.0),
    "05.1": (lambda: lambda q: q.max(axis=1) - q.min(axis=1), lambda q: q.max(axis=1)),
    "05.2": (
        lambda: lambda tree, obs, oracle: float(np.mean(exercises_act(tree, obs) == oracle.act(obs))),
        lambda tree, obs, oracle: 1.0,
    ),
    "06.1": (lambda: _first_stops(), (4, 4)),
    "06.2": (lambda: 0.0, 0.6),
    "06.3": (lambda: 2**6, 6),
    "07.1": (lambda: math.log(2), 1.0),
    "07.2": (lambda: _information, lambda p, w: _entropy(p @ w)),
    "07.3": (lambda: _scores, lambda F, thetas, w: (F @ thetas.T) @ w),
    "08.1": (lambda: _counts("CartPole-v1", "PASTEL", "RDPS"), -1),
    "08.2": (lambda: _worst_ablation(), "PASTEL"),
    "08.3": (lambda: _counts("CartPole-v1", "PASTEL-PFF", "PASTEL"), -1),
    "11.1": (
        lambda: min(_pastel_cartpole_means(), key=_pastel_cartpole_means().get),
        max(_pastel_cartpole_means(), key=_pastel_cartpole_means().get),
    ),
    "11.2": (lambda: _median_rankings(), _median_rankings(reverse=True)),
}


def exercises_act(tree, obs):
    from pastel_lite.trees import act

    return act(tree, obs)


def _first_stops():
    from pastel_lite.evaluate import AdaptiveConfig

    c = AdaptiveConfig(c=1.0)
    out = []
    for mean in (0.0, 1.0):
        n = next(
            n
            for n in range(1, c.rho + 1)
            if (
                c.c * math.sqrt(math.log(n) / n)
                <= c.eps_base / (1 + c.eps_scale * (mean + c.c * math.sqrt(math.log(n) / n)))
                and n >= c.n_min
            )
            or n >= c.rho
        )
        out.append(n)
    return tuple(out)


def test_every_exercise_has_answers_here():
    assert sorted(ANSWERS) == sorted(EXERCISES)


@pytest.mark.parametrize("key", sorted(EXERCISES))
def test_check_accepts_the_right_answer(key, capsys):
    assert check(key, ANSWERS[key][0]()) is True
    assert "right" in capsys.readouterr().out


@pytest.mark.parametrize("key", sorted(EXERCISES))
def test_check_rejects_a_wrong_answer_with_a_hint(key, capsys):
    assert check(key, ANSWERS[key][1]) is False
    out = capsys.readouterr().out
    assert "not yet" in out and EXERCISES[key].hint in out


@pytest.mark.parametrize("key", sorted(EXERCISES))
@pytest.mark.parametrize("wrong", [None, "a string", np.zeros((3, 3)), object()])
def test_check_never_raises_on_a_wrong_type(key, wrong, capsys):
    assert check(key, wrong) is False
    assert "not yet" in capsys.readouterr().out


def test_unknown_key_is_a_message(capsys):
    assert check("99.9", 1.0) is False
    assert "not a checked exercise" in capsys.readouterr().out


def _sources(path):
    return "".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"])


def test_every_key_mentioned_in_a_notebook_is_registered():
    mentioned = {k for path in NOTEBOOKS.rglob("*.ipynb") for k in KEY.findall(_sources(path))}
    assert mentioned, "no notebook mentions a checked exercise"
    assert mentioned <= set(EXERCISES), f"unregistered: {sorted(mentioned - set(EXERCISES))}"


def test_every_registered_key_is_asked_in_its_notebook_and_solved():
    for key in EXERCISES:
        lesson = [p for p in NOTEBOOKS.glob(f"{key[:2]}_*.ipynb")]
        assert len(lesson) == 1, f"no single lesson notebook {key[:2]}_*.ipynb for {key}"
        assert key in KEY.findall(_sources(lesson[0])), f"{lesson[0].name} does not ask {key}"
        solutions = NOTEBOOKS / "solutions" / f"{key[:2]}_solutions.ipynb"
        assert key in KEY.findall(_sources(solutions)), f"{solutions.name} does not solve {key}"
