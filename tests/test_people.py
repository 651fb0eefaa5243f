"""Simulated people who are not Bradley–Terry in the experiments: the grid, their users, the table."""

import json

import numpy as np
import pytest

from pastel_lite import experiments as ex
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.experiment_grid import PEOPLE, priorities, satisficer_thetas, true_preferences
from pastel_lite.people_table import people_table
from pastel_lite.runs import Job, _person, run_job
from pastel_lite.users import (
    DriftingUser,
    HiddenFeatureUser,
    LapseUser,
    LexicographicUser,
    SimulatedUser,
    SkipUser,
    TieUser,
)


def test_the_people_grid_is_its_own_command():
    config = ex.ExperimentConfig()
    jobs = ex.jobs_for("people", [POTHOLE, CARTPOLE], config)
    extensions = ("PASTEL-FORGET", "PASTEL-INFO", "PASTEL-LIB", "PASTEL-NOLIB")
    people = [j for j in jobs if j.method not in extensions]
    assert {j.regime for j in people} == set(PEOPLE)
    assert {j.method for j in people} == {"PASTEL", "PASTEL-EQ7", "RDPS", "VIPER"}
    assert len(people) == 2 * 4 * (len(PEOPLE) - 1) * 35 * 3 + 2 * 4 * 12 * 3  # 12 distinct satisficers
    assert {j.theta_index for j in people if j.regime == "satisficer"} == set(satisficer_thetas())
    forget = [j for j in jobs if j.method == "PASTEL-FORGET"]  # its gain under drift, its cost without
    assert {j.regime for j in forget} == {"beta10", "drift"} and len(forget) == 2 * 2 * 35 * 3
    direction = {(j.env_id, j.regime) for j in jobs if j.method == "PASTEL-INFO"}  # beside PASTEL's own rows
    assert direction == {(CARTPOLE, "beta10"), (POTHOLE, "beta10"), (POTHOLE, "eps0.25")}
    assert sum(j.method == "PASTEL-INFO" for j in jobs) == 3 * 35 * 3
    library = {  # each library variant only where it is not PASTEL's own default
        (j.env_id, j.method, j.regime) for j in jobs if j.method in ("PASTEL-LIB", "PASTEL-NOLIB")
    }
    assert library == {
        (CARTPOLE, "PASTEL-NOLIB", "beta10"),
        (POTHOLE, "PASTEL-LIB", "beta10"),
        (POTHOLE, "PASTEL-LIB", "eps0.25"),
    }
    assert sum(j.method in ("PASTEL-LIB", "PASTEL-NOLIB") for j in jobs) == 3 * 35 * 3
    assert not {j.regime for j in ex.jobs_for("all", [POTHOLE, CARTPOLE], config)} & set(PEOPLE)


def test_each_person_wraps_the_runs_bradley_terry_user():
    theta = true_preferences()[5]
    base = SimulatedUser(theta, 10.0, np.random.default_rng(0))
    made = {p: _person(Job(POTHOLE, "PASTEL", p, 5, 0), base, 40, 100) for p in PEOPLE}
    assert isinstance(made["lapse0.1"], LapseUser) and made["lapse0.1"].eps == 0.1
    assert isinstance(made["ties0.05"], TieUser) and made["ties0.05"].delta == 0.05
    assert isinstance(made["skip0.25"], SkipUser) and made["skip0.25"].p_skip == 0.25
    drift = made["drift"]
    assert isinstance(drift, DriftingUser) and drift.n == 40
    np.testing.assert_array_equal(drift.start, true_preferences()[22])
    np.testing.assert_array_equal(drift.end, theta)
    hidden = made["hidden"]
    assert isinstance(hidden, HiddenFeatureUser) and hidden.base is base and hidden.weight == 0.5
    satisficer = made["satisficer"]  # theta 5 = (0, 0.25, 0, 0.75): coverage first, then simplicity
    assert isinstance(satisficer, LexicographicUser) and satisficer.last == 1
    assert [feature for feature, _ in satisficer.rules] == [3]


@pytest.mark.parametrize("person", list(PEOPLE))
def test_a_people_run_is_a_row_like_any_other(person):
    config = ex.ExperimentConfig.quick()
    bounds = dict(v_min=0.0, v_max=1.0)
    row = run_job(Job(POTHOLE, "RDPS", person, 5, 0), config, bounds)
    assert (row["regime"], row["beta"]) == (person, 10.0)
    assert 0.0 <= row["score"] <= 1.0 and len(json.loads(row["curve"])) == config.pastel.queries(POTHOLE)
    assert run_job(Job(POTHOLE, "RDPS", person, 5, 0), config, bounds) | {"seconds": 0} == row | {
        "seconds": 0
    }


def _row(method, regime, theta_index, seed, score):
    return dict(
        env=POTHOLE, method=method, regime=regime, theta_index=str(theta_index), seed=str(seed),
        score=str(score), clipped="0", curve="[0.5]", cosine="[]",
    )  # fmt: skip


def test_the_people_table_pairs_runs_over_theta_and_seed():
    rows = [_row("PASTEL", "skip0.25", t, 0, s) for t, s in ((0, 0.9), (1, 0.7))]
    rows += [_row("RDPS", "skip0.25", t, 0, s) for t, s in ((0, 0.5), (1, 0.6))]
    rows += [_row("PASTEL", "beta10", t, 0, s) for t, s in ((0, 1.0), (1, 0.9))]
    table = people_table(rows)
    line = next(line for line in table.splitlines() if "skips 25 %" in line)
    assert "| 0.8000 ± 0.1000 | – | 0.5500 ± 0.0500 | – | 2/2 |" in line
    assert "| +0.2500 ± 0.1500 | -0.1500 ± 0.0500 |" in line  # PASTEL - RDPS; PASTEL - PASTEL at beta = 10


def test_the_satisficers_are_the_distinct_priorities_of_the_true_preferences():
    thetas = true_preferences()
    chosen = satisficer_thetas()
    orders = [priorities(thetas[i]) for i in chosen]
    assert len(set(orders)) == len(orders) == 12  # every ordered pair of the 4 features, once
    assert {priorities(t) for t in thetas} == set(orders)
    assert priorities(np.array([0.25, 0.25, 0.5, 0.0])) == (2, 0)  # ties: the lower index first
