"""The CoGHP mixer block: token mixing, a causal token mixer, channel mixing (paper, Appendix A.1).

Causal mixer variants (`causal_mixer`):
- "learnable":  Y' = M Y with M learnable lower triangular: token i mixes tokens j <= i (the paper).
- "fixed":      M lower triangular with M[i, j] = 1 / (i + 1): a running average of earlier tokens.
- "none":       no causal mixer (Y' = Y).
- "transposed": Y' = M^T Y with M lower triangular: token i mixes tokens j >= i (what the authors'
                reference code's einsum computes).
- "full":       a dense learnable matrix, no mask.
"""
from __future__ import annotations

import torch
from torch import nn

from coghp_core.nets.mlp import init_linear

CAUSAL_MIXERS = ("learnable", "fixed", "none", "transposed", "full")


class CausalMixer(nn.Module):
    def __init__(self, num_tokens: int, mode: str = "learnable", init_std: float = 0.02):
        super().__init__()
        if mode not in CAUSAL_MIXERS:
            raise ValueError(f"causal_mixer must be one of {CAUSAL_MIXERS}, got {mode!r}")
        self.mode = mode
        tril = torch.tril(torch.ones(num_tokens, num_tokens))
        self.register_buffer("tril", tril, persistent=False)
        if mode in ("learnable", "transposed", "full"):
            self.weight = nn.Parameter(torch.randn(num_tokens, num_tokens) * init_std)
        elif mode == "fixed":
            self.register_buffer("fixed", tril / tril.sum(dim=1, keepdim=True), persistent=False)

    def matrix(self) -> torch.Tensor | None:
        """The (T, T) matrix applied as Y' = matrix @ Y, or None for the identity."""
        if self.mode == "none":
            return None
        if self.mode == "fixed":
            return self.fixed
        if self.mode == "full":
            return self.weight
        m = self.weight * self.tril
        return m.T if self.mode == "transposed" else m

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        m = self.matrix()
        return y if m is None else torch.matmul(m.to(y.dtype), y)


class MixerBlock(nn.Module):
    """x + causal(token_mlp(LN(x))) then + channel_mlp(LN(.)); `layer_norm=False` is the reference code's block."""

    def __init__(self, num_tokens: int, dim: int, token_hidden: int = 32, channel_hidden: int = 32,
                 causal_mixer: str = "learnable", layer_norm: bool = True, gelu: str = "tanh", ln_eps: float = 1e-5):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=ln_eps) if layer_norm else nn.Identity()
        self.token_mlp = nn.Sequential(init_linear(nn.Linear(num_tokens, token_hidden)), nn.GELU(approximate=gelu),
                                       init_linear(nn.Linear(token_hidden, num_tokens)))
        self.causal = CausalMixer(num_tokens, causal_mixer)
        self.norm2 = nn.LayerNorm(dim, eps=ln_eps) if layer_norm else nn.Identity()
        self.channel_mlp = nn.Sequential(init_linear(nn.Linear(dim, channel_hidden)), nn.GELU(approximate=gelu),
                                         init_linear(nn.Linear(channel_hidden, dim)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.token_mlp(self.norm1(x).transpose(1, 2)).transpose(1, 2)
        x = x + self.causal(y)
        return x + self.channel_mlp(self.norm2(x))


class MixerBackbone(nn.Module):
    def __init__(self, num_tokens: int, dim: int, num_blocks: int = 1, token_hidden: int = 32,
                 channel_hidden: int = 32, causal_mixer: str = "learnable", layer_norm: bool = True,
                 gelu: str = "tanh", ln_eps: float = 1e-5):
        super().__init__()
        self.blocks = nn.Sequential(*[MixerBlock(num_tokens, dim, token_hidden, channel_hidden, causal_mixer,
                                                 layer_norm, gelu, ln_eps)
                                      for _ in range(num_blocks)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(x)
