"""The directional locomotion task OGBench trains its experts on, and exact save/restore of it.

`online-ant-v0` (OGBench's ant: restricted joint ranges, 10 Hz control, episodes end when the
torso leaves z in [0.2, 1.0] or after 1000 steps) wrapped by `GymXYWrapper(resample_interval=100)`:
reward = displacement along a random unit direction that is re-drawn every 100 steps and appended
to the observation. The wrapper draws directions from numpy's global RNG, so that RNG is part of
the task's state.
"""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from coghp_core.errors import ConfigError

ROBOTS = {"ant": ("online-ant-v0", 100)}  # robot -> (OGBench env id, direction resample interval)


def make_xy_env(robot: str) -> gymnasium.Env:
    import ogbench.online_locomotion  # noqa: F401  (registers online-*-v0)
    from ogbench.online_locomotion.wrappers import GymXYWrapper

    if robot not in ROBOTS:
        raise ConfigError(f"unknown robot {robot!r}; available: {', '.join(ROBOTS)}")
    env_id, interval = ROBOTS[robot]
    return GymXYWrapper(gymnasium.make(env_id), resample_interval=interval)


def _time_limit(env: gymnasium.Env) -> gymnasium.wrappers.TimeLimit:
    e = env
    while not isinstance(e, gymnasium.wrappers.TimeLimit):
        e = e.env
    return e


def get_env_state(env: gymnasium.Env) -> dict[str, Any]:
    """Everything the next steps depend on: MuJoCo's full integration state (incl. the solver's
    warm start), the wrapper's direction and counter, the time limit's counter and both RNGs."""
    import mujoco

    u = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    sim = np.empty(mujoco.mj_stateSize(u.model, spec))
    mujoco.mj_getState(u.model, u.data, sim, spec)
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    # plain Python values and lists only, so checkpoints load with torch.load(weights_only=True)
    return {"sim": sim.tolist(), "z": np.asarray(env.z).tolist(), "num_steps": int(env.num_steps),
            "elapsed": int(_time_limit(env)._elapsed_steps),
            "np_global": [name, keys.tolist(), int(pos), int(has_gauss), float(gauss)],
            "np_env": u.np_random.bit_generator.state}


def set_env_state(env: gymnasium.Env, state: dict[str, Any]) -> None:
    import mujoco

    u = env.unwrapped
    sim = np.asarray(state["sim"], dtype=np.float64)
    mujoco.mj_setState(u.model, u.data, sim, mujoco.mjtState.mjSTATE_INTEGRATION)
    env.z, env.num_steps = np.array(state["z"]), int(state["num_steps"])
    _time_limit(env)._elapsed_steps = state["elapsed"]
    name, keys, pos, has_gauss, gauss = state["np_global"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, gauss))
    u.np_random.bit_generator.state = state["np_env"]
