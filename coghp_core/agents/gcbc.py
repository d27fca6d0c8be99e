"""GCBC: goal-conditioned behavioural cloning (OGBench's GCBC, in PyTorch).

    loss = -E[log pi(a | s, g)],   g = a uniform future state of the same trajectory

pi is a Gaussian with constant std 1 over an MLP on [s, g]; evaluation uses its mean.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from coghp_core.agents.common import BaselineAgent, ConfigMixin, GCActor, sample_gaussian
from coghp_core.nets.heads import gaussian_log_prob


@dataclass
class GCBCConfig(ConfigMixin):
    """OGBench's GCBC defaults."""

    lr: float = 3e-4
    batch_size: int = 1024
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512)
    discount: float = 0.99  # unused by the loss (kept for goal sampling)
    # Value goals are unused; actor goals are uniform future states (the sampler's rule).
    value_p_curgoal: float = 0.0
    value_p_trajgoal: float = 1.0
    value_p_randomgoal: float = 0.0


class GCBCAgent(BaselineAgent):
    name = "gcbc"

    def build(self) -> None:
        self.nets["actor"] = GCActor(2 * self.obs_dim, self.cfg.actor_hidden_dims, self.action_dim)

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        mean = self.nets["actor"](b["observations"], b["actor_goals"])
        log_prob = gaussian_log_prob(mean, b["actions"])
        loss = -log_prob.mean()
        return loss, {"actor/loss": loss.item(), "actor/mse": (mean - b["actions"]).square().mean().item()}

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        mean = self.nets["actor"](obs, goals)
        return self.flat_output(sample_gaussian(mean, temperature, generator))
