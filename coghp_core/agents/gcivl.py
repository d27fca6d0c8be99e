"""GCIVL: goal-conditioned implicit V-learning with an AWR actor (OGBench's GCIVL, in PyTorch).

Value V(s, g): an ensemble of two MLPs on [s, g] with a Polyak target copy, trained with the IVL
expectile loss (the same as CoGHP's value, without the goal representation):

    q_i = r + gamma * m * Vbar_i(s', g),   adv = r + gamma * m * min_i Vbar_i(s', g) - mean_i Vbar_i(s, g)
    L_V = sum_i E[|tau - 1(adv < 0)| (q_i - V_i(s, g))^2]

Actor (AWR): A = V(s', g) - V(s, g) (mean of the heads, no gradient),
    L_pi = -E[min(exp(alpha * A), 100) log pi(a | s, g)]
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from coghp_core.agents.common import BaselineAgent, ConfigMixin, GCActor, awr_weights, sample_gaussian
from coghp_core.nets.heads import gaussian_log_prob
from coghp_core.nets.mlp import EnsembleMLP
from coghp_core.nets.value import expectile_loss, polyak_update


@dataclass
class GCIVLConfig(ConfigMixin):
    """OGBench's GCIVL defaults (alpha 10 is also its published per-environment value)."""

    lr: float = 3e-4
    batch_size: int = 1024
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512)
    value_hidden_dims: tuple[int, ...] = (512, 512, 512)
    discount: float = 0.99  # 0.995 on giant mazes
    tau: float = 0.005
    expectile: float = 0.9
    alpha: float = 10.0  # AWR temperature
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3


def ivl_value_loss(value, target, b: dict[str, torch.Tensor], value_goals: torch.Tensor, discount: float,
                   expectile: float) -> tuple[torch.Tensor, dict[str, float]]:
    """The IVL loss for an ensemble value `value(s, g) -> (heads, N)` and its target copy."""
    with torch.no_grad():
        next_v_t = target(b["next_observations"], value_goals)
        v_t = target(b["observations"], value_goals)
    adv = b["rewards"] + discount * b["masks"] * next_v_t.min(dim=0).values - v_t.mean(dim=0)
    q = b["rewards"] + discount * b["masks"] * next_v_t  # each head regresses its own target
    v = value(b["observations"], value_goals)
    loss = expectile_loss(adv, q - v, expectile).mean(dim=1).sum()
    return loss, {"value/loss": loss.item(), "value/v_mean": v.mean().item(), "value/v_min": v.min().item()}


class ConcatEnsembleValue(torch.nn.Module):
    """V_i(s, g) = MLP_i([s, g]) for i = 1..num (OGBench's GCValue without an encoder)."""

    def __init__(self, in_dim: int, hidden_dims, num: int = 2):
        super().__init__()
        self.net = EnsembleMLP(num, in_dim, hidden_dims, 1)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat(inputs, dim=-1)).squeeze(-1)


class GCIVLAgent(BaselineAgent):
    name = "gcivl"

    def build(self) -> None:
        cfg = self.cfg
        self.nets["value"] = ConcatEnsembleValue(2 * self.obs_dim, cfg.value_hidden_dims)
        self.nets["actor"] = GCActor(2 * self.obs_dim, cfg.actor_hidden_dims, self.action_dim)
        self.targets["value"] = copy.deepcopy(self.nets["value"])

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        cfg, value = self.cfg, self.nets["value"]
        v_loss, info = ivl_value_loss(value, self.targets["value"], b, b["value_goals"], cfg.discount, cfg.expectile)
        with torch.no_grad():
            adv = (value(b["next_observations"], b["actor_goals"]).mean(0)
                   - value(b["observations"], b["actor_goals"]).mean(0))
        mean = self.nets["actor"](b["observations"], b["actor_goals"])
        a_loss = -(awr_weights(adv, cfg.alpha) * gaussian_log_prob(mean, b["actions"])).mean()
        info.update({"actor/loss": a_loss.item(), "actor/adv": adv.mean().item(),
                     "actor/mse": (mean - b["actions"]).square().mean().item()})
        return v_loss + a_loss, info

    def update_targets(self) -> None:
        polyak_update(self.targets["value"], self.nets["value"], self.cfg.tau)

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        return self.flat_output(sample_gaussian(self.nets["actor"](obs, goals), temperature, generator))
