"""The agent registry is the one place that knows each agent's traits; data/ depends on neither agents nor the CLI."""
from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from coghp_core import presets
from coghp_core.agents import AGENTS, agent_entry, entry_for_config, get_agent
from coghp_core.errors import ConfigError
from coghp_core.train import sampler_for

REPO = Path(__file__).resolve().parents[1]


def _dataset(n: int = 40) -> dict[str, np.ndarray]:
    obs = np.arange(2 * n, dtype=np.float32).reshape(n, 2)
    terminals = np.zeros(n, np.float32)
    terminals[[19, 39]] = 1
    return {"observations": obs, "next_observations": obs + 1, "actions": np.zeros((n, 2), np.float32),
            "terminals": terminals}


@pytest.mark.parametrize("name", list(AGENTS))
def test_each_entry_builds_its_agent_and_its_sampler(name):
    entry = agent_entry(name)
    assert get_agent(name) == (entry.agent, entry.config)
    cfg = entry.config()
    assert entry_for_config(cfg) is entry
    batch = sampler_for(cfg, _dataset()).sample(8, np.random.default_rng(0))
    assert ("low_actor_goals" in batch) == (name == "hiql")  # HIQL's low-level goals, k steps ahead
    if name == "hiql":
        idx = batch["observations"][:, 0].astype(int) // 2
        want = np.minimum(idx + cfg.subgoal_steps, np.where(idx <= 19, 19, 39))
        np.testing.assert_array_equal(batch["low_actor_goals"][:, 0] // 2, want)
    # Hierarchical agents take subgoal noise; the flat ones do not pretend to.
    assert ("subgoal_noise" in inspect.signature(entry.agent.act).parameters) == entry.hierarchical


def test_traits_that_replace_the_name_tests():
    assert [n for n, e in AGENTS.items() if e.hierarchical] == ["coghp", "coghp-separate", "coghp-oracle", "coghp-qd",
                                                               "hiql"]
    assert [n for n, e in AGENTS.items() if e.lean_export] == ["coghp", "coghp-oracle", "coghp-qd"]
    assert presets.BASELINES == ("gcbc", "gcivl", "gciql", "qrl", "crl", "hiql")
    assert presets.resolve("coghp-separate", "pointmaze-medium-navigate-v0", "paper")["num_subgoals"] == 1
    with pytest.raises(ConfigError, match="unknown agent 'dqn'"):
        presets.resolve("dqn", "pointmaze-medium-navigate-v0", "paper")


def test_no_module_dispatches_on_agent_names():
    """`agent == "coghp"`, `agent.name == "hiql"`, `agent in ("coghp", "hiql")` are registry traits now.
    presets.py is exempt: OGBench's per-agent published hyperparameters are a table keyed by agent."""
    names = "|".join(re.escape(n) for n in AGENTS)
    subject = r"\b(agent\w*|\w+\.agent|\w+\.name|agent_name)"
    quoted = rf"""["']({names})["']"""
    dispatch = re.compile(rf"{subject}\s*(==|!=)\s*{quoted}|{subject}\s+(not\s+)?in\s*\(\s*{quoted}")
    offenders = [f"{p.relative_to(REPO)}:{i}" for d in ("coghp_core", "coghp_ros", "sim_bridge")
                 for p in (REPO / d).rglob("*.py") if p.name != "presets.py"
                 for i, line in enumerate(p.read_text().splitlines(), 1) if dispatch.search(line)]
    assert offenders == []


def test_data_imports_neither_agents_nor_the_generator_cli():
    for path in (REPO / "coghp_core" / "data").glob("*.py"):
        if path.name == "generate.py":
            continue
        imported = {node.module for node in ast.walk(ast.parse(path.read_text()))
                    if isinstance(node, ast.ImportFrom) and node.module}
        assert not any(m.startswith("coghp_core.agents") for m in imported), path.name
        assert "coghp_core.data.generate" not in imported, path.name
