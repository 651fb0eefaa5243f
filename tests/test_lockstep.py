"""Runs in lockstep: merged rollouts give each request its own call's result, and runs their own rows."""

import gc
import os
import threading

import numpy as np
import pytest

from pastel_lite import _worker_cache
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.lockstep import Lockstep
from pastel_lite.population import load_population
from pastel_lite.rollout import RolloutRequest, rollout_many, rollout_trees_watched
from pastel_lite.runs import Job, lockstep_groups, run_group, run_job, run_jobs


def _stop_after_short(limit, width, ahead, seen):
    """A watch that records what it sees and stops a tree's later episodes once one returns < `limit`."""

    def watch(tree, episode, returns):
        seen.extend(zip(tree.tolist(), episode.tolist(), returns.tolist()))
        short = tree[returns < limit]
        if not len(short):
            return None
        return (np.unique(short)[:, None] * width + np.arange(width - ahead, width)).ravel()

    return watch


def _requests(watched):
    """Requests of both envs: different trees, episode counts, first episodes, seeds and watches."""
    cart, road = list(load_population(CARTPOLE).trees), list(load_population(POTHOLE).trees)
    specs = [
        (cart[:7], CARTPOLE, 6, 0, 0, 60.0),
        (road[:5], POTHOLE, 4, 3, 2, -20.0),
        (cart[5:16], CARTPOLE, 3, 0, 6, 100.0),
        (cart[20:23], CARTPOLE, 5, 9, 1, None),
        (road[10:18], POTHOLE, 2, 0, 0, None),
    ]
    requests = []
    for trees, env_id, n, seed, first, limit in specs:
        watch = None
        if limit is not None:
            watched.append([])
            watch = _stop_after_short(limit, n, 1, watched[-1])
        requests.append(RolloutRequest(trees, env_id, n, seed, first, watch))
    return requests


def test_merged_rollouts_equal_each_request_played_alone():
    alone_seen, merged_seen = [], []
    alone = [rollout_trees_watched(*vars(r).values()) for r in _requests(alone_seen)]
    merged = rollout_many(_requests(merged_seen))
    assert len(merged) == len(alone)
    for (a, a_stop), (b, b_stop) in zip(alone, merged):
        assert np.array_equal(a_stop, b_stop)
        for name in ("returns", "lengths", "lane_changes", "lane_distance"):
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None and y is None) or x.tobytes() == y.tobytes(), name
    for a, b in zip(alone_seen, merged_seen):  # each watch saw its own episodes, and only those
        assert sorted(a) == sorted(b) and a
    assert any(stop.any() for _, stop in merged)  # the watches did stop episodes


def test_a_merged_rollout_explains_a_bad_tree_by_its_request():
    from pastel_lite.trees import Leaf

    good = RolloutRequest([Leaf(0)], CARTPOLE, 2)
    with pytest.raises(ValueError, match="tree 1 is not a valid CartPole-v1 policy"):
        rollout_many([good, RolloutRequest([Leaf(1), Leaf(7)], CARTPOLE, 2)])


def test_a_lockstep_plays_once_every_running_slot_waits():
    cart = list(load_population(CARTPOLE).trees)
    lockstep, out = Lockstep(3), {}

    def work(slot):
        request = RolloutRequest(cart[slot * 4 : slot * 4 + 4], CARTPOLE, 2 + slot)
        if slot == 2:
            lockstep.run(slot, lambda: None)  # a run that ends without a rollout
            return
        out[slot] = lockstep.run(slot, lambda: lockstep.rollout(slot, request))

    threads = [threading.Thread(target=work, args=(s,)) for s in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not any(t.is_alive() for t in threads)
    assert lockstep.merged == 1  # slots 0 and 1 played together
    for slot in (0, 1):
        alone, _ = rollout_trees_watched(cart[slot * 4 : slot * 4 + 4], CARTPOLE, 2 + slot)
        assert np.array_equal(out[slot][0].lengths, alone.lengths)
    assert lockstep.charged[2] == 0 and sum(lockstep.played) == pytest.approx(sum(lockstep.charged))
    with pytest.raises(ValueError, match="at least one run"):
        Lockstep(0)


def _but_seconds(rows: list[dict]) -> list[dict]:
    """The rows without their `seconds` (the one column a lockstep or a worker may change)."""
    return [{k: v for k, v in row.items() if k != "seconds"} for row in rows]


def test_runs_in_lockstep_give_the_rows_they_give_alone_and_split_the_wall_time():
    config, bounds = ExperimentConfig.quick(), dict(v_min=0.0, v_max=1.0)
    jobs = [Job(CARTPOLE, "PASTEL", "beta10", 0, 0), Job(CARTPOLE, "RDPS", "beta10", 17, 0)]
    jobs += [Job(CARTPOLE, "PASTEL-EQ7", "beta10", 34, 0)]
    _worker_cache._CACHE.clear()
    alone = [run_job(job, config, bounds) for job in jobs]
    _worker_cache._CACHE.clear()
    together = run_jobs(jobs, config, [bounds] * 3, [None] * 3)
    assert _but_seconds(alone) == _but_seconds(together)
    assert all(row["seconds"] >= 0 for row in together) and sum(r["seconds"] for r in together) > 0
    assert any(key[-1] == 2 for key in _worker_cache._CACHE if key[0] == "run")  # slot 2's own evaluator


def test_a_failing_run_in_a_lockstep_raises_without_holding_the_others():
    config, bounds = ExperimentConfig.quick(), dict(v_min=0.0, v_max=1.0)
    jobs = [Job(CARTPOLE, "PASTEL", "beta10", 0, 0), Job(CARTPOLE, "PASTEL", "beta10", 99, 0)]
    result = {}

    def call():
        try:
            run_jobs(jobs, config, [bounds] * 2, [None] * 2)
        except IndexError as error:  # theta 99 does not exist
            result["error"] = error

    thread = threading.Thread(target=call)
    thread.start()
    thread.join(timeout=120)
    assert not thread.is_alive() and "error" in result


def test_lockstep_groups_hold_consecutive_cartpole_jobs():
    jobs = [Job(CARTPOLE, "PASTEL", "beta10", i, 0) for i in range(5)]
    jobs += [Job(POTHOLE, "PASTEL", "beta10", i, 0) for i in range(2)]
    jobs += [Job(CARTPOLE, "RDPS", "beta10", 0, 0)]
    groups = lockstep_groups(jobs, 2)
    assert [len(g) for g in groups] == [2, 2, 1, 1, 1, 1]
    assert [j for g in groups for j in g] == jobs
    assert [len(g) for g in lockstep_groups(jobs, 1)] == [1] * len(jobs)
    with pytest.raises(ValueError, match="at least 1 run"):
        lockstep_groups(jobs, 0)


def _group_in_worker(owner_pid: int, jobs: list[Job]) -> tuple[list[dict], int, int]:
    """Run `run_group` where a sweep's worker would; return its rows, this pid and its frozen objects."""
    config, bounds = ExperimentConfig.quick(), dict(v_min=0.0, v_max=1.0)
    rows = run_group(owner_pid, jobs, config, [bounds] * len(jobs), [None] * len(jobs))
    return rows, os.getpid(), gc.get_freeze_count()


def test_a_sweeps_worker_freezes_what_its_jobs_leave_and_the_owner_never_does():
    from joblib import Parallel, delayed

    jobs = [Job(POTHOLE, "PASTEL", "beta10", 3, 0)]
    frozen = gc.get_freeze_count()
    here_rows, here_pid, here_frozen = _group_in_worker(os.getpid(), jobs)  # the owner: nothing frozen
    assert here_pid == os.getpid() and here_frozen == frozen
    [(rows, pid, worker_frozen)] = Parallel(n_jobs=2)([delayed(_group_in_worker)(os.getpid(), jobs)])
    assert pid != os.getpid() and worker_frozen > 0  # the worker froze its caches
    assert _but_seconds(here_rows) == _but_seconds(rows)  # and its rows are the same
