"""What every baseline agent shares: config plumbing, the Gaussian actor, state and the update loop.

Baselines follow OGBench's published algorithms (facts read from its `impls/agents`): every loss of
an agent is computed from the same parameters, summed, and minimised with one Adam step (Adam is
per-parameter, so one optimiser over the summed loss equals one per network). Where OGBench calls
a network "without gradient parameters" inside another network's loss (e.g. the critic inside the
DDPG+BC actor loss) we run it under `frozen(...)`: gradients flow through its inputs only.
"""
from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from coghp_core.agents.batch import to_device
from coghp_core.config import TypedConfig
from coghp_core.errors import ConfigError
from coghp_core.nets.heads import GaussianHead, gaussian_log_prob


class ConfigMixin(TypedConfig):
    """The baselines' shared checks on top of the typed config base (typed `from_dict`, `to_dict`)."""

    def check(self) -> None:  # per-agent extra checks
        pass

    def validate(self):
        if self.lr <= 0 or self.batch_size < 1:
            raise ConfigError(f"lr must be > 0 and batch_size >= 1, got lr={self.lr}, batch_size={self.batch_size}")
        if not 0.0 < self.discount < 1.0:
            raise ConfigError(f"discount must be in (0, 1), got {self.discount}")
        total = self.value_p_curgoal + self.value_p_trajgoal + self.value_p_randomgoal
        if not math.isclose(total, 1.0, abs_tol=1e-6):
            raise ConfigError(f"value goal probabilities must sum to 1, got {total}")
        self.check()
        return self


@contextlib.contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Use modules inside another loss without updating them: no gradient reaches their parameters."""
    params = [p for m in modules for p in m.parameters()]
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, f in zip(params, flags):
            p.requires_grad_(f)


class GCActor(nn.Module):
    """pi(a | s, g): MLP on [s, g] (GELU, no LayerNorm), mean head with small init, constant std 1."""

    def __init__(self, in_dim: int, hidden_dims: Sequence[int], out_dim: int):
        super().__init__()
        self.head = GaussianHead(in_dim, hidden_dims, out_dim)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat(inputs, dim=-1))


def awr_weights(adv: torch.Tensor, alpha: float, clip: float = 100.0) -> torch.Tensor:
    """exp(alpha * A), clipped at 100 (OGBench's AWR)."""
    return torch.exp(alpha * adv).clamp(max=clip)


def ddpg_bc_loss(q: torch.Tensor, mean: torch.Tensor, actions: torch.Tensor,
                 alpha: float) -> tuple[torch.Tensor, dict[str, float]]:
    """-Q / |Q|.mean() (no gradient through the normaliser) - alpha * log pi(a_data)."""
    q_loss = -q.mean() / (q.abs().mean().detach() + 1e-6)
    log_prob = gaussian_log_prob(mean, actions)
    bc_loss = -(alpha * log_prob).mean()
    return q_loss + bc_loss, {"actor/q_loss": q_loss.item(), "actor/bc_loss": bc_loss.item(),
                              "actor/q_mean": q.mean().item(), "actor/mse": (mean - actions).square().mean().item()}


def sample_gaussian(mean: torch.Tensor, temperature: float, generator: torch.Generator | None) -> torch.Tensor:
    if temperature <= 0:
        return mean
    return mean + temperature * torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)


class BaselineAgent:
    """Networks in `self.nets` (trained), target copies in `self.targets`; one Adam over `self.nets`.

    Subclasses build their networks in `build()` and define `losses(batch) -> (total, info)`,
    `act(...)` and, if they have targets, `update_targets()`, which runs between the backward pass and
    the optimiser step: Polyak averaging reads the pre-step online weights, as OGBench's agents do.
    """

    name = "baseline"

    def __init__(self, obs_dim: int, action_dim: int, cfg, device: str | torch.device = "cpu", seed: int = 0):
        cfg.validate()
        torch.manual_seed(seed)
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        self.device = torch.device(device)
        self.nets = nn.ModuleDict()
        self.targets = nn.ModuleDict()
        self.build()
        self.nets.to(self.device)
        self.targets.to(self.device).requires_grad_(False)
        self.opt = torch.optim.Adam(self.nets.parameters(), lr=cfg.lr)
        self.step = 0

    def build(self) -> None:
        raise NotImplementedError

    def losses(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        raise NotImplementedError

    def update_targets(self) -> None:
        pass

    def to_tensors(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return to_device(batch, self.device)

    def update(self, batch: dict[str, np.ndarray] | dict[str, torch.Tensor]) -> dict[str, float]:
        b = batch if isinstance(next(iter(batch.values())), torch.Tensor) else self.to_tensors(batch)
        loss, info = self.losses(b)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.update_targets()
        self.opt.step()
        self.step += 1
        info["total/loss"] = loss.item()
        return info

    def flat_output(self, actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """Flat agents expose no subgoals: (B, 0, .) latents and subgoals."""
        b = actions.shape[0]
        return {"actions": actions.clamp(-1.0, 1.0), "latents": actions.new_zeros(b, 0, 0),
                "subgoals": actions.new_zeros(b, 0, self.obs_dim)}

    def modules(self) -> dict[str, nn.Module]:
        return {**dict(self.nets.items()), **{f"target_{k}": m for k, m in self.targets.items()}}

    def state_dict(self) -> dict[str, Any]:
        return {"nets": self.nets.state_dict(), "targets": self.targets.state_dict(),
                "opt": self.opt.state_dict(), "step": self.step}

    def load_state_dict(self, state: dict[str, Any], with_optimizers: bool = True) -> None:
        self.nets.load_state_dict(state["nets"])
        self.targets.load_state_dict(state["targets"])
        if with_optimizers:
            self.opt.load_state_dict(state["opt"])
        self.step = int(state["step"])
