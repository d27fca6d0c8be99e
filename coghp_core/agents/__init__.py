"""Agents: one per file, each with its default config and loss functions side by side.

Every agent class takes (obs_dim, action_dim, config, device, seed) and offers `update(batch)`,
`act(obs, goals, temperature)`, `state_dict()` / `load_state_dict()`; its config class offers
`from_dict`, `to_dict` and `validate`.
"""
from __future__ import annotations

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.errors import ConfigError

AGENTS = {"coghp": (CoGHPAgent, CoGHPConfig)}


def get_agent(name: str) -> tuple[type, type]:
    if name not in AGENTS:
        raise ConfigError(f"unknown agent {name!r}; available: {', '.join(AGENTS)}")
    return AGENTS[name]
