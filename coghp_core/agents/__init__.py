"""Agents: one per file, each with its default config and loss functions side by side.

Every agent class takes (obs_dim, action_dim, config, device, seed) and offers `update(batch)`,
`act(obs, goals, temperature)`, `state_dict()` / `load_state_dict()`; its config class offers
`from_dict`, `to_dict` and `validate`. `AGENTS` registers each with its sampler and traits.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.agents.coghp_oracle import CoGHPOracleAgent, CoGHPOracleConfig
from coghp_core.agents.coghp_quasimetric import CoGHPQDAgent, CoGHPQDConfig
from coghp_core.agents.coghp_separate import CoGHPSeparateAgent, CoGHPSeparateConfig
from coghp_core.agents.crl import CRLAgent, CRLConfig
from coghp_core.agents.gcbc import GCBCAgent, GCBCConfig
from coghp_core.agents.gciql import GCIQLAgent, GCIQLConfig
from coghp_core.agents.gcivl import GCIVLAgent, GCIVLConfig
from coghp_core.agents.hiql import HIQLAgent, HIQLConfig
from coghp_core.agents.qrl import QRLAgent, QRLConfig
from coghp_core.data.baseline_sampling import hierarchical_sampler
from coghp_core.data.sampling import goal_sampler
from coghp_core.errors import ConfigError


@dataclass(frozen=True)
class AgentEntry:
    """What the rest of the code needs to know about an agent, instead of testing its name."""

    agent: type
    config: type
    sampler: Callable[[Any, dict[str, np.ndarray]], Any]  # (config, dataset) -> training batch sampler
    hierarchical: bool  # generates subgoals: `act(..., subgoal_noise=...)` perturbs them
    presets: str  # "coghp": the paper's tables and the authors' commands; "ogbench": OGBench's baseline commands
    # Export and runtime keep only the acting networks (phi, policy, decoder): agents that act as CoGHP does,
    # whatever trains their critic (the rest goes to the warm-start snapshot).
    lean_export: bool = False


AGENTS: dict[str, AgentEntry] = {
    "coghp": AgentEntry(CoGHPAgent, CoGHPConfig, goal_sampler, True, "coghp", lean_export=True),
    "coghp-separate": AgentEntry(CoGHPSeparateAgent, CoGHPSeparateConfig, goal_sampler, True, "coghp"),  # ablation
    # Diagnostic: subgoal weights from the maze's BFS oracle (the branch-stall issue); acts as "coghp" does.
    "coghp-oracle": AgentEntry(CoGHPOracleAgent, CoGHPOracleConfig, goal_sampler, True, "coghp", lean_export=True),
    # Beyond the paper: subgoal weights from a learned quasimetric distance (QRL's IQE), CoGHP's value kept.
    "coghp-qd": AgentEntry(CoGHPQDAgent, CoGHPQDConfig, goal_sampler, True, "coghp", lean_export=True),
    # Baselines (OGBench's algorithms): coghp_core/agents/<name>.py
    "gcbc": AgentEntry(GCBCAgent, GCBCConfig, goal_sampler, False, "ogbench"),
    "gcivl": AgentEntry(GCIVLAgent, GCIVLConfig, goal_sampler, False, "ogbench"),
    "gciql": AgentEntry(GCIQLAgent, GCIQLConfig, goal_sampler, False, "ogbench"),
    "qrl": AgentEntry(QRLAgent, QRLConfig, goal_sampler, False, "ogbench"),
    "crl": AgentEntry(CRLAgent, CRLConfig, goal_sampler, False, "ogbench"),
    "hiql": AgentEntry(HIQLAgent, HIQLConfig, hierarchical_sampler, True, "ogbench"),  # + low-level goals
}


def agent_entry(name: str) -> AgentEntry:
    if name not in AGENTS:
        raise ConfigError(f"unknown agent {name!r}; available: {', '.join(AGENTS)}")
    return AGENTS[name]


def get_agent(name: str) -> tuple[type, type]:
    """(agent class, config class) of a registered agent."""
    entry = agent_entry(name)
    return entry.agent, entry.config


def hierarchical_names() -> str:
    """The agents that generate subgoals, for messages: "coghp, coghp-separate, ..."."""
    return ", ".join(n for n, e in AGENTS.items() if e.hierarchical)


def entry_for_config(cfg: Any) -> AgentEntry:
    """The registry entry whose config class `cfg` is an instance of (exactly)."""
    return next(e for e in AGENTS.values() if type(cfg) is e.config)
