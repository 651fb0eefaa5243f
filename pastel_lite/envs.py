"""The two environments' names, observation and action names, and depth caps, in one place."""

from __future__ import annotations

from dataclasses import dataclass

CARTPOLE = "CartPole-v1"
POTHOLE = "PotholeWorld-v0"


@dataclass(frozen=True)
class EnvInfo:
    """What the rest of the library needs to know about an environment id."""

    env_id: str
    obs_names: tuple[str, ...]
    """Names of the observation variables, in index order."""
    action_names: tuple[str, ...]
    """Names of the discrete actions, in index order."""
    max_depth: int
    """Default depth cap for tree policies in this env."""
    feature_names: tuple[str, ...]
    """Names of the tree features `f = m(tree, env)` (`features`), in index order."""
    obs_groups: tuple[tuple[int, ...], ...] = ()
    """Groups of observation variables that a feature tells apart (CartPole's `cart_focus`: the
    cart's variables against the pole's); `mutate_rebuild_group` refits a subtree on one group."""

    @property
    def obs_dim(self) -> int:
        """Number of observation variables."""
        return len(self.obs_names)

    @property
    def n_actions(self) -> int:
        """Number of discrete actions."""
        return len(self.action_names)

    @property
    def n_features(self) -> int:
        """Number of tree features, `d`: the length of a preference vector `theta`."""
        return len(self.feature_names)


ENVS: dict[str, EnvInfo] = {
    CARTPOLE: EnvInfo(
        CARTPOLE,
        ("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"),
        ("left", "right"),
        max_depth=6,
        feature_names=("return", "simplicity", "cart_focus", "coverage"),
        obs_groups=((0, 1), (2, 3)),
    ),
    POTHOLE: EnvInfo(
        POTHOLE,
        ("x",),
        ("lane 0", "lane 1", "lane 2"),
        max_depth=6,
        feature_names=("return", "simplicity", "steadiness", "slow_lane_share"),
    ),
}
ENV_IDS: tuple[str, ...] = tuple(ENVS)
OBS_NAMES: dict[str, tuple[str, ...]] = {k: v.obs_names for k, v in ENVS.items()}
ACTION_NAMES: dict[str, tuple[str, ...]] = {k: v.action_names for k, v in ENVS.items()}
MAX_DEPTH: dict[str, int] = {k: v.max_depth for k, v in ENVS.items()}
LEGACY_OBS_NAMES: dict[str, tuple[tuple[str, ...], ...]] = {
    CARTPOLE: (("x", "x_dot", "theta", "theta_dot"),),
}
"""Observation names older documents and logs carry, per env id; they read as today's `OBS_NAMES`.

CartPole-v1's variables were named `x, x_dot, theta, theta_dot` until they took Gymnasium's
documented names, so that `theta` means only a preference vector."""


def reads_as_obs_names(env_id: str, names: object) -> bool:
    """Whether `names` (a saved list) are `env_id`'s observation names, today's or a legacy set."""
    known = (env_info(env_id).obs_names, *LEGACY_OBS_NAMES.get(env_id, ()))
    return isinstance(names, list) and any(names == list(k) for k in known)


def env_info(env_id: str) -> EnvInfo:
    """Return the `EnvInfo` of `env_id`, or raise a `ValueError` naming the known ids."""
    try:
        return ENVS[env_id]
    except (KeyError, TypeError):
        raise ValueError(f"unknown env id {env_id!r}; pastel_lite knows {', '.join(ENV_IDS)}") from None
