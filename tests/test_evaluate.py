"""Adaptive evaluation: the stopping rule's bounds, caching, common random numbers, batching, and the
speculative rounds against the plain ones."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pastel_lite import speculative_evaluation
from pastel_lite.adaptive import adaptive_rollouts
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.evaluate import AdaptiveConfig, Evaluator, should_stop
from pastel_lite.population import load_population
from pastel_lite.speculative_evaluation import speculative_rollouts
from pastel_lite.trees import Leaf, Split

BALANCER = Split(3, 0.0, Leaf(0), Leaf(1))  # push towards the pole's angular velocity
TREES = {
    CARTPOLE: [Leaf(0), Split(2, 0.0, Leaf(0), Leaf(1)), BALANCER],
    POTHOLE: [Leaf(0), Leaf(1), Split(0, 20.0, Leaf(1), Leaf(2))],
}


@settings(max_examples=200, deadline=None)
@given(
    mean=st.floats(0, 1),
    n=st.integers(1, 80),
    n_min=st.integers(3, 12),
    rho=st.integers(12, 64),
    c=st.floats(0, 3),
)
def test_rule_never_stops_before_n_min_and_always_at_rho(mean, n, n_min, rho, c):
    cfg = AdaptiveConfig(c=c, n_min=n_min, rho=rho)
    stop = bool(should_stop(np.array([mean]), np.array([n]), cfg)[0])
    if n < n_min:
        assert not stop
    if n >= rho:
        assert stop


@settings(max_examples=100, deadline=None)
@given(
    first=st.one_of(st.none(), st.integers(1, 40)),
    batch=st.integers(1, 12),
    n_min=st.integers(3, 12),
    rho=st.integers(12, 40),
)
def test_rounds_fill_exactly_rho_and_start_with_first(first, batch, n_min, rho):
    cfg = AdaptiveConfig(first=first, batch=batch, n_min=n_min, rho=rho)
    done, sizes = 0, []
    while done < rho:
        sizes.append(cfg.round_size(done))
        done += sizes[-1]
    assert done == rho and all(s >= 1 for s in sizes)
    assert sizes[0] == min(batch if first is None else first, rho)
    assert all(s == min(batch, rho - sum(sizes[:i])) for i, s in enumerate(sizes) if i)


@pytest.mark.parametrize("first", [None, 4, 6, 16, 40])
def test_adaptive_episode_counts_are_round_boundaries_between_n_min_and_rho(first):
    cfg = AdaptiveConfig(first=first, batch=4, rho=16)
    ev = Evaluator(CARTPOLE, cfg)
    ev.features(TREES[CARTPOLE])
    n = ev.episodes_of(TREES[CARTPOLE])
    boundaries, done = set(), 0
    while done < cfg.rho:
        done += cfg.round_size(done)
        boundaries.add(done)
    assert set(n.tolist()) <= boundaries
    # a tree stops at the first boundary where the rule holds, never before n_min, never after rho
    assert ((n >= cfg.n_min) & (n <= cfg.rho)).all()
    assert n[TREES[CARTPOLE].index(Leaf(0))] == min(b for b in boundaries if b >= cfg.n_min)


def test_rule_matches_eq_9_10_by_hand():
    cfg = AdaptiveConfig(c=0.8, eps_base=0.4, eps_scale=2.0, rho=1000)
    mean, n = np.linspace(0, 1, 11), np.arange(4, 400, 7)
    M, Nn = np.meshgrid(mean, n)
    bonus = 0.8 * np.sqrt(np.log(Nn) / Nn)
    expected = bonus <= 0.4 / (1 + 2.0 * (M + bonus))
    assert np.array_equal(should_stop(M.ravel(), Nn.ravel(), cfg), expected.ravel())
    # a better tree needs more episodes before the rule is satisfied
    first = [n[np.argmax(expected[:, j])] for j in range(len(mean))]
    assert np.all(np.diff(first) >= 0) and first[-1] > first[0]


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_adaptive_episodes_stay_between_n_min_and_rho_and_the_cache_is_used(env_id):
    cfg = AdaptiveConfig(rho=16, batch=4)
    ev = Evaluator(env_id, cfg)
    F = ev.features(TREES[env_id])
    n = ev.episodes_of(TREES[env_id])
    assert F.shape == (3, 4) and ((0 <= F) & (F <= 1)).all()
    assert ((cfg.n_min <= n) & (n <= cfg.rho)).all()
    assert ev.episodes == n.sum() and ev.rollout_calls == 1 + (n.max() - min(cfg.first, cfg.rho)) // cfg.batch
    before = ev.stats()
    again = ev.features(TREES[env_id][::-1] + TREES[env_id][:1])
    assert np.array_equal(again, np.vstack([F[::-1], F[:1]]))
    assert ev.stats() == {**before, "cache_hits": before["cache_hits"] + 4}


def test_adaptive_features_equal_fixed_features_over_the_same_episodes():
    ev = Evaluator(CARTPOLE, AdaptiveConfig(rho=12, batch=4), seed=3)
    F = ev.features(TREES[CARTPOLE])
    for tree, f, n in zip(TREES[CARTPOLE], F, ev.episodes_of(TREES[CARTPOLE])):
        fixed = Evaluator(CARTPOLE, adaptive=None, seed=3, n_episodes=int(n))
        assert np.allclose(fixed.features([tree])[0], f)


def test_bad_trees_stop_earlier_than_good_ones():
    good = Split(2, 0.0, Split(3, 0.5, Leaf(0), Leaf(1)), Split(3, -0.5, Leaf(0), Leaf(1)))  # returns 500
    ev = Evaluator(CARTPOLE)
    f = ev.features([Leaf(0), BALANCER, good])
    n = ev.episodes_of([Leaf(0), BALANCER, good])
    assert f[0, 0] < f[1, 0] < f[2, 0] and n[0] <= n[1] < n[2]


def test_fixed_mode_rolls_out_n_episodes_per_tree():
    ev = Evaluator(POTHOLE, adaptive=None, n_episodes=5)
    ev.features(TREES[POTHOLE] + TREES[POTHOLE])
    assert ev.episodes == 15 and ev.rollout_calls == 1 and ev.cache_hits == 0
    assert ev.features([]).shape == (0, 4)


def test_bad_inputs():
    with pytest.raises(ValueError, match="n_min"):
        AdaptiveConfig(n_min=2)
    with pytest.raises(ValueError, match="n_min"):
        AdaptiveConfig(n_min=8, rho=4)
    with pytest.raises(ValueError, match="first"):
        AdaptiveConfig(first=0)
    with pytest.raises(ValueError, match="unknown env id"):
        Evaluator("MountainCar-v0")
    with pytest.raises(ValueError, match="n_episodes"):
        Evaluator(CARTPOLE, adaptive=None, n_episodes=0)


MIXED = {  # short, medium and 500-step CartPole trees; PotholeWorld trees of different returns
    CARTPOLE: [
        Leaf(0),
        BALANCER,
        Split(2, 0.0, Split(3, 0.5, Leaf(0), Leaf(1)), Split(3, -0.5, Leaf(0), Leaf(1))),
        Split(2, 0.02, Leaf(0), Leaf(1)),
    ],
    POTHOLE: TREES[POTHOLE] + [Split(0, 40.0, Leaf(2), Leaf(1))],
}


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
@pytest.mark.parametrize(
    "cfg",
    [
        AdaptiveConfig(),
        AdaptiveConfig(first=4, batch=4, rho=16, c=1.0),
        AdaptiveConfig(first=None, batch=3, rho=12, n_min=3),
    ],
)
def test_speculative_evaluation_gives_the_same_features_in_fewer_rollouts(env_id, cfg):
    plain, fast = Evaluator(env_id, cfg, speculate=False), Evaluator(env_id, cfg)
    F_plain, F_fast = plain.features(MIXED[env_id]), fast.features(MIXED[env_id])
    assert np.array_equal(F_plain, F_fast)
    assert np.array_equal(plain.episodes_of(MIXED[env_id]), fast.episodes_of(MIXED[env_id]))
    assert fast.episodes == plain.episodes and plain.discarded_steps == 0
    # every step is counted: the used ones are exactly the plain evaluator's
    assert fast.env_steps - fast.discarded_steps == plain.env_steps
    rounds = plain.rollout_calls
    assert fast.rollout_calls == -(-rounds // 2)  # a round and the next one per rollout


def test_speculation_replays_a_round_the_watch_stopped_wrongly(monkeypatch):
    """If the watch stops episodes the rule then needs, the round is played again: same features."""
    cfg = AdaptiveConfig(first=4, batch=4, rho=16, c=1.0)
    plain, fast = Evaluator(CARTPOLE, cfg, speculate=False), Evaluator(CARTPOLE, cfg)
    watch = speculative_evaluation._round_watch

    def stop_everything(store, rows, done, k, ahead, stops):
        inner = watch(store, rows, done, k, ahead, stops)
        every_ahead = (np.arange(len(rows))[:, None] * (k + ahead) + np.arange(k, k + ahead)).ravel()
        return lambda tree, episode, returns: (inner(tree, episode, returns), every_ahead)[1]

    monkeypatch.setattr(speculative_evaluation, "_round_watch", stop_everything)
    assert np.array_equal(plain.features(MIXED[CARTPOLE]), fast.features(MIXED[CARTPOLE]))
    assert np.array_equal(plain.episodes_of(MIXED[CARTPOLE]), fast.episodes_of(MIXED[CARTPOLE]))
    assert fast.env_steps - fast.discarded_steps == plain.env_steps
    assert fast.rollout_calls == plain.rollout_calls  # nothing speculative was usable


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_speculation_across_rollout_chunks_gives_the_same_features(monkeypatch, env_id):
    import pastel_lite.vector_rows as vector_rows

    cfg = AdaptiveConfig(first=4, batch=4, rho=16, c=1.0)
    plain = Evaluator(env_id, cfg, speculate=False)
    F = plain.features(MIXED[env_id])
    monkeypatch.setattr(vector_rows, "MAX_ROWS", 7)  # a tree's episodes straddle chunks
    fast = Evaluator(env_id, cfg)
    assert np.array_equal(fast.features(MIXED[env_id]), F)
    assert fast.env_steps - fast.discarded_steps == plain.env_steps


def test_a_watch_stopping_a_current_round_episode_raises_even_under_python_O(monkeypatch):
    monkeypatch.setattr(speculative_evaluation, "_round_watch", lambda *args: lambda tree, ep, ret: [0])
    evaluator = Evaluator("CartPole-v1", speculate=True)
    with pytest.raises(RuntimeError, match="current round"):
        evaluator.features([Leaf(0), Split(3, 0.0, Leaf(0), Leaf(1))])


def test_feature_count_comes_from_the_env():
    from pastel_lite.envs import ENV_IDS, env_info
    from pastel_lite.evolve import evolve
    from pastel_lite.features import FEATURE_NAMES

    for env_id in ENV_IDS:
        d = env_info(env_id).n_features
        F = Evaluator(env_id, adaptive=None, n_episodes=2).features([Leaf(0)])
        assert d == len(FEATURE_NAMES[env_id]) == F.shape[1]
        with pytest.raises(ValueError, match=f"theta must have length {d}"):
            evolve(np.ones(d + 1), [Leaf(0)], env_id, np.random.default_rng(0))


def _spread(env_id: str, count: int) -> list:
    """`count` shipped population trees spread over the population (short, long, deep, shallow)."""
    trees = load_population(env_id).trees
    return [trees[i] for i in np.linspace(0, len(trees) - 1, count).astype(int)]


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_speculative_evaluator_equals_the_plain_rule_on_shipped_trees(env_id):
    """The fast path (`speculate=True`, the default) must equal the plain Eq. 9-10 rounds."""
    trees = _spread(env_id, 36)
    plain, fast = Evaluator(env_id, speculate=False), Evaluator(env_id)
    F_plain, F_fast = plain.features(trees), fast.features(trees)
    assert np.array_equal(F_plain, F_fast)
    assert np.array_equal(plain.episodes_of(trees), fast.episodes_of(trees))
    assert len(set(plain.episodes_of(trees).tolist())) > 1  # the rule stopped trees at different rounds
    speculation_only = {"env_steps", "discarded_steps", "rollout_calls"}
    same = {k: v for k, v in plain.stats().items() if k not in speculation_only}
    assert same == {k: v for k, v in fast.stats().items() if k not in speculation_only}
    assert fast.env_steps - fast.discarded_steps == plain.env_steps and plain.discarded_steps == 0
    assert fast.rollout_calls < plain.rollout_calls


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_speculative_rollouts_return_the_plain_rounds_arrays(env_id):
    """Called directly, both round functions fill the same `(trees, rho)` arrays where episodes count."""
    from pastel_lite.features import return_score
    from pastel_lite.rollout import rollout_trees_watched

    cfg = AdaptiveConfig()
    trees = list(_spread(env_id, 12))

    def rollout(ts, n_episodes, first_episode, watch):
        return rollout_trees_watched(ts, env_id, n_episodes, seed=5, first_episode=first_episode, watch=watch)

    def stops(returns, n):
        return should_stop(return_score(returns.mean(axis=1), env_id), n, cfg)

    n_plain, plain = adaptive_rollouts(trees, cfg, rollout, stops)
    n_fast, fast, discarded = speculative_rollouts(trees, cfg, rollout, stops)
    assert np.array_equal(n_plain, n_fast) and discarded >= 0
    for i, n in enumerate(n_plain):
        for name in ("returns", "lengths", "lane_changes", "lane_distance"):
            a, b = getattr(plain, name), getattr(fast, name)
            assert (a is None) == (b is None)
            if a is not None:
                assert np.array_equal(a[i, :n], b[i, :n])
