"""HIQL: hierarchical implicit Q-learning (OGBench's HIQL, in PyTorch).

One value V(s, phi([s; g])) (two heads over [s, phi], IVL expectile loss) whose goal representation
phi (length-normalised, `rep_dim`) is shared with both actors. The target value is a Polyak copy of
the heads only, read through the online phi (OGBench's HIQL keeps one phi):

    high level  pi_h(z | s, g)        on [s, g], predicts the latent z = phi([s; w]) of the subgoal
                                      w = s[min(t + k, g)];  A_h = V(w, g) - V(s, g)
                L_h = -E[min(exp(alpha_h A_h), 100) log pi_h(sg(phi([s; w])) | s, g)]
    low level   pi_l(a | s, phi([s; w_l]))  with w_l = s[min(t + k, trajectory end)], phi without
                gradient;  A_l = V(s', w_l) - V(s, w_l)
                L_l = -E[min(exp(alpha_l A_l), 100) log pi_l(a | s, sg(phi([s; w_l])))]

Acting: z = pi_h's mean (plus temperature noise), length-normalised, then pi_l's action. Like
CoGHP, a small decoder (latent -> state, trained on detached latents with an L2 loss) makes the
subgoal visible in state space without changing behaviour. `act(..., subgoal_noise=sigma)` adds
N(0, sigma^2) to z before the low level reads it (the paper's "HIQL-noise" ablation).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from coghp_core.agents.common import BaselineAgent, ConfigMixin, GCActor, awr_weights, sample_gaussian
from coghp_core.agents.gcivl import ivl_value_loss
from coghp_core.errors import ConfigError
from coghp_core.nets.heads import gaussian_log_prob
from coghp_core.nets.mlp import MLP, length_normalize
from coghp_core.nets.value import GoalConditionedValue, polyak_update


@dataclass
class HIQLConfig(ConfigMixin):
    """OGBench's HIQL defaults (k = 25 for navigation; its published manipulation commands use 10)."""

    lr: float = 3e-4
    batch_size: int = 1024
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512)
    value_hidden_dims: tuple[int, ...] = (512, 512, 512)
    discount: float = 0.99
    tau: float = 0.005
    expectile: float = 0.7
    low_alpha: float = 3.0
    high_alpha: float = 3.0
    subgoal_steps: int = 25  # k
    rep_dim: int = 10
    low_actor_rep_grad: bool = False  # OGBench: True only for pixels
    decoder_hidden_dims: tuple[int, ...] = (256, 256)
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3

    def check(self) -> None:
        if self.subgoal_steps < 1 or self.rep_dim < 1:
            raise ConfigError("subgoal_steps and rep_dim must be positive")


class HIQLAgent(BaselineAgent):
    name = "hiql"

    def build(self) -> None:
        cfg, o, a = self.cfg, self.obs_dim, self.action_dim
        self.nets["value"] = GoalConditionedValue(o, cfg.rep_dim, cfg.value_hidden_dims, cfg.value_hidden_dims)
        self.nets["high_actor"] = GCActor(2 * o, cfg.actor_hidden_dims, cfg.rep_dim)
        self.nets["low_actor"] = GCActor(o + cfg.rep_dim, cfg.actor_hidden_dims, a)
        self.nets["decoder"] = MLP(cfg.rep_dim, cfg.decoder_hidden_dims, o)
        self.targets["value_heads"] = self.nets["value"].target_heads()

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        cfg, value = self.cfg, self.nets["value"]
        obs, nxt = b["observations"], b["next_observations"]
        v_loss, info = ivl_value_loss(value, self.target_value, b, b["value_goals"], cfg.discount, cfg.expectile)
        low_goals, high_goals, high_targets = b["low_actor_goals"], b["actor_goals"], b["subgoal_targets"][:, 0]
        with torch.no_grad():
            adv_l = value(nxt, low_goals).mean(0) - value(obs, low_goals).mean(0)
            adv_h = value(high_targets, high_goals).mean(0) - value(obs, high_goals).mean(0)
            target_rep = value.phi(obs, high_targets)
        # Low level.
        low_rep = value.phi(obs, low_goals)
        if not cfg.low_actor_rep_grad:
            low_rep = low_rep.detach()
        act_mean = self.nets["low_actor"](obs, low_rep)
        low_loss = -(awr_weights(adv_l, cfg.low_alpha) * gaussian_log_prob(act_mean, b["actions"])).mean()
        # High level.
        rep_mean = self.nets["high_actor"](obs, high_goals)
        high_loss = -(awr_weights(adv_h, cfg.high_alpha) * gaussian_log_prob(rep_mean, target_rep)).mean()
        # Decoder for visualisation only.
        dec_loss = (self.nets["decoder"](target_rep) - high_targets).square().sum(-1).mean()
        info.update({"low_actor/loss": low_loss.item(), "low_actor/adv": adv_l.mean().item(),
                     "low_actor/mse": (act_mean - b["actions"]).square().mean().item(),
                     "high_actor/loss": high_loss.item(), "high_actor/adv": adv_h.mean().item(),
                     "high_actor/mse": (rep_mean - target_rep).square().mean().item(), "decoder/mse": dec_loss.item()})
        return v_loss + low_loss + high_loss + dec_loss, info

    def target_value(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """V_bar(s, phi([s; g])): the Polyak heads over the online phi, (heads, N), no gradient."""
        return self.nets["value"].target(self.targets["value_heads"], states, goals)

    def update_targets(self) -> None:
        polyak_update(self.targets["value_heads"], self.nets["value"].heads, self.cfg.tau)

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None, subgoal_noise: float = 0.0) -> dict[str, torch.Tensor]:
        z = length_normalize(sample_gaussian(self.nets["high_actor"](obs, goals), temperature, generator))
        if subgoal_noise > 0:
            z = z + subgoal_noise * torch.randn(z.shape, generator=generator, dtype=z.dtype, device=z.device)
        action = sample_gaussian(self.nets["low_actor"](obs, z), temperature, generator)
        return {"actions": action.clamp(-1.0, 1.0), "latents": z.unsqueeze(1),
                "subgoals": self.nets["decoder"](z).unsqueeze(1)}
