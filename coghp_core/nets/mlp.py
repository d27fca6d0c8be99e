"""MLPs in OGBench's style: Linear -> GELU -> LayerNorm per hidden layer, and length normalisation.

`gelu` is "tanh" (the tanh approximation: Flax's `nn.gelu` default, so what the JAX reference
code trains with) or "none" (exact erf GELU); they differ by at most 5e-4 (near |x| = 2.7). On
this project's CPU (torch 2.13, oneDNN) the erf form is the faster one, about 4x per call
(benchmarks/results/train_throughput.md). CoGHP defaults to "none" (`CoGHPConfig.gelu`); these
classes default to "tanh", which the baselines use (their configs have no GELU field, so their
saved runs rely on it).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


def init_linear(layer: nn.Linear, scale: float = 1.0) -> nn.Linear:
    """Fan-average uniform variance scaling (what OGBench's `default_init` is), zero bias."""
    fan_in, fan_out = layer.in_features, layer.out_features
    bound = math.sqrt(3.0 * scale / ((fan_in + fan_out) / 2.0))
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.zeros_(layer.bias)
    return layer


class MLP(nn.Module):
    def __init__(self, in_dim: int, hidden_dims: Sequence[int], out_dim: int | None = None,
                 layer_norm: bool = True, activate_final: bool = False, final_init_scale: float = 1.0,
                 gelu: str = "tanh", ln_eps: float = 1e-5):
        super().__init__()
        dims = [in_dim, *hidden_dims] + ([out_dim] if out_dim is not None else [])
        layers: list[nn.Module] = []
        n = len(dims) - 1
        for i in range(n):
            last = i == n - 1
            layers.append(init_linear(nn.Linear(dims[i], dims[i + 1]),
                                      final_init_scale if (last and out_dim is not None) else 1.0))
            if not last or activate_final:
                layers.append(nn.GELU(approximate=gelu))
                if layer_norm:
                    layers.append(nn.LayerNorm(dims[i + 1], eps=ln_eps))
        self.net = nn.Sequential(*layers)
        self.out_dim = dims[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def length_normalize(x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Scale each vector to norm sqrt(dim), so goal latents live on a fixed-radius sphere."""
    return x / (x.norm(dim=-1, keepdim=True) + eps) * math.sqrt(x.shape[-1])


class Encoder(nn.Module):
    """MLP followed by length normalisation: the goal representation phi and the feature MLP."""

    def __init__(self, in_dim: int, hidden_dims: Sequence[int], feature_dim: int, layer_norm: bool = True,
                 gelu: str = "tanh", ln_eps: float = 1e-5):
        super().__init__()
        self.mlp = MLP(in_dim, hidden_dims, feature_dim, layer_norm=layer_norm, gelu=gelu, ln_eps=ln_eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return length_normalize(self.mlp(x))


class EnsembleMLP(nn.Module):
    """`num` independent MLPs evaluated in one batched matmul per layer (value ensembles)."""

    def __init__(self, num: int, in_dim: int, hidden_dims: Sequence[int], out_dim: int, layer_norm: bool = True,
                 gelu: str = "tanh", ln_eps: float = 1e-5):
        super().__init__()
        self.gelu, self.ln_eps = gelu, ln_eps
        dims = [in_dim, *hidden_dims, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(dims[:-1], dims[1:]):
            w = torch.empty(num, a, b)
            bound = math.sqrt(3.0 / ((a + b) / 2.0))
            nn.init.uniform_(w, -bound, bound)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(num, 1, b)))
        # Per-member LayerNorm affine parameters, so members stay fully independent.
        self.ln_scales = (nn.ParameterList(nn.Parameter(torch.ones(num, 1, d)) for d in hidden_dims)
                          if layer_norm else None)
        self.ln_shifts = (nn.ParameterList(nn.Parameter(torch.zeros(num, 1, d)) for d in hidden_dims)
                          if layer_norm else None)
        self.num = num

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, in) or (num, N, in) -> (num, N, out)."""
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.num, -1, -1)
        n_layers = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < n_layers - 1:
                x = nn.functional.gelu(x, approximate=self.gelu)
                if self.ln_scales is not None:
                    # One LayerNorm per member with its own affine: one pass in the activation's dtype.
                    # (A shared normalisation then `* scale + shift` takes two more passes, and with fp32
                    # parameters promotes a bf16 activation to fp32 for the next matmul to cast back.)
                    x = torch.stack([nn.functional.layer_norm(x[k], x.shape[-1:], self.ln_scales[i][k, 0],
                                                              self.ln_shifts[i][k, 0], self.ln_eps)
                                     for k in range(self.num)])
        return x
