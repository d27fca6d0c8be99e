"""Soft actor-critic, as OGBench trains its locomotion experts (data_gen_scripts/main_sac.py with
impls/agents/sac.py): tanh-squashed Gaussian actor with state-dependent std, two critics with
min-Q targets, Polyak-averaged target critics, automatic entropy tuning.

One update = critic + actor + temperature losses from the same pre-update parameters, summed and
stepped with one Adam (each loss only reaches its own parameters, as in the reference, where the
actor loss reads the critic and the critic target reads the actor without gradient).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from coghp_core.config import TypedConfig

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass
class SACConfig(TypedConfig):
    lr: float = 1e-4
    batch_size: int = 256
    actor_hidden_dims: tuple[int, ...] = (256, 256)
    value_hidden_dims: tuple[int, ...] = (256, 256)
    discount: float = 0.99
    tau: float = 0.005
    target_entropy_multiplier: float = 0.5  # target entropy = -multiplier * dim(A)
    actor_fc_scale: float = 0.01  # variance-scaling factor of the actor's output layers
    num_critics: int = 2


def _variance_scaling_(w: torch.Tensor, scale: float, fan_in: int, fan_out: int) -> None:
    """Flax's variance_scaling(scale, "fan_avg", "uniform") (scale 1 = Xavier uniform)."""
    limit = math.sqrt(3.0 * scale / ((fan_in + fan_out) / 2))
    with torch.no_grad():
        w.uniform_(-limit, limit)


def _linear(in_dim: int, out_dim: int, scale: float = 1.0) -> nn.Linear:
    layer = nn.Linear(in_dim, out_dim)
    _variance_scaling_(layer.weight, scale, in_dim, out_dim)
    nn.init.zeros_(layer.bias)
    return layer


class TanhGaussianActor(nn.Module):
    """MLP (GELU after every hidden layer) -> mean and log-std heads; actions = tanh(Gaussian)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dims: tuple[int, ...], fc_scale: float):
        super().__init__()
        layers: list[nn.Module] = []
        d = obs_dim
        for h in hidden_dims:
            layers += [_linear(d, h), nn.GELU()]
            d = h
        self.trunk = nn.Sequential(*layers)
        self.mean = _linear(d, action_dim, fc_scale)
        self.log_std = _linear(d, action_dim, fc_scale)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(obs)
        return self.mean(h), self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor, gen: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised tanh-Gaussian sample and its log-probability (tanh Jacobian included)."""
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=gen, dtype=mean.dtype, device=mean.device)
        x = mean + log_std.exp() * eps
        gauss_logp = (-0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log|d tanh(x)/dx| = log(1 - tanh(x)^2) = 2 (log 2 - x - softplus(-2x)), stable for large |x|
        log_det = (2.0 * (math.log(2.0) - x - F.softplus(-2.0 * x))).sum(-1)
        return torch.tanh(x), gauss_logp - log_det

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self(obs)[0])


class EnsembleCritic(nn.Module):
    """`num_critics` Q-MLPs on [obs, action] (GELU between layers). Kept as separate Linear layers:
    on CPU, batched matmuls over the ensemble measured slower than one addmm per critic."""

    def __init__(self, in_dim: int, hidden_dims: tuple[int, ...], num_critics: int):
        super().__init__()
        dims = [in_dim, *hidden_dims, 1]
        self.nets = nn.ModuleList(
            nn.ModuleList(_linear(a, b) for a, b in zip(dims[:-1], dims[1:])) for _ in range(num_critics))

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, frozen: bool = False) -> torch.Tensor:
        """(num_critics, batch) Q-values; `frozen` reads the weights without gradient (actor loss)."""
        x0 = torch.cat([obs, actions], dim=-1)
        qs = []
        for layers in self.nets:
            x = x0
            for i, lin in enumerate(layers):
                w, b = (lin.weight.detach(), lin.bias.detach()) if frozen else (lin.weight, lin.bias)
                x = F.linear(x, w, b)
                if i < len(layers) - 1:
                    x = F.gelu(x)
            qs.append(x.squeeze(-1))
        return torch.stack(qs)


class SAC(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        self.actor = TanhGaussianActor(obs_dim, action_dim, cfg.actor_hidden_dims, cfg.actor_fc_scale)
        self.critic = EnsembleCritic(obs_dim + action_dim, cfg.value_hidden_dims, cfg.num_critics)
        self.target_critic = EnsembleCritic(obs_dim + action_dim, cfg.value_hidden_dims, cfg.num_critics)
        self.target_critic.load_state_dict(self.critic.state_dict())
        self.target_critic.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros(()))  # alpha starts at 1
        self.target_entropy = -cfg.target_entropy_multiplier * action_dim
        params = [*self.actor.parameters(), *self.critic.parameters(), self.log_alpha]
        self.opt = torch.optim.Adam(params, lr=cfg.lr, fused=True)
        self.gen = torch.Generator().manual_seed(seed)
        self.step = 0

    # --- losses (all from the same pre-update parameters) ---------------------------------
    def critic_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_a, next_logp = self.actor.sample(b["next_observations"], self.gen)
            next_q = self.target_critic(b["next_observations"], next_a).min(0).values
            target = b["rewards"] + self.cfg.discount * b["masks"] * (next_q - alpha * next_logp)
        q = self.critic(b["observations"], b["actions"])
        loss = (q - target).square().mean()
        return loss, {"critic_loss": loss.detach(), "q_mean": q.detach().mean()}

    def actor_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        actions, logp = self.actor.sample(b["observations"], self.gen)
        q = self.critic(b["observations"], actions, frozen=True).min(0).values
        alpha = self.log_alpha.exp()
        actor_loss = (alpha.detach() * logp - q).mean()
        entropy = -logp.detach().mean()
        alpha_loss = alpha * (entropy - self.target_entropy)
        return actor_loss + alpha_loss, {"actor_loss": actor_loss.detach(), "alpha": alpha.detach(),
                                         "entropy": entropy}

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        c_loss, info = self.critic_loss(batch)
        a_loss, a_info = self.actor_loss(batch)
        self.opt.zero_grad(set_to_none=True)
        (c_loss + a_loss).backward()
        self.opt.step()
        with torch.no_grad():
            tp, p = list(self.target_critic.parameters()), list(self.critic.parameters())
            torch._foreach_lerp_(tp, p, self.cfg.tau)
        self.step += 1
        info.update(a_info)
        return info

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        if deterministic:
            return self.actor.mode(obs)
        return self.actor.sample(obs, self.gen)[0]

    # --- exact resume ------------------------------------------------------------------
    def training_state(self) -> dict[str, Any]:
        return {"model": self.state_dict(), "opt": self.opt.state_dict(), "gen": self.gen.get_state(),
                "step": self.step}

    def load_training_state(self, state: dict[str, Any]) -> None:
        self.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        self.gen.set_state(state["gen"])
        self.step = int(state["step"])
