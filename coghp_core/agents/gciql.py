"""GCIQL: goal-conditioned implicit Q-learning with a DDPG+BC actor (OGBench's GCIQL, in PyTorch).

    V(s, g): one MLP on [s, g];  Q_1, Q_2(s, g, a): an ensemble on [s, g, a] with a Polyak target copy.
    L_V = E[|tau - 1(q - V < 0)| (q - V(s, g))^2],     q = min_i Qbar_i(s, g, a)
    L_Q = E[sum_i (r + gamma * m * V(s', g) - Q_i(s, g, a))^2]     (V without gradient)
    L_pi = -min_i Q_i(s, g, clip(mu(s, g))) / E|Q| - alpha * E[log pi(a | s, g)]     (Q without gradient)

The value and critic use value goals; the actor uses actor goals. OGBench's published alpha is
0.003 on point mazes, 0.03 on noisy manipulation data and 1.0 on play data.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from coghp_core.agents.common import BaselineAgent, ConfigMixin, GCActor, ddpg_bc_loss, frozen, sample_gaussian
from coghp_core.agents.gcivl import ConcatEnsembleValue
from coghp_core.nets.mlp import MLP
from coghp_core.nets.value import expectile_loss, polyak_update


@dataclass
class GCIQLConfig(ConfigMixin):
    """OGBench's GCIQL defaults (DDPG+BC actor)."""

    lr: float = 3e-4
    batch_size: int = 1024
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512)
    value_hidden_dims: tuple[int, ...] = (512, 512, 512)
    discount: float = 0.99
    tau: float = 0.005
    expectile: float = 0.9
    alpha: float = 0.3  # BC coefficient of DDPG+BC
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3


class GCIQLAgent(BaselineAgent):
    name = "gciql"

    def build(self) -> None:
        cfg, o, a = self.cfg, self.obs_dim, self.action_dim
        self.nets["value"] = MLP(2 * o, cfg.value_hidden_dims, 1)
        self.nets["critic"] = ConcatEnsembleValue(2 * o + a, cfg.value_hidden_dims)
        self.nets["actor"] = GCActor(2 * o, cfg.actor_hidden_dims, a)
        self.targets["critic"] = copy.deepcopy(self.nets["critic"])

    def v(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.nets["value"](torch.cat([s, g], dim=-1)).squeeze(-1)

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        cfg = self.cfg
        obs, vg, ag = b["observations"], b["value_goals"], b["actor_goals"]
        # Value: expectile regression towards the target critic.
        with torch.no_grad():
            q_t = self.targets["critic"](obs, vg, b["actions"]).min(dim=0).values
        v = self.v(obs, vg)
        v_loss = expectile_loss(q_t - v, q_t - v, cfg.expectile).mean()
        # Critic: one-step TD towards the value at s'.
        with torch.no_grad():
            target = b["rewards"] + cfg.discount * b["masks"] * self.v(b["next_observations"], vg)
        q = self.nets["critic"](obs, vg, b["actions"])
        q_loss = (q - target).square().sum(dim=0).mean()
        # Actor: DDPG+BC through the (frozen) critic.
        mean = self.nets["actor"](obs, ag)
        with frozen(self.nets["critic"]):
            q_pi = self.nets["critic"](obs, ag, mean.clamp(-1.0, 1.0)).min(dim=0).values
        a_loss, info = ddpg_bc_loss(q_pi, mean, b["actions"], cfg.alpha)
        info.update({"value/loss": v_loss.item(), "value/v_mean": v.mean().item(), "critic/loss": q_loss.item(),
                     "critic/q_mean": q.mean().item(), "actor/loss": a_loss.item()})
        return v_loss + q_loss + a_loss, info

    def update_targets(self) -> None:
        polyak_update(self.targets["critic"], self.nets["critic"], self.cfg.tau)

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        return self.flat_output(sample_gaussian(self.nets["actor"](obs, goals), temperature, generator))
