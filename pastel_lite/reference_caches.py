"""The references folder: the VIPER baseline's tree per (env, seed) and the bounds per (env, theta), cached.

Stages 1 and 2 of a sweep (`experiments.run_all`): `ensure_viper` and `ensure_references` compute
what the folder's JSON caches (`json_cache`) lack, in parallel, saving after each entry, and drop
entries that do not parse (a tree that is not valid for its env, non-finite bounds) with a warning.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from pastel_lite.baselines import viper_baseline
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.experiment_grid import true_preferences
from pastel_lite.json_cache import load_cache, save_json
from pastel_lite.metric import reference_bounds
from pastel_lite.parallel import delayed_call
from pastel_lite.tree_formats import from_json, to_json
from pastel_lite.trees import Tree


def _viper_entry(env_id: str, seed: int, settings: dict) -> tuple[str, int, str]:
    return env_id, seed, to_json(viper_baseline(env_id, seed=seed, **settings), env_id)


def _reference_entry(env_id: str, i: int, config: ExperimentConfig, known: list[Tree]) -> tuple[int, dict]:
    return i, reference_bounds(env_id, true_preferences()[i], config, known)


def _valid_viper(entry: Any, env_id: str) -> bool:
    try:
        from_json(entry, env_id)
    except ValueError:
        return False
    return True


def _valid_bounds(entry: Any) -> bool:
    if not isinstance(entry, dict):
        return False
    values = [entry.get(k) for k in ("v_min", "v_max")]
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)


def _drop_invalid(entries: dict, valid: Callable[[str, Any], bool], path: Path) -> dict:
    """Return `entries` without the ones `valid(key, entry)` rejects, warning that they are recomputed."""
    bad = [k for k, v in entries.items() if not valid(k, v)]
    if bad:
        warnings.warn(f"{path}: entries {bad[:10]} are not valid; they will be recomputed", stacklevel=3)
    return {k: v for k, v in entries.items() if k not in bad}


def ensure_viper(
    envs: Iterable[str],
    config: ExperimentConfig,
    references: Path,
    parallel: Callable[[Iterable], Iterable],
    progress: bool = True,
) -> dict[str, str]:
    """Return `{"env/seed": tree JSON}` of the VIPER baseline, computing and caching missing ones."""
    from tqdm.auto import tqdm

    path, settings = references / "viper.json", config.viper.settings()
    viper = _drop_invalid(load_cache(path, settings), lambda k, v: _valid_viper(v, k.split("/")[0]), path)
    missing = [(e, s) for e in envs for s in config.seeds if f"{e}/{s}" not in viper]
    calls = (delayed_call(_viper_entry, e, s, settings) for e, s in missing)
    bar = dict(total=len(missing), desc="VIPER trees", disable=not missing or not progress)
    for e, s, tree in tqdm(parallel(calls), **bar):
        viper[f"{e}/{s}"] = tree
        save_json(path, settings, viper)
    return viper


def ensure_references(
    env_id: str,
    thetas: Iterable[int],
    config: ExperimentConfig,
    references: Path,
    viper: dict[str, str],
    parallel: Callable[[Iterable], Iterable],
    progress: bool = True,
) -> dict[str, dict]:
    """Return `{theta_index: bounds}` for `env_id`, computing and caching the missing thetas."""
    from tqdm.auto import tqdm

    path = references / f"{env_id}.json"
    valid = lambda k, v: k.isdigit() and _valid_bounds(v)  # noqa: E731
    entries = _drop_invalid(load_cache(path, config.settings()), valid, path)
    known = [from_json(viper[f"{env_id}/{s}"]) for s in config.seeds]
    missing = sorted(set(thetas) - {int(k) for k in entries})
    calls = (delayed_call(_reference_entry, env_id, i, config, known) for i in missing)
    bar = dict(total=len(missing), desc=f"references {env_id}", disable=not missing or not progress)
    for i, entry in tqdm(parallel(calls), **bar):
        entries[str(i)] = entry
        save_json(path, config.settings(), entries)
    return entries
