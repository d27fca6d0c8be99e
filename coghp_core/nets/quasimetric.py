"""Interval quasimetric embedding (IQE, Wang & Isola 2022), the value parameterisation of QRL.

Latents x = phi(s), y = phi(g) are split into components of `dim_per_component` coordinates. In
each component, coordinate j contributes the interval [x_j, max(x_j, y_j)] (empty unless x_j < y_j)
and the component's distance is the total length of the union of these intervals. The IQE
distance mixes the components' mean and max:

    d(x, y) = sigmoid(a) * mean_c d_c + (1 - sigmoid(a)) * max_c d_c,   a learnable (starts at 0)

The union length is computed by sorting intervals by their start: interval j adds what lies above
both its start and the furthest end reached by the intervals that start before it.
"""
from __future__ import annotations

import torch
from torch import nn


def interval_union_length(starts: torch.Tensor, ends: torch.Tensor) -> torch.Tensor:
    """Length of the union of intervals [starts_j, ends_j] along the last axis (ends >= starts)."""
    order = starts.argsort(dim=-1)
    s = starts.gather(-1, order)
    e = ends.gather(-1, order)
    reach = torch.cummax(e, dim=-1).values
    prev = torch.cat([torch.full_like(reach[..., :1], float("-inf")), reach[..., :-1]], dim=-1)
    return (e - torch.maximum(s, prev)).clamp(min=0.0).sum(-1)


def iqe_components(x: torch.Tensor, y: torch.Tensor, dim_per_component: int) -> torch.Tensor:
    """(..., C) per-component distances from x to y."""
    xs = x.reshape(*x.shape[:-1], -1, dim_per_component)
    ys = y.reshape(*y.shape[:-1], -1, dim_per_component)
    return interval_union_length(xs, torch.maximum(xs, ys))


class IQE(nn.Module):
    def __init__(self, dim_per_component: int = 8):
        super().__init__()
        self.dim_per_component = dim_per_component
        self.alpha_logit = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        comps = iqe_components(x, y, self.dim_per_component)
        a = torch.sigmoid(self.alpha_logit)
        return a * comps.mean(-1) + (1 - a) * comps.max(-1).values
