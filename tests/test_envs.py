"""Environment creation and reproducible resets shared by evaluation, export, plots and the sim."""
import numpy as np
import pytest

from coghp_core.envs import make_env, reset_env
from coghp_core.errors import ConfigError

NAV = "pointmaze-medium-navigate-v0"


def test_make_env_from_dataset_name_and_env_id() -> None:
    for name in (NAV, "pointmaze-medium-v0"):
        env = make_env(name)
        assert env.spec.id == "pointmaze-medium-v0"
        assert env.spec.max_episode_steps == 1000
        ob, info = env.reset(options={"task_id": 1})
        assert ob.shape == (2,) and info["goal"].shape == (2,)
        env.close()


def test_make_env_unknown() -> None:
    with pytest.raises(ConfigError, match="unknown environment"):
        make_env("nothing-here-navigate-v0")


@pytest.mark.parametrize("name", [NAV, "cube-single-play-v0"])
def test_seeded_resets_replay_exactly_and_differ_across_seeds(name) -> None:
    a, b = make_env(name), make_env(name)
    opts = dict(task_id=2, render_goal=False)
    ob_a, info_a = reset_env(a, 7, opts)
    np.random.seed(123)  # unrelated global draws in between must not matter
    np.random.rand(10)
    ob_b, info_b = reset_env(b, 7, opts)
    np.testing.assert_array_equal(ob_a, ob_b)
    np.testing.assert_array_equal(info_a["goal"], info_b["goal"])
    ob_c, info_c = reset_env(b, 8, opts)
    assert not np.array_equal(ob_a, ob_c)
