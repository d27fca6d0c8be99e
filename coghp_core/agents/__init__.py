"""Agents: one per file, each with its default config and loss functions side by side.

Every agent class takes (obs_dim, action_dim, config, device, seed) and offers `update(batch)`,
`act(obs, goals, temperature)`, `state_dict()` / `load_state_dict()`; its config class offers
`from_dict`, `to_dict` and `validate`.
"""
from __future__ import annotations

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.agents.coghp_separate import CoGHPSeparateAgent, CoGHPSeparateConfig
from coghp_core.agents.crl import CRLAgent, CRLConfig
from coghp_core.agents.gcbc import GCBCAgent, GCBCConfig
from coghp_core.agents.gciql import GCIQLAgent, GCIQLConfig
from coghp_core.agents.gcivl import GCIVLAgent, GCIVLConfig
from coghp_core.agents.hiql import HIQLAgent, HIQLConfig
from coghp_core.agents.qrl import QRLAgent, QRLConfig
from coghp_core.errors import ConfigError

AGENTS = {"coghp": (CoGHPAgent, CoGHPConfig),
          "coghp-separate": (CoGHPSeparateAgent, CoGHPSeparateConfig),  # ablation: separate low-level actor
          # Baselines (OGBench's algorithms): coghp_core/agents/<name>.py
          "gcbc": (GCBCAgent, GCBCConfig), "gcivl": (GCIVLAgent, GCIVLConfig), "gciql": (GCIQLAgent, GCIQLConfig),
          "qrl": (QRLAgent, QRLConfig), "crl": (CRLAgent, CRLConfig), "hiql": (HIQLAgent, HIQLConfig)}


def get_agent(name: str) -> tuple[type, type]:
    if name not in AGENTS:
        raise ConfigError(f"unknown agent {name!r}; available: {', '.join(AGENTS)}")
    return AGENTS[name]
