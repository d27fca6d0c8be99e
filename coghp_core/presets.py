"""Named hyperparameter presets per environment: the paper's table and the authors' published commands.

`resolve(agent, env_name, preset)` returns config overrides. Presets:
- "paper":   CoGHP hyperparameter table (navigation medium/large/giant, manipulation).
- "authors": the authors' published training commands where they differ from the table
             (pointmaze-giant H=3, lr 1e-5; cube-single feature_dim 32; cube-double/triple lr 3e-5).
- "reference-code": "authors" plus the reference code's architecture (transposed causal mixer,
             no LayerNorm in the mixer block), to measure the difference.
"""
from __future__ import annotations

from typing import Any

from coghp_core.errors import ConfigError

NAVIGATION = ("pointmaze", "antmaze", "humanoidmaze")
MANIPULATION = ("cube", "scene", "puzzle")

_COGHP_NAV = {
    "medium": dict(feature_dim=32, num_subgoals=1, subgoal_steps=25, subgoal_weight=0.04),
    "large": dict(feature_dim=32, num_subgoals=2, subgoal_steps=50, subgoal_weight=0.02),
    "giant": dict(feature_dim=128, num_subgoals=2, subgoal_steps=50, subgoal_weight=0.02, discount=0.995),
}
_COGHP_MANIP = dict(feature_dim=256, num_subgoals=1, subgoal_steps=10, subgoal_weight=0.1, goal_encoding="separate")

PRESETS = ("paper", "authors", "reference-code")


def parse_env(env_name: str) -> tuple[str, str | None]:
    """('pointmaze', 'medium') for 'pointmaze-medium-navigate-v0'; ('cube', 'single') for cubes; (domain, None) else."""
    parts = env_name.split("-")
    domain = parts[0].removeprefix("visual")
    size = parts[1] if len(parts) > 2 else None
    return domain, size


def _coghp(env_name: str, preset: str) -> dict[str, Any]:
    domain, size = parse_env(env_name)
    if domain in NAVIGATION:
        if size not in _COGHP_NAV:
            raise ConfigError(f"no CoGHP preset for maze size {size!r} in {env_name}; use medium, large or giant")
        out = dict(_COGHP_NAV[size], goal_encoding="concat")
    elif domain in MANIPULATION:
        out = dict(_COGHP_MANIP)
    else:
        raise ConfigError(f"no CoGHP preset for environment {env_name!r}; pass --preset none and --set key=value")
    if preset in ("authors", "reference-code"):
        if domain == "pointmaze" and size == "giant":
            out.update(num_subgoals=3, subgoal_steps=50, lr=1e-5)
        if domain == "cube" and size == "single":
            out.update(feature_dim=32)
        if domain == "cube" and size in ("double", "triple"):
            out.update(lr=3e-5)
    if preset == "reference-code":
        out.update(causal_mixer="transposed", mixer_layer_norm=False)
    return out


def resolve(agent: str, env_name: str, preset: str) -> dict[str, Any]:
    if preset == "none":
        return {}
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)} or none")
    if agent == "coghp":
        return _coghp(env_name, preset)
    raise ConfigError(f"no presets for agent {agent!r}")
