"""CoGHP with a separate low-level actor: the paper's "CoGHP w/ Separate Actor" ablation (appendix).

The mixer policy still generates the chain of latent subgoals z_H .. z_1 with CoGHP's subgoal
losses, but the primitive action comes from a separate MLP actor pi_l(a | s, z_1) (HIQL-style)
instead of the mixer's action slot:

    L_l = -lambda_sep * E[min(exp(beta A^l), 100) log pi_l(a | s, sg(phi([s; s_1])))],  A^l = V(s', s_1) - V(s, s_1)

trained on the teacher-forced nearest target latent; at evaluation pi_l reads the generated z_1.
The mixer's own action loss is switched off (`action_weight` 0), so its action slot is unused.
Everything else (value, subgoal losses, decoder) is CoGHP's own code.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig, from_generation_order
from coghp_core.errors import ConfigError
from coghp_core.nets.heads import GaussianHead, gaussian_log_prob


@dataclass
class CoGHPSeparateConfig(CoGHPConfig):
    action_weight: float = 0.0  # the mixer's action head is not trained
    low_actor_weight: float = 1.0  # lambda_sep: weight of the separate actor's AWR loss

    def validate(self) -> "CoGHPSeparateConfig":
        super().validate()
        if self.num_subgoals < 1:
            raise ConfigError("the separate-actor ablation needs num_subgoals >= 1 (the actor reads z_1)")
        return self


class CoGHPSeparateAgent(CoGHPAgent):
    name = "coghp-separate"

    def __init__(self, obs_dim: int, action_dim: int, cfg: CoGHPSeparateConfig, device: str | torch.device = "cpu",
                 seed: int = 0):
        super().__init__(obs_dim, action_dim, cfg, device, seed)
        self.low_actor = GaussianHead(obs_dim + cfg.feature_dim, cfg.hidden_dims, action_dim, cfg.gelu).to(self.device)
        self.actor_optimizer.add_param_group({"params": list(self.low_actor.parameters())})

    def actor_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, Any]]:
        loss, info = super().actor_loss(b)  # subgoal losses + decoder (+ 0 x the mixer's action loss)
        cfg, obs = self.cfg, b["observations"]
        _, adv_l = self.advantages(b)
        with torch.no_grad(), self.autocast():
            z1 = self.value.phi(obs, b["subgoal_targets"][:, -1]).float()  # nearest target latent
        with self.autocast():
            mean = self.low_actor(torch.cat([obs, z1], dim=-1)).float()
        w = torch.exp(cfg.action_alpha * adv_l).clamp(max=cfg.adv_clip)
        low_loss = -cfg.low_actor_weight * (w * gaussian_log_prob(mean, b["actions"])).mean()
        info.update({"low_actor/loss": low_loss.detach(),
                     "low_actor/mse": (mean.detach() - b["actions"]).square().sum(-1).mean()})
        return loss + low_loss, info

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None, subgoal_noise: float = 0.0) -> dict[str, torch.Tensor]:
        # fp32 like CoGHPAgent.act, whatever the training precision.
        e_o, e_g = self.policy.embed(obs, goals, self.value)
        _, filled, _ = self.policy.generate(e_o, e_g, temperature, generator, subgoal_noise=subgoal_noise)
        latents = from_generation_order(filled, self.cfg.generation_order)  # far -> near
        mean = self.low_actor(torch.cat([obs, latents[:, -1]], dim=-1))
        decoded = self.decoder(latents)
        if temperature > 0:
            mean = mean + temperature * torch.randn(mean.shape, generator=generator, dtype=mean.dtype,
                                                    device=mean.device)
        return {"actions": mean.clamp(-1.0, 1.0), "latents": latents, "subgoals": decoded}

    def modules(self) -> dict[str, nn.Module]:
        return {**super().modules(), "low_actor": self.low_actor}
