"""QRL: quasimetric RL with an IQE value and a latent-dynamics DDPG+BC actor (OGBench's QRL, in PyTorch).

d(s, g) = IQE(phi(s), phi(g)) is a learned quasimetric (value V = -d). With random value goals g
and dataset transitions (s, s'):

    L_d   = E[100 softplus(5 - d(s, g) / 100)] + sg(lambda) * E[relu(d(s, s') - 1)^2]      (push apart, keep steps <= 1)
    L_lam = lambda * (eps - sg(E[relu(d(s, s') - 1)^2])),  lambda = exp(log_lambda)   (dual ascent on the constraint)
    L_dyn = E[(d(phi(s'), f(s, a)) + d(f(s, a), phi(s'))) / 2],  f(s, a) = phi(s) + MLP([phi(s), a])
    L_pi  = -Q / E|Q| - alpha * E[log pi(a | s, g)],  Q = -d(f(s, clip(mu(s, g))), phi(g))   (phi, f, IQE frozen)

Actor goals are uniform future states. OGBench's published alpha is 0.0003 on point mazes, 0.03 on
noisy manipulation data and 0.3 on play data.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from coghp_core.agents.common import BaselineAgent, ConfigMixin, GCActor, ddpg_bc_loss, frozen, sample_gaussian
from coghp_core.errors import ConfigError
from coghp_core.nets.mlp import MLP
from coghp_core.nets.quasimetric import IQE


@dataclass
class QRLConfig(ConfigMixin):
    """OGBench's QRL defaults (IQE, DDPG+BC)."""

    lr: float = 3e-4
    batch_size: int = 1024
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512)
    value_hidden_dims: tuple[int, ...] = (512, 512, 512)
    latent_dim: int = 512
    dim_per_component: int = 8
    discount: float = 0.99  # unused by the losses
    eps: float = 0.05  # margin of the dual constraint
    alpha: float = 0.003
    value_p_curgoal: float = 0.0
    value_p_trajgoal: float = 0.0
    value_p_randomgoal: float = 1.0

    def check(self) -> None:
        if self.latent_dim % self.dim_per_component:
            raise ConfigError(f"latent_dim {self.latent_dim} must be a multiple of dim_per_component "
                              f"{self.dim_per_component}")


class QuasimetricValue(nn.Module):
    """d(s, g) = IQE(phi(s), phi(g))."""

    def __init__(self, obs_dim: int, hidden_dims, latent_dim: int, dim_per_component: int, gelu: str = "tanh"):
        super().__init__()
        self.phi = MLP(obs_dim, hidden_dims, latent_dim, gelu=gelu)
        self.iqe = IQE(dim_per_component)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.iqe(self.phi(s), self.phi(g))


class LogScalar(nn.Module):
    """A positive scalar exp(log_value), log_value starting at log(1) = 0."""

    def __init__(self):
        super().__init__()
        self.log_value = nn.Parameter(torch.zeros(()))

    def forward(self) -> torch.Tensor:
        return self.log_value.exp()


def quasimetric_losses(iqe: IQE, lam: torch.Tensor, z: torch.Tensor, z_next: torch.Tensor, z_goal: torch.Tensor,
                       eps: float) -> tuple[torch.Tensor, ...]:
    """(L_d, L_lam, d(s, g), d(s, s')) from the latents of s, s' and g: QRL's distance objective and its dual
    step (the module doc's formulas); coghp-qd trains its subgoal critic with it too."""
    d_neg = iqe(z, z_goal)
    d_pos = iqe(z, z_next)
    d_neg_loss = (100.0 * nn.functional.softplus(5.0 - d_neg / 100.0)).mean()
    d_pos_loss = nn.functional.relu(d_pos - 1.0).square().mean()
    v_loss = d_neg_loss + d_pos_loss * lam.detach()
    lam_loss = lam * (eps - d_pos_loss.detach())
    return v_loss, lam_loss, d_neg, d_pos


class QRLAgent(BaselineAgent):
    name = "qrl"

    def build(self) -> None:
        cfg, o, a = self.cfg, self.obs_dim, self.action_dim
        self.nets["value"] = QuasimetricValue(o, cfg.value_hidden_dims, cfg.latent_dim, cfg.dim_per_component)
        self.nets["dynamics"] = MLP(cfg.latent_dim + a, cfg.value_hidden_dims, cfg.latent_dim)
        self.nets["actor"] = GCActor(2 * o, cfg.actor_hidden_dims, a)
        self.nets["lam"] = LogScalar()

    def predict_next(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return z + self.nets["dynamics"](torch.cat([z, actions], dim=-1))

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        cfg, value = self.cfg, self.nets["value"]
        obs, nxt = b["observations"], b["next_observations"]
        # Value and dual variable (phi once over s, s' and g).
        z, z_next, z_goal = value.phi(torch.cat([obs, nxt, b["value_goals"]])).chunk(3)
        lam = self.nets["lam"]()
        v_loss, lam_loss, d_neg, d_pos = quasimetric_losses(value.iqe, lam, z, z_next, z_goal, cfg.eps)
        # Latent dynamics.
        z_pred = self.predict_next(z, b["actions"])
        dyn_loss = (value.iqe(z_next, z_pred) + value.iqe(z_pred, z_next)).mean() / 2
        # Actor through the frozen value and dynamics.
        mean = self.nets["actor"](obs, b["actor_goals"])
        with frozen(value, self.nets["dynamics"]):
            with torch.no_grad():
                z_s, z_g = value.phi(obs), value.phi(b["actor_goals"])
            q = -value.iqe(self.predict_next(z_s, mean.clamp(-1.0, 1.0)), z_g)
        a_loss, info = ddpg_bc_loss(q, mean, b["actions"], cfg.alpha)
        info.update({"value/loss": v_loss.item(), "value/d_neg": d_neg.mean().item(),
                     "value/d_pos": d_pos.mean().item(), "value/lam": lam.item(), "dynamics/loss": dyn_loss.item(),
                     "actor/loss": a_loss.item()})
        return v_loss + lam_loss + dyn_loss + a_loss, info

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        return self.flat_output(sample_gaussian(self.nets["actor"](obs, goals), temperature, generator))

