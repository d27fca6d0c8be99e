"""Deployment runtime: load an exported policy and map (observation, goal) -> action and subgoals.

This is what the ROS node calls. For CoGHP it rebuilds only the acting networks (goal
representation, policy, subgoal decoder); the baselines act through their own agent class. It runs in `torch.inference_mode` on preallocated input buffers, and is
single-threaded by default so that a controller's latency is predictable.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from coghp_core.agents.coghp import ChainOfGoalsPolicy, CoGHPConfig, from_generation_order
from coghp_core.errors import CheckpointError, CoGHPError
from coghp_core.export import META_NAME, POLICY_FORMAT_VERSION, WEIGHTS_NAME
from coghp_core.nets.mlp import MLP, Encoder

_META_FIELDS = ("env_name", "obs_dim", "goal_dim", "action_dim", "num_subgoals", "subgoal_steps", "feature_dim",
                "action_low", "action_high", "goal_template", "xy_indices", "format_version")


@dataclass(frozen=True)
class PolicyMeta:
    env_name: str
    obs_dim: int
    goal_dim: int
    action_dim: int
    num_subgoals: int
    subgoal_steps: int
    feature_dim: int
    action_low: list[float]
    action_high: list[float]
    goal_template: list[float]
    xy_indices: tuple[int, int] | None
    format_version: int


@dataclass(frozen=True)
class PolicyOutput:
    action: np.ndarray  # (action_dim,) float32, clipped to the action bounds
    subgoals: np.ndarray  # (H, obs_dim) decoded subgoal states, far -> near (row 0 = z_H)
    latents: np.ndarray  # (H, feature_dim), far -> near


class _PhiOnly(nn.Module):
    """Stands in for the value network inside `ChainOfGoalsPolicy.embed`: only phi is needed to act."""

    def __init__(self, obs_dim: int, cfg: CoGHPConfig):
        super().__init__()
        self.goal_rep = Encoder(2 * obs_dim, cfg.hidden_dims, cfg.feature_dim, gelu=cfg.gelu)

    def phi(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return self.goal_rep(torch.cat([states, goals], dim=-1))


Actor = Callable[[torch.Tensor, torch.Tensor, float, torch.Generator], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]


class _CoGHPActor:
    """CoGHP's acting networks only (no value heads, no optimiser state): the deployment path."""

    def __init__(self, meta: PolicyMeta, cfg: CoGHPConfig):
        self.cfg = cfg
        self.phi = _PhiOnly(meta.obs_dim, cfg)
        self.policy = ChainOfGoalsPolicy(meta.obs_dim, meta.action_dim, cfg)
        self.decoder = MLP(cfg.feature_dim, cfg.decoder_hidden_dims, meta.obs_dim, gelu=cfg.gelu)
        self.modules = {"goal_rep": self.phi.goal_rep, "policy": self.policy, "decoder": self.decoder}

    def __call__(self, obs, goal, temperature, gen):
        e_o, e_g = self.policy.embed(obs, goal, self.phi)
        _, filled, action = self.policy.generate(e_o, e_g, temperature, gen)
        latents = from_generation_order(filled, self.cfg.generation_order)
        return action, latents, self.decoder(latents)


class _AgentActor:
    """Any other registered agent (the baselines), rebuilt whole and acting through its own `act`."""

    def __init__(self, meta: PolicyMeta, agent_name: str, config: dict):
        from coghp_core.agents import get_agent

        agent_cls, cfg_cls = get_agent(agent_name)
        self.agent = agent_cls(meta.obs_dim, meta.action_dim, cfg_cls.from_dict(config))
        self.modules = {k: m for k, m in self.agent.modules().items() if not k.startswith("target")}

    def __call__(self, obs, goal, temperature, gen):
        out = self.agent.act(obs, goal, temperature, gen)
        return out["actions"], out["latents"], out["subgoals"]


class Policy:
    def __init__(self, meta: PolicyMeta, actor: Actor, state: dict[str, torch.Tensor], num_threads: int = 1):
        if num_threads > 0:
            torch.set_num_threads(num_threads)
        self.meta, self._actor = meta, actor
        for prefix, module in actor.modules.items():
            sub = {k[len(prefix) + 1:]: v for k, v in state.items() if k.startswith(prefix + ".")}
            try:
                module.load_state_dict(sub)
            except RuntimeError as exc:
                raise CheckpointError(f"policy weights do not match policy.json ({str(exc).splitlines()[0][:160]})") from None
            module.eval()
        self._obs = torch.zeros(1, meta.obs_dim)
        self._goal = torch.zeros(1, meta.goal_dim)
        self._low = np.asarray(meta.action_low, dtype=np.float32)
        self._high = np.asarray(meta.action_high, dtype=np.float32)
        self._gen = torch.Generator()

    @classmethod
    def load(cls, path: str | Path, num_threads: int = 1) -> "Policy":
        """Load an exported policy directory; every failure is a one-line CheckpointError."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        p = Path(path)
        meta_path, weights_path = p / META_NAME, p / WEIGHTS_NAME
        if not meta_path.exists() or not weights_path.exists():
            raise CheckpointError(f"{p} is not an exported policy (needs {META_NAME} and {WEIGHTS_NAME}); "
                                  "make one with: coghp export RUN --out DIR")
        try:
            raw = json.loads(meta_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CheckpointError(f"{meta_path} is not valid JSON ({exc.msg if hasattr(exc, 'msg') else exc}); re-export the policy") from None
        missing = [k for k in (*_META_FIELDS, "config") if k not in raw]
        if missing:
            raise CheckpointError(f"{meta_path} lacks {', '.join(missing)}; re-export with this coghp version")
        if raw["format_version"] != POLICY_FORMAT_VERSION:
            raise CheckpointError(f"{p} has policy format {raw['format_version']}, this runtime reads {POLICY_FORMAT_VERSION}")
        agent_name = raw.get("agent", "coghp")
        try:
            state = load_file(str(weights_path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise CheckpointError(f"{weights_path} is corrupt or truncated ({exc}); re-export the policy") from None
        xy = raw["xy_indices"]
        meta = PolicyMeta(**{k: raw[k] for k in _META_FIELDS if k != "xy_indices"},
                          xy_indices=tuple(xy) if xy is not None else None)
        if len(meta.goal_template) != meta.goal_dim:
            raise CheckpointError(f"{meta_path}: goal_template has {len(meta.goal_template)} values, goal_dim is {meta.goal_dim}")
        try:
            actor = (_CoGHPActor(meta, CoGHPConfig.from_dict(raw["config"])) if agent_name == "coghp"
                     else _AgentActor(meta, agent_name, raw["config"]))
        except CoGHPError as exc:
            raise CheckpointError(f"{meta_path}: {exc}") from None
        return cls(meta, actor, state, num_threads)

    @property
    def obs_dim(self) -> int:
        return self.meta.obs_dim

    @property
    def action_dim(self) -> int:
        return self.meta.action_dim

    @property
    def num_subgoals(self) -> int:
        return self.meta.num_subgoals

    def goal_from_xy(self, x: float, y: float) -> np.ndarray:
        if self.meta.xy_indices is None:
            raise ValueError(f"{self.meta.env_name} is not a navigation policy: it needs a full goal state, not x, y")
        goal = np.asarray(self.meta.goal_template, dtype=np.float32).copy()
        goal[self.meta.xy_indices[0]], goal[self.meta.xy_indices[1]] = x, y
        return goal

    @torch.inference_mode()
    def act(self, observation: np.ndarray, goal: np.ndarray, temperature: float = 0.0,
            rng: np.random.Generator | None = None) -> PolicyOutput:
        """One control step. Inputs are assumed validated (finite, right length) by the caller."""
        self._obs[0] = torch.from_numpy(np.asarray(observation, dtype=np.float32))
        self._goal[0] = torch.from_numpy(np.asarray(goal, dtype=np.float32))
        if temperature > 0 and rng is not None:
            self._gen.manual_seed(int(rng.integers(2**63 - 1)))
        action, latents, subgoals = self._actor(self._obs, self._goal, temperature, self._gen)
        act = np.clip(action[0].numpy(), self._low, self._high).astype(np.float32)
        return PolicyOutput(action=act, subgoals=subgoals[0].numpy().copy(), latents=latents[0].numpy().copy())
