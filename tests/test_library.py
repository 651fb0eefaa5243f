"""The library of trees grown for random preferences: the shipped files, a small regrowth, the runs' use."""

import dataclasses
import json

import numpy as np
import pytest

from pastel_lite.envs import CARTPOLE, ENV_IDS, POTHOLE
from pastel_lite.library import (
    LibrarySettings,
    build_library,
    library_path,
    library_settings,
    load_library,
    save_library,
)
from pastel_lite.pastel import init_state
from pastel_lite.pastel_config import LIBRARY, PastelConfig
from pastel_lite.population import load_population
from pastel_lite.trees import simplify, validate

SMALL = LibrarySettings(directions=3, generations=2, population=6, elitism=2, keep=2)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_shipped_library_starts_with_pi0_and_adds_distinct_valid_trees(env_id):
    library, pi0 = load_library(env_id), load_population(env_id).trees
    assert library[: len(pi0)] == pi0 and len(set(library)) == len(library)
    settings = library_settings(env_id)
    assert len(pi0) < len(library) <= len(pi0) + settings.directions * settings.keep
    assert all(validate(t, env_id) is t and simplify(t) == t for t in library)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_shipped_library_records_random_directions_not_the_grid(env_id):
    extra = json.loads(library_path(env_id).read_text())["extra"]
    directions = np.array(extra["directions"])
    assert directions.shape == (library_settings(env_id).directions, 4)
    assert np.allclose(directions.sum(axis=1), 1, atol=1e-5) and (directions > 0).all()
    on_grid = np.isclose(directions * 4, np.round(directions * 4), atol=1e-6).all(axis=1)
    assert not on_grid.any()  # a draw of a flat Dirichlet, never one of the 35 grid preferences


def test_a_small_library_is_deterministic_and_saved_as_it_was_grown(tmp_path):
    trees, directions = build_library(POTHOLE, SMALL)
    again, directions_again = build_library(POTHOLE, SMALL)
    assert trees == again and np.array_equal(directions, directions_again)
    pi0 = load_population(POTHOLE).trees
    assert tuple(trees[: len(pi0)]) == pi0 and len(trees) > len(pi0)  # 2 generations already find new trees
    save_library(POTHOLE, trees, directions, SMALL, 1.0, tmp_path)
    assert load_library(POTHOLE, tmp_path) == tuple(trees)
    assert library_settings(POTHOLE, tmp_path) == SMALL


def test_a_run_with_the_library_starts_from_pi0_and_the_library():
    config = dataclasses.replace(PastelConfig.quick(), n_queries=1)
    for env_id in (CARTPOLE, POTHOLE):
        plain = init_state(env_id, dataclasses.replace(config, library=False), seed=0)
        with_library = init_state(env_id, dataclasses.replace(config, library=True), seed=0)
        assert plain.candidates == load_population(env_id).trees
        assert with_library.candidates == load_library(env_id)
        assert with_library.n_initial == len(with_library.candidates) > len(plain.candidates)
        default = init_state(env_id, config, seed=0)  # library=None: the env's own default
        assert default.candidates == (with_library if LIBRARY[env_id] else plain).candidates
    assert LIBRARY == {CARTPOLE: True, POTHOLE: False}


def test_the_library_default_is_the_envs_and_an_explicit_choice_wins():
    assert PastelConfig().library is None
    assert PastelConfig().uses_library(CARTPOLE) and not PastelConfig().uses_library(POTHOLE)
    for flag in (True, False):
        config = PastelConfig(library=flag)
        assert config.uses_library(CARTPOLE) is flag and config.uses_library(POTHOLE) is flag
    with pytest.raises(ValueError, match="unknown env id"):
        PastelConfig().uses_library("Nope-v0")


def test_bad_settings_and_missing_files_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="elitism < population"):
        LibrarySettings(population=4, elitism=4)
    with pytest.raises(ValueError, match="directions, generations and keep >= 1"):
        LibrarySettings(keep=0)
    with pytest.raises(ValueError, match="no library file .*make_libraries.py"):
        load_library(CARTPOLE, tmp_path)
    with pytest.raises(ValueError, match="unknown env id"):
        library_path("Nope-v0")
