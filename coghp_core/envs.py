"""Making OGBench environments and resetting them reproducibly (shared by eval, export, plots, sim)."""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from coghp_core.errors import ConfigError


def pin_action_space(u) -> gymnasium.spaces.Box:
    """Make the action space that a reset samples its random actions from seedable.

    Manipspace envs build a new, unseeded Box on every `action_space` access, so their goal
    observation (taken after random "stabilising" actions) could not be reproduced; such an
    instance gets a subclass whose `action_space` is one fixed Box. Maze envs keep theirs.
    """
    space = u.action_space
    if isinstance(getattr(type(u), "action_space", None), property):
        u.__class__ = type(type(u).__name__, (type(u),), {"action_space": property(lambda self: space)})
    return space


def make_env(env_name: str, **kwargs: Any) -> gymnasium.Env:
    """The evaluation environment for a dataset name (e.g. pointmaze-medium-navigate-v0) or env id
    (e.g. pointmaze-medium-v0), without any dataset; `kwargs` go to the environment."""
    import ogbench  # registers the envs; heavy (MuJoCo), so only when an env is made

    try:
        if env_name in gymnasium.registry:
            env = gymnasium.make(env_name, **kwargs)
        else:
            env = ogbench.make_env_and_datasets(env_name, env_only=True, **kwargs)
    except gymnasium.error.Error as exc:
        raise ConfigError(f"unknown environment {env_name!r}: {exc}") from None
    pin_action_space(env.unwrapped)
    return env


def episode_seed(seed: int, task_id: int, episode: int) -> int:
    """The reset seed of episode `episode` (from 0) of evaluation task `task_id`: `coghp eval`, `coghp demo`
    and sim_node all use it, so an episode replays the same wherever it runs."""
    return seed + 1000 * task_id + episode


def reset_env(env: gymnasium.Env, seed: int, options: dict[str, Any]) -> tuple[np.ndarray, dict]:
    """A reset that replays exactly: OGBench draws maze start/goal noise from numpy's global RNG and
    manipulation goals from the action space, so both are seeded along with the env."""
    np.random.seed(seed)
    env.unwrapped.action_space.seed(seed)
    return env.reset(seed=seed, options=options)
