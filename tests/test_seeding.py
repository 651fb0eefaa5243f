"""The named random streams are the streams every committed result and session log was made with."""

import numpy as np
import pytest

from pastel_lite import seeding


def _draws(rng: np.random.Generator) -> list[int]:
    return rng.integers(0, 2**32, size=4).tolist()


@pytest.mark.parametrize(
    ("purpose", "key"),
    [
        (seeding.ESTIMATES, (0, 0)),
        (seeding.ITER_PASS, (1, 0)),
        (seeding.EVOLVE, (2, 5)),
        (seeding.RANDOM_PAIR, (3, 5)),
        (seeding.VOTE, (4, 5)),
        (seeding.PARTICLES, (5, 0)),
        (seeding.DISPLAY, (0x5E55, 5)),
    ],
)
def test_a_runs_streams_keep_their_spawn_keys(purpose, key):
    t = key[1]
    expected = np.random.default_rng(np.random.SeedSequence(123, spawn_key=key))
    assert _draws(seeding.stream(123, purpose, t)) == _draws(expected)


def test_the_baselines_and_users_streams_keep_their_keys():
    rdps = np.random.default_rng(np.random.SeedSequence(4, spawn_key=(0,)))
    assert _draws(seeding.stream(4, seeding.RDPS)) == _draws(rdps)
    user = np.random.default_rng(np.random.SeedSequence(2, spawn_key=(7, 30)))
    assert _draws(seeding.user_stream(2, 30)) == _draws(user)
    viper_depth_1 = np.random.default_rng(np.random.SeedSequence(4).spawn(6)[0])
    assert _draws(seeding.stream(4, seeding.RDPS)) == _draws(viper_depth_1)  # shared, as documented


def test_reference_streams_are_the_entropy_list_they_were_made_with():
    theta = np.array([0.25, 0.5, 0.0, 0.125])  # the grid's vectors are non-negative
    for pair, extra in ((0, []), (1, [1])):
        for sign in (1.0, -1.0):
            entropy = [2_000_000, 250_000, 500_000, 0, 125_000, int(sign > 0), *extra]
            expected = np.random.default_rng(np.random.SeedSequence(entropy))
            assert _draws(seeding.reference_stream(theta, sign, pair)) == _draws(expected)


def test_the_library_stream_is_its_entropy_list_and_its_seed_is_apart():
    expected = np.random.default_rng(np.random.SeedSequence([4_000_000]))
    assert _draws(seeding.library_stream()) == _draws(expected)
    seeds = (seeding.SCORE_SEED, seeding.REFERENCE_SEED, seeding.HIDDEN_SEED, seeding.LIBRARY_SEED)
    assert len(set(seeds)) == len(seeds)


def test_purposes_never_share_a_stream():
    keys = [(p, t) for p in (seeding.ESTIMATES, seeding.EVOLVE, seeding.DISPLAY) for t in range(3)]
    draws = {tuple(_draws(seeding.stream(0, p, t))) for p, t in keys}
    assert len(draws) == len(keys)
    assert seeding.SCORE_SEED != seeding.REFERENCE_SEED


def test_the_root_stream_is_default_rng_of_the_seed():
    assert _draws(seeding.stream_of(11)) == _draws(np.random.default_rng(11))
