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
