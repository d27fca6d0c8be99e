"""CRL: contrastive RL with a DDPG+BC actor (OGBench's CRL, in PyTorch).

Critic: f_e(s, a, g) = phi_e([s, a]) . psi_e(g) / sqrt(d) for an ensemble e = 1, 2. Value goals are
geometric future states of the same trajectory; within a batch, row i's goal is the positive
and the other rows' goals are negatives (binary NCE):

    logits[i, j, e] = phi_e(s_i, a_i) . psi_e(g_j) / sqrt(d)
    L_f  = mean_{i, j, e} BCE(logits[i, j, e], 1[i == j])
    L_pi = -Q / E|Q| - alpha * E[log pi(a | s, g)],  Q = min_e f_e(s, clip(mu(s, g)), g)   (critic frozen)

OGBench's published alpha is 0.03 on point mazes, 0.1 on noisy manipulation data, 3.0 on play data.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from coghp_core.agents.common import BaselineAgent, ConfigMixin, GCActor, ddpg_bc_loss, frozen, sample_gaussian
from coghp_core.nets.mlp import EnsembleMLP


@dataclass
class CRLConfig(ConfigMixin):
    """OGBench's CRL defaults (binary NCE critic, DDPG+BC actor)."""

    lr: float = 3e-4
    batch_size: int = 1024
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512)
    value_hidden_dims: tuple[int, ...] = (512, 512, 512)
    latent_dim: int = 512
    discount: float = 0.99  # sets the geometric value-goal horizon
    alpha: float = 0.1
    value_p_curgoal: float = 0.0
    value_p_trajgoal: float = 1.0
    value_p_randomgoal: float = 0.0


class BilinearCritic(nn.Module):
    """phi_e([s, a]) and psi_e(g) for an ensemble of 2; `forward` gives the (e, B) diagonal values."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dims, latent_dim: int, num: int = 2):
        super().__init__()
        self.phi = EnsembleMLP(num, obs_dim + action_dim, hidden_dims, latent_dim)
        self.psi = EnsembleMLP(num, obs_dim, hidden_dims, latent_dim)
        self.scale = latent_dim ** -0.5

    def embed(self, s: torch.Tensor, a: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.phi(torch.cat([s, a], dim=-1)), self.psi(g)  # (e, B, d) each

    def logits(self, s: torch.Tensor, a: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """(B, B, e): row i = state-action i, column j = goal j."""
        phi, psi = self.embed(s, a, g)
        return torch.einsum("eik,ejk->ije", phi, psi) * self.scale

    def forward(self, s: torch.Tensor, a: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        phi, psi = self.embed(s, a, g)
        return (phi * psi).sum(-1) * self.scale


class CRLAgent(BaselineAgent):
    name = "crl"

    def build(self) -> None:
        cfg, o, a = self.cfg, self.obs_dim, self.action_dim
        self.nets["critic"] = BilinearCritic(o, a, cfg.value_hidden_dims, cfg.latent_dim)
        self.nets["actor"] = GCActor(2 * o, cfg.actor_hidden_dims, a)

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        critic = self.nets["critic"]
        obs = b["observations"]
        logits = critic.logits(obs, b["actions"], b["value_goals"])
        n = obs.shape[0]
        labels = torch.eye(n, device=obs.device).unsqueeze(-1).expand_as(logits)
        c_loss = nn.functional.binary_cross_entropy_with_logits(logits, labels)
        mean_logits = logits.mean(-1)
        accuracy = (mean_logits.argmax(dim=1) == torch.arange(n, device=obs.device)).float().mean()
        mean = self.nets["actor"](obs, b["actor_goals"])
        with frozen(critic):
            q = critic(obs, mean.clamp(-1.0, 1.0), b["actor_goals"]).min(dim=0).values
        a_loss, info = ddpg_bc_loss(q, mean, b["actions"], self.cfg.alpha)
        info.update({"critic/loss": c_loss.item(), "critic/accuracy": accuracy.item(),
                     "critic/logits_pos": mean_logits.diagonal().mean().item(), "actor/loss": a_loss.item()})
        return c_loss + a_loss, info

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        return self.flat_output(sample_gaussian(self.nets["actor"](obs, goals), temperature, generator))
