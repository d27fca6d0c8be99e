"""Transformer backbone for the paper's ablation (Appendix C.3): same tokens, causal self-attention."""
from __future__ import annotations

import torch
from torch import nn


class TransformerBackbone(nn.Module):
    """Pre-norm causal Transformer over the token sequence, token width = feature_dim.

    Unlike the mixer, attention is permutation-equivariant, so learned position embeddings give
    each token its fixed role.
    """

    def __init__(self, num_tokens: int, dim: int, num_layers: int = 2, num_heads: int | None = None,
                 ff_dim: int | None = None):
        super().__init__()
        heads = num_heads or next(h for h in (4, 2, 1) if dim % h == 0)
        layer = nn.TransformerEncoderLayer(dim, heads, dim_feedforward=ff_dim or 4 * dim, dropout=0.0,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, num_layers, enable_nested_tensor=False)
        self.pos = nn.Parameter(torch.randn(1, num_tokens, dim) * 0.02)
        self.register_buffer("mask", nn.Transformer.generate_square_subsequent_mask(num_tokens), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x + self.pos, mask=self.mask.to(x.dtype), is_causal=True)
