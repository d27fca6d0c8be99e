"""Named hyperparameter presets per environment: the paper's table and the authors' published commands.

`resolve(agent, env_name, preset)` returns config overrides. Presets:
- "paper":   CoGHP hyperparameter table (navigation medium/large/giant, manipulation), trained with
             the paper's alternating update (value step, then policy step with V_psi frozen).
- "authors": exactly the authors' released code and the commands of their README ("Reproducing the
             main results"): per-env values, joint update (one Adam on the summed loss), subgoal loss
             lambda_h = 1/k divided by H, transposed causal mixer, no LayerNorm in the mixer block,
             tanh GELU, LayerNorm eps 1e-6, discount 0.99 everywhere. Only the envs of that README.
             "reference-code" is an alias of it.
- "ablation-*" (CoGHP only): the paper's appendix ablations on top of "paper" (see ABLATIONS).

Baselines (gcbc, gcivl, gciql, qrl, crl, hiql) take OGBench's published per-environment
hyperparameters under every non-ablation preset (facts from OGBench's `impls/hyperparameters.sh`;
its defaults, e.g. batch size 1024, are the config classes' defaults).
"""
from __future__ import annotations

from typing import Any

from coghp_core.agents import AGENTS, agent_entry
from coghp_core.env_names import MANIPULATION, NAVIGATION, parse_env, parse_env_name
from coghp_core.errors import ConfigError

_COGHP_NAV = {
    "medium": dict(feature_dim=32, num_subgoals=1, subgoal_steps=25, subgoal_weight=0.04),
    "large": dict(feature_dim=32, num_subgoals=2, subgoal_steps=50, subgoal_weight=0.02),
    "giant": dict(feature_dim=128, num_subgoals=2, subgoal_steps=50, subgoal_weight=0.02, discount=0.995),
}
_COGHP_MANIP = dict(feature_dim=256, num_subgoals=1, subgoal_steps=10, subgoal_weight=0.1, goal_encoding="separate")

# CoGHP ablations (paper appendix), each on top of "paper". Eval-time subgoal noise is not a
# training preset: see `coghp eval --subgoal-noise` and `coghp bench` (eval_subgoal_noise).
ABLATIONS = {
    "ablation-transformer": dict(backbone="transformer", transformer_layers=2),  # token width = feature_dim
    "ablation-no-causal": dict(causal_mixer="none"),
    "ablation-fixed-causal": dict(causal_mixer="fixed"),
    "ablation-forward": dict(generation_order="forward"),  # identical to "paper" when H = 1
    "ablation-no-teacher-forcing": dict(teacher_forcing=False),
}

PRESETS = ("paper", "authors", "reference-code", *ABLATIONS)

BASELINES = tuple(name for name, entry in AGENTS.items() if entry.presets == "ogbench")
# OGBench's published DDPG+BC coefficients (gciql, qrl, crl) per domain / dataset kind.
_DDPG_ALPHA = {
    "pointmaze": dict(gciql=0.003, qrl=0.0003, crl=0.03),
    "antmaze": dict(gciql=0.3, qrl=0.003, crl=0.1),
    "humanoidmaze": dict(gciql=0.1, qrl=0.001, crl=0.1),
    "play": dict(gciql=1.0, qrl=0.3, crl=3.0),  # cube / scene / puzzle play data
    "noisy": dict(gciql=0.03, qrl=0.03, crl=0.1),  # cube / scene / puzzle noisy data
}


# The authors' released code: its defaults (H 1, k 25, feature_dim 32, goal "concat", lr 3e-4,
# discount 0.99) and what every README command changes, keyed by (domain, size).
_AUTHORS_CODE = dict(update_scheme="joint", subgoal_loss_mean=True, causal_mixer="transposed",
                     mixer_layer_norm=False, gelu="tanh", layer_norm_eps=1e-6, discount=0.99)
_AUTHORS_DEFAULT = dict(num_subgoals=1, subgoal_steps=25, feature_dim=32, goal_encoding="concat", lr=3e-4)
_AUTHORS_README = {
    ("pointmaze", "medium"): {},
    ("pointmaze", "large"): dict(num_subgoals=1, subgoal_steps=50),
    ("pointmaze", "giant"): dict(num_subgoals=3, subgoal_steps=50, feature_dim=32, lr=1e-5),
    ("antmaze", "medium"): {},
    ("antmaze", "large"): dict(num_subgoals=1, subgoal_steps=50, feature_dim=128),
    ("antmaze", "giant"): dict(num_subgoals=2, subgoal_steps=50, feature_dim=128),
    ("cube", "single"): dict(subgoal_steps=10, num_subgoals=1, goal_encoding="separate", feature_dim=32),
    ("cube", "double"): dict(subgoal_steps=10, num_subgoals=1, goal_encoding="separate", feature_dim=128, lr=3e-5),
    ("cube", "triple"): dict(subgoal_steps=10, num_subgoals=1, goal_encoding="separate", feature_dim=256, lr=3e-5),
    ("scene", "play"): dict(subgoal_steps=10, num_subgoals=1, goal_encoding="separate", feature_dim=256),
}


def _coghp_authors(env_name: str) -> dict[str, Any]:
    name = parse_env_name(env_name)
    key = (name.domain, name.size or name.kind)  # ("scene", "play") for scene-play-v0: scenes have no size
    if key not in _AUTHORS_README:
        known = ", ".join(f"{d}-{s}" for d, s in _AUTHORS_README)
        raise ConfigError(f"the authors' README has no command for {env_name} (it has {known}); "
                          "use --preset paper, or --preset none with --set key=value")
    out = dict(_AUTHORS_DEFAULT, **_AUTHORS_README[key], **_AUTHORS_CODE)
    out["subgoal_weight"] = 1.0 / out["subgoal_steps"]  # hard-coded 1/k in their subgoal loss
    return out


def _coghp(env_name: str, preset: str) -> dict[str, Any]:
    if preset in ("authors", "reference-code"):
        return _coghp_authors(env_name)
    domain, size = parse_env(env_name)
    if domain in NAVIGATION:
        if size not in _COGHP_NAV:
            raise ConfigError(f"no CoGHP preset for maze size {size!r} in {env_name}; use medium, large or giant")
        out = dict(_COGHP_NAV[size], goal_encoding="concat")
    elif domain in MANIPULATION:
        out = dict(_COGHP_MANIP)
    else:
        raise ConfigError(f"no CoGHP preset for environment {env_name!r}; pass --preset none and --set key=value")
    return dict(out, update_scheme="alternating")


def _baseline(agent: str, env_name: str) -> dict[str, Any]:
    """OGBench's published command line for `agent` on `env_name`, as config overrides."""
    domain, size = parse_env(env_name)
    kind = parse_env_name(env_name).kind  # navigate | stitch | explore | play | noisy
    if kind in ("stitch", "explore"):
        raise ConfigError(f"{env_name}: OGBench's {kind} commands draw half the actor goals at random "
                          "(actor_p_randomgoal 0.5), which these samplers do not implement; use --preset none")
    if domain in NAVIGATION:
        alphas = _DDPG_ALPHA[domain]
    elif domain in MANIPULATION and kind in ("play", "noisy"):
        alphas = _DDPG_ALPHA[kind]
    else:
        raise ConfigError(f"no {agent} preset for environment {env_name!r}; pass --preset none and --set key=value")
    out: dict[str, Any] = {}
    if agent in alphas:
        out["alpha"] = alphas[agent]
    elif agent == "gcivl":
        out["alpha"] = 10.0
    elif agent == "hiql":
        out.update(high_alpha=3.0, low_alpha=3.0)
        out["subgoal_steps"] = 100 if domain == "humanoidmaze" else 10 if domain in MANIPULATION else 25
    if agent != "gcbc" and (size == "giant" or domain == "humanoidmaze"):
        out["discount"] = 0.995
    return out


def resolve(agent: str, env_name: str, preset: str) -> dict[str, Any]:
    if preset == "none":
        return {}
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)} or none")
    family = agent_entry(agent).presets
    if family == "coghp":  # coghp-separate too: the separate-actor ablation (its own agent)
        if preset in ABLATIONS:
            return dict(_coghp(env_name, "paper"), **ABLATIONS[preset])
        return _coghp(env_name, preset)
    if family == "ogbench":
        if preset in ABLATIONS:
            raise ConfigError(f"{preset} is a CoGHP ablation; baselines take paper, authors, reference-code or none")
        return _baseline(agent, env_name)
    raise ConfigError(f"no presets for agent {agent!r}")
