"""Goal-conditioned value V(s, phi([s; g])) with a shared goal representation phi (HIQL/GCIVL style)."""
from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from torch import nn

from coghp_core.nets.mlp import Encoder, EnsembleMLP


class GoalConditionedValue(nn.Module):
    """An ensemble of value heads over [s, phi([s; g])]; phi is length-normalised to norm sqrt(dim).

    The target value is V_bar(s, phi([s; g])): a Polyak copy of the heads only (`target_heads()`),
    read through the online phi (the paper's Eq. 9; OGBench's HIQL and the authors' code keep one phi).
    """

    def __init__(self, obs_dim: int, feature_dim: int, hidden_dims: Sequence[int] = (512, 512, 512),
                 rep_hidden_dims: Sequence[int] = (512, 512, 512), num_heads: int = 2, layer_norm: bool = True,
                 gelu: str = "tanh", ln_eps: float = 1e-5):
        super().__init__()
        self.goal_rep = Encoder(2 * obs_dim, rep_hidden_dims, feature_dim, layer_norm=layer_norm, gelu=gelu,
                                ln_eps=ln_eps)
        self.heads = EnsembleMLP(num_heads, obs_dim + feature_dim, hidden_dims, 1, layer_norm=layer_norm, gelu=gelu,
                                 ln_eps=ln_eps)

    def target_heads(self) -> EnsembleMLP:
        """A frozen copy of the heads, for Polyak averaging (phi is not copied)."""
        return copy.deepcopy(self.heads).requires_grad_(False)

    def phi(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return self.goal_rep(torch.cat([states, goals], dim=-1))

    def from_rep(self, states: torch.Tensor, reps: torch.Tensor) -> torch.Tensor:
        """(num_heads, N) values for states (N, D) and goal latents (N, F)."""
        return self.heads(torch.cat([states, reps], dim=-1)).squeeze(-1)

    def forward(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return self.from_rep(states, self.phi(states, goals))

    @torch.no_grad()
    def target(self, heads: EnsembleMLP, states: torch.Tensor, goals: torch.Tensor,
               reps: torch.Tensor | None = None) -> torch.Tensor:
        """(num_heads, N) target values: `heads` (the Polyak copy) over the online phi([s; g]).

        `reps` may pass phi([s; g]) in when the caller already computed it.
        """
        reps = self.phi(states, goals) if reps is None else reps
        return heads(torch.cat([states, reps], dim=-1)).squeeze(-1)


def expectile_loss(adv: torch.Tensor, diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """|tau - 1(adv < 0)| * diff^2, with the weight chosen by `adv` (the target network's advantage)."""
    weight = torch.where(adv >= 0, expectile, 1.0 - expectile)
    return weight * diff.square()


@torch.no_grad()
def polyak_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    t_params = list(target.parameters())
    torch._foreach_lerp_(t_params, list(online.parameters()), tau)
