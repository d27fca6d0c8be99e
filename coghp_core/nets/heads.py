"""Gaussian heads with a constant standard deviation (OGBench's `const_std` actors)."""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from coghp_core.nets.mlp import MLP


class GaussianHead(nn.Module):
    """Mean from an MLP; std fixed at 1 during training and scaled by the sampling temperature."""

    def __init__(self, in_dim: int, hidden_dims: Sequence[int], out_dim: int, gelu: str = "tanh"):
        super().__init__()
        self.net = MLP(in_dim, hidden_dims, out_dim, layer_norm=False, final_init_scale=1e-2, gelu=gelu)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


def gaussian_log_prob(mean: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """log N(x; mean, I) summed over the last axis."""
    d = x.shape[-1]
    return -0.5 * ((x - mean) ** 2).sum(-1) - 0.5 * d * math.log(2.0 * math.pi)


class MixtureHead(nn.Module):
    """A mixture of K diagonal Gaussians: an MLP gives K means, K log-stds and K mixing logits.

    Not in the paper (its heads are single unit-std Gaussians): a multimodal subgoal generator, so
    that two modes of the relabelled data (e.g. both directions at a branch) stay two modes instead
    of being averaged into a mean that lies on neither. The stds are learned: with a fixed unit std
    the maximum-likelihood mixture collapses onto the mean whenever the modes are closer than about
    two stds (tests/test_mixture_head.py shows it).
    """

    LOG_STD_RANGE = (-5.0, 2.0)  # OGBench's clip for state-dependent stds

    def __init__(self, in_dim: int, hidden_dims: Sequence[int], out_dim: int, components: int, gelu: str = "tanh"):
        super().__init__()
        self.k, self.out_dim = components, out_dim
        self.net = MLP(in_dim, hidden_dims, components * (2 * out_dim + 1), layer_norm=False, final_init_scale=1e-2,
                       gelu=gelu)
        # Components start apart (unit-normal mean offsets): from identical components, likelihood
        # gradients move them together and the symmetry breaks only slowly.
        with torch.no_grad():
            self.net.net[-1].bias[:components * out_dim].normal_()

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(means (..., K, D), log_stds (..., K, D), logits (..., K))."""
        return self.split(self.net(h))

    def split(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The MLP's output (..., K (2 D + 1)) as forward's (means, log_stds, logits)."""
        kd = self.k * self.out_dim
        means = out[..., :kd].unflatten(-1, (self.k, self.out_dim))
        log_stds = out[..., kd:2 * kd].unflatten(-1, (self.k, self.out_dim)).clamp(*self.LOG_STD_RANGE)
        return means, log_stds, out[..., 2 * kd:]


def mixture_log_prob(means: torch.Tensor, log_stds: torch.Tensor, logits: torch.Tensor,
                     x: torch.Tensor) -> torch.Tensor:
    """log sum_k softmax(logits)_k N(x; means_k, diag(exp(log_stds_k))^2); means/log_stds (..., K, D),
    logits (..., K), x (..., D)."""
    z = (x.unsqueeze(-2) - means) * torch.exp(-log_stds)
    comp = -0.5 * z.square().sum(-1) - log_stds.sum(-1) - 0.5 * x.shape[-1] * math.log(2.0 * math.pi)
    return torch.logsumexp(torch.log_softmax(logits, dim=-1) + comp, dim=-1)


def mixture_select(means: torch.Tensor, log_stds: torch.Tensor, logits: torch.Tensor, temperature: float = 0.0,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """(..., D): the heaviest component's mean at temperature 0; else a component drawn by its
    weight, plus its std times temperature-scaled unit noise."""
    if temperature <= 0:
        k = logits.argmax(dim=-1)
    else:
        flat = torch.softmax(logits.float(), dim=-1).reshape(-1, logits.shape[-1])
        k = torch.multinomial(flat, 1, generator=generator).view(logits.shape[:-1])
    idx = k[..., None, None].expand(*k.shape, 1, means.shape[-1])
    mean = means.gather(-2, idx).squeeze(-2)
    if temperature > 0:
        std = torch.exp(log_stds.gather(-2, idx).squeeze(-2))
        mean = mean + temperature * std * torch.randn(mean.shape, generator=generator, dtype=mean.dtype,
                                                      device=mean.device)
    return mean
