"""The CoGHP presets: the paper's table (alternating update) and the authors' released code (joint)."""
import json
import subprocess
import sys

import pytest

from coghp_core import presets
from coghp_core.errors import ConfigError
from coghp_core.train import TrainSpec, make_config

# The authors' README ("Reproducing the main results"), per env: H, k, feature_dim, goal encoding, lr.
README = {
    "pointmaze-medium-navigate-v0": (1, 25, 32, "concat", 3e-4),
    "pointmaze-large-navigate-v0": (1, 50, 32, "concat", 3e-4),
    "pointmaze-giant-navigate-v0": (3, 50, 32, "concat", 1e-5),
    "antmaze-medium-navigate-v0": (1, 25, 32, "concat", 3e-4),
    "antmaze-large-navigate-v0": (1, 50, 128, "concat", 3e-4),
    "antmaze-giant-navigate-v0": (2, 50, 128, "concat", 3e-4),
    "cube-single-noisy-v0": (1, 10, 32, "separate", 3e-4),
    "cube-double-noisy-v0": (1, 10, 128, "separate", 3e-5),
    "cube-triple-noisy-v0": (1, 10, 256, "separate", 3e-5),
    "scene-play-v0": (1, 10, 256, "separate", 3e-4),
}


@pytest.mark.parametrize("env", sorted(README))
def test_authors_preset_is_the_readme_command_on_the_released_code(env):
    cfg = make_config(TrainSpec(env_name=env, preset="authors"))
    h, k, fd, enc, lr = README[env]
    assert (cfg.num_subgoals, cfg.subgoal_steps, cfg.feature_dim, cfg.goal_encoding, cfg.lr) == (h, k, fd, enc, lr)
    assert cfg.subgoal_weight == pytest.approx(1.0 / k) and cfg.subgoal_loss_mean  # effective 1 / (k H)
    assert cfg.discount == 0.99  # every README command, giant mazes included
    assert (cfg.update_scheme, cfg.causal_mixer, cfg.mixer_layer_norm, cfg.gelu, cfg.layer_norm_eps) == \
        ("joint", "transposed", False, "tanh", 1e-6)
    assert presets.resolve("coghp", env, "reference-code") == presets.resolve("coghp", env, "authors")


def test_authors_preset_refuses_envs_the_readme_does_not_cover():
    with pytest.raises(ConfigError, match="README has no command"):
        presets.resolve("coghp", "humanoidmaze-medium-navigate-v0", "authors")


@pytest.mark.parametrize("env,h,k,fd,lam,gamma", [
    ("pointmaze-medium-navigate-v0", 1, 25, 32, 0.04, 0.99),
    ("pointmaze-large-navigate-v0", 2, 50, 32, 0.02, 0.99),
    ("antmaze-giant-navigate-v0", 2, 50, 128, 0.02, 0.995),
    ("cube-single-noisy-v0", 1, 10, 256, 0.1, 0.99),
])
def test_paper_preset_is_the_table_with_the_alternating_update(env, h, k, fd, lam, gamma):
    cfg = make_config(TrainSpec(env_name=env, preset="paper"))
    got = (cfg.num_subgoals, cfg.subgoal_steps, cfg.feature_dim, cfg.subgoal_weight, cfg.discount)
    assert got == (h, k, fd, lam, gamma)
    assert cfg.update_scheme == "alternating" and not cfg.subgoal_loss_mean
    assert (cfg.causal_mixer, cfg.mixer_layer_norm) == ("learnable", True)


def test_print_config_shows_the_authors_values():
    out = subprocess.run([sys.executable, "-m", "coghp_core.cli", "train", "--print-config", "--preset", "authors",
                          "--env", "pointmaze-giant-navigate-v0"], capture_output=True, text=True, check=True)
    cfg = json.loads(out.stdout)
    got = (cfg["num_subgoals"], cfg["subgoal_steps"], cfg["feature_dim"], cfg["lr"], cfg["discount"])
    assert got == (3, 50, 32, 1e-5, 0.99)
    assert cfg["update_scheme"] == "joint" and cfg["subgoal_loss_mean"] is True
