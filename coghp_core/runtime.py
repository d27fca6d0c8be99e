"""Deployment runtime: load an exported policy and map (observation, goal) -> action and subgoals.

This is what the ROS node calls. For CoGHP it rebuilds only the acting networks (goal
representation, policy, subgoal decoder) and, for the mixer backbone, acts through a flattened
batch-1 forward whose results are bitwise those of the eager modules (see `_FastCoGHPActor`);
the baselines act through their own agent class. It runs in `torch.inference_mode` on a
preallocated input buffer, and is single-threaded by default so that a controller's latency is
predictable. `act(..., decode_subgoals=False)` skips the subgoal decoder for callers that do not
show subgoals.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from coghp_core.agents import agent_entry
from coghp_core.agents.coghp import ChainOfGoalsPolicy, CoGHPConfig, from_generation_order
from coghp_core.backends import BACKENDS
from coghp_core.errors import CheckpointError, CoGHPError
from coghp_core.nets.heads import MixtureHead, mixture_select
from coghp_core.nets.mlp import MLP, Encoder
from coghp_core.policy_format import META_NAME, PolicyMeta, read_policy
from coghp_core.shipped import resolve_policy
from coghp_core.threads import governor_for


@dataclass(frozen=True)
class PolicyOutput:
    action: np.ndarray  # (action_dim,) float32, clipped to the action bounds
    subgoals: np.ndarray | None  # (H, obs_dim) decoded subgoal states, far -> near (row 0 = z_H);
    # None when `Policy.act(..., decode_subgoals=False)` skipped the decoder
    latents: np.ndarray  # (H, feature_dim), far -> near


class _PhiOnly(nn.Module):
    """Stands in for the value network inside `ChainOfGoalsPolicy.embed`: only phi is needed to act."""

    def __init__(self, obs_dim: int, cfg: CoGHPConfig):
        super().__init__()
        self.goal_rep = Encoder(2 * obs_dim, cfg.hidden_dims, cfg.feature_dim, gelu=cfg.gelu,
                                ln_eps=cfg.layer_norm_eps)

    def phi(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return self.goal_rep(torch.cat([states, goals], dim=-1))


Actor = Callable[[torch.Tensor, torch.Tensor, float, torch.Generator], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]


class _CoGHPActor:
    """CoGHP's acting networks only (no value heads, no optimiser state): the deployment path."""

    def __init__(self, meta: PolicyMeta, cfg: CoGHPConfig):
        self.cfg = cfg
        self.phi = _PhiOnly(meta.obs_dim, cfg)
        self.policy = ChainOfGoalsPolicy(meta.obs_dim, meta.action_dim, cfg)
        self.decoder = MLP(cfg.feature_dim, cfg.decoder_hidden_dims, meta.obs_dim, gelu=cfg.gelu,
                           ln_eps=cfg.layer_norm_eps)
        self.modules = {"goal_rep": self.phi.goal_rep, "policy": self.policy, "decoder": self.decoder}

    def __call__(self, obs, goal, temperature, gen):
        e_o, e_g = self.policy.embed(obs, goal, self.phi)
        _, filled, action = self.policy.generate(e_o, e_g, temperature, gen)
        latents = from_generation_order(filled, self.cfg.generation_order)
        return action, latents, self.decoder(latents)


# ---- the batch-1 fast path ------------------------------------------------------------------------
#
# At batch 1 a CoGHP action is ~25 small matmuls and ~60 other operators, so the eager modules
# spend much of their time in per-operator and Python module overhead. `_FastCoGHPActor` takes the
# same weights as plain tensors once and runs a functional forward with fewer operators, using the
# same kernels in the same layouts (addmm, the in-place GELU kernel, layer_norm), so its results
# are bitwise those of the eager modules and of `CoGHPAgent.act` at batch 1 (tests/test_runtime_fast.py):
# - e_o(s) and phi([s; g]) (or e_o(g)) share one GELU call per layer (elementwise, so exact);
# - no nn.Module calls, activations in place, the input in one preallocated buffer, the tokens
#   built once and the subgoal slots filled in place, the mixer's token MLP without copies;
# - the subgoal decoder can be skipped (`Policy.act(..., decode_subgoals=False)`).
# The matmuls keep eager mode's layouts (weights as transposed views, the causal mixer as a
# (T, T) @ (1, T, F) matmul), because another layout takes another BLAS path and rounds
# differently. Tried and dropped for that reason: stacking phi and e_o into one batched matmul
# (7 % faster, bitwise equal at width 512 but not at width 32), folding LayerNorm affines or the
# causal matrix into the next weights and computing GELU from erf (exact in real arithmetic,
# but actions moved by up to 2e-6 through cancellation in the 512-term sums).


@dataclass
class _Dense:
    wt: torch.Tensor  # (in, out): a transposed view of the (out, in) weight, as nn.Linear uses it
    b: torch.Tensor  # (out,)
    gelu: str | None  # activation after the matmul: "tanh", "none" (erf) or None
    ln: tuple[torch.Tensor, torch.Tensor, float] | None  # LayerNorm (weight, bias, eps) after it


def _compile_mlp(mlp: MLP) -> list[_Dense]:
    """An OGBench-style MLP (Linear [-> GELU [-> LayerNorm]])* as `_Dense` layers."""
    layers: list[_Dense] = []
    for m in mlp.net:
        if isinstance(m, nn.Linear):
            # A transposed view, as nn.Linear passes it: a contiguous copy would take another BLAS
            # path with another summation order.
            layers.append(_Dense(m.weight.detach().clone().T, m.bias.detach().clone(), None, None))
        elif isinstance(m, nn.GELU) and layers[-1].gelu is None:
            layers[-1].gelu = m.approximate
        elif isinstance(m, nn.LayerNorm) and layers[-1].gelu is not None and layers[-1].ln is None:
            layers[-1].ln = (m.weight.detach().clone(), m.bias.detach().clone(), m.eps)
        else:
            raise TypeError(f"unexpected module {type(m).__name__} in an MLP")
    return layers


def _run_mlp(x: torch.Tensor, layers: list[_Dense]) -> torch.Tensor:
    ln = torch.nn.functional.layer_norm
    for L in layers:
        x = torch.addmm(L.b, x, L.wt)
        if L.gelu is not None:
            torch.ops.aten.gelu_(x, approximate=L.gelu)  # in place, the same kernel as nn.GELU
        if L.ln is not None:
            x = ln(x, L.ln[0].shape, *L.ln)
    return x


def _run_mlp_pair(xa: torch.Tensor, xb: torch.Tensor, la: list[_Dense], lb: list[_Dense]) -> torch.Tensor:
    """Two same-shaped MLPs on one row each, returned stacked (2, out): each matmul separately (its
    own BLAS call, as eager), but one GELU call for both rows, which is elementwise and so gives the
    same numbers while paying oneDNN's per-call overhead once."""
    ln = torch.nn.functional.layer_norm
    for A, B in zip(la, lb, strict=True):
        out = torch.empty(2, A.wt.shape[1])
        torch.addmm(A.b, xa, A.wt, out=out[0:1])
        torch.addmm(B.b, xb, B.wt, out=out[1:2])
        if A.gelu is not None:
            torch.ops.aten.gelu_(out, approximate=A.gelu)
        xa, xb = out[0:1], out[1:2]
        if A.ln is not None:
            xa, xb = ln(xa, A.ln[0].shape, *A.ln), ln(xb, B.ln[0].shape, *B.ln)
    return out if A.ln is None else torch.cat([xa, xb])


def _pairable(la: list[_Dense], lb: list[_Dense]) -> bool:
    return len(la) == len(lb) and all(A.wt.shape[1] == B.wt.shape[1] and A.gelu == B.gelu
                                      and (A.ln is None) == (B.ln is None) for A, B in zip(la, lb))


def _length_normalize(x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """`nets.mlp.length_normalize`, in place."""
    n = torch.linalg.vector_norm(x, dim=-1, keepdim=True).add_(eps)
    return x.div_(n).mul_(math.sqrt(x.shape[-1]))


@dataclass
class _MixerBlockW:
    ln1: tuple[torch.Tensor, torch.Tensor, float] | None
    w1: torch.Tensor  # (token_hidden, T)
    b1: torch.Tensor  # (token_hidden,)
    gelu1: str
    w2: torch.Tensor  # (T, token_hidden)
    b2: torch.Tensor  # (T,)
    m: torch.Tensor | None  # the causal mixer matrix (T, T); None = identity
    ln2: tuple[torch.Tensor, torch.Tensor, float] | None
    c1: list[_Dense]  # channel MLP


def _compile_mixer(block) -> _MixerBlockW:
    def ln(m):
        return None if isinstance(m, nn.Identity) else (m.weight.detach().clone(), m.bias.detach().clone(), m.eps)

    lin1, gelu, lin2 = list(block.token_mlp)
    m = block.causal.matrix()
    ch = [_Dense(lin.weight.detach().clone().T, lin.bias.detach().clone(), None, None)
          for lin in (block.channel_mlp[0], block.channel_mlp[2])]
    ch[0].gelu = block.channel_mlp[1].approximate
    return _MixerBlockW(ln(block.norm1), lin1.weight.detach().clone(), lin1.bias.detach().clone(),
                        gelu.approximate, lin2.weight.detach().clone(), lin2.bias.detach().clone(),
                        None if m is None else m.detach().clone(), ln(block.norm2), ch)


def _run_mixer(x: torch.Tensor, blocks: list[_MixerBlockW]) -> torch.Tensor:
    """`MixerBackbone` on one sample's tokens x: (T, F) (not modified), with the same matmul
    layouts as the eager block (so the same BLAS calls and the same rounding)."""
    ln, linear = torch.nn.functional.layer_norm, torch.nn.functional.linear
    for blk in blocks:
        y = ln(x, x.shape[-1:], blk.ln1[0], blk.ln1[1], blk.ln1[2]) if blk.ln1 else x
        h = linear(y.T, blk.w1, blk.b1)  # the token MLP on y^T: (F, token_hidden)
        torch.ops.aten.gelu_(h, approximate=blk.gelu1)
        y = linear(h, blk.w2, blk.b2).T  # (T, F)
        x = x + (y if blk.m is None else torch.matmul(blk.m, y[None])[0])  # eager: (T, T) @ (1, T, F)
        y = ln(x, x.shape[-1:], blk.ln2[0], blk.ln2[1], blk.ln2[2]) if blk.ln2 else x
        x = x + _run_mlp(y, blk.c1)
    return x


class _FastCoGHPActor:
    """The batch-1 acting path of `_CoGHPActor` as a flat functional forward (same results to rounding)."""

    def __init__(self, slow: "_CoGHPActor"):
        cfg, pol = slow.cfg, slow.policy
        if cfg.backbone != "mixer":
            raise TypeError("the fast path supports the mixer backbone only")
        self.cfg, self.h = cfg, cfg.num_subgoals
        self.state_encoder = _compile_mlp(pol.state_encoder.mlp)
        self.separate = cfg.goal_encoding == "separate"
        self.goal_rep = None if self.separate else _compile_mlp(slow.phi.goal_rep.mlp)
        self.pair = _pairable(self.state_encoder, self.state_encoder if self.separate else self.goal_rep)
        self.blocks = [_compile_mixer(b) for b in pol.backbone.blocks]
        self.init_tokens = pol.init_tokens.detach().clone()
        self.subgoal_head = _compile_mlp(pol.subgoal_head.net)
        self.mixture = pol.subgoal_head if isinstance(pol.subgoal_head, MixtureHead) else None
        self.action_head = _compile_mlp(pol.action_head.net)
        self.decoder = _compile_mlp(slow.decoder)
        self.obs_dim = slow.decoder.out_dim

    def __call__(self, obs: torch.Tensor, goal: torch.Tensor, temperature: float, gen: torch.Generator,
                 decode: bool = True):
        """obs, goal: (1, D). Returns action (1, A), latents (1, H, F) far->near, subgoals (1, H, D) or None."""
        return self.run(torch.cat([obs, goal], dim=1), temperature, gen, decode)

    def run(self, obs_goal: torch.Tensor, temperature: float, gen: torch.Generator, decode: bool = True):
        """The same, from one (1, 2 D) buffer [s, g]."""
        h, d = self.h, self.obs_dim
        obs = obs_goal[:, :d]
        second, x2 = (self.state_encoder, obs_goal[:, d:]) if self.separate else (self.goal_rep, obs_goal)
        if self.pair:  # e_o and e_g together, (2, F)
            e = _length_normalize(_run_mlp_pair(obs, x2, self.state_encoder, second))
        else:
            e = torch.cat([_length_normalize(_run_mlp(obs, self.state_encoder)),
                           _length_normalize(_run_mlp(x2, second))])
        tokens = torch.cat([e, self.init_tokens])  # (H + 3, F): e_o, e_g, slots in generation order, action slot
        for j in range(h):
            z = _run_mlp(_run_mixer(tokens, self.blocks)[2 + j:3 + j], self.subgoal_head)
            if self.mixture is not None:  # as the eager head: the heaviest component, or one drawn
                z = mixture_select(*self.mixture.split(z), temperature, gen)
            elif temperature > 0:
                z = z + temperature * torch.randn(z.shape, generator=gen, dtype=z.dtype)
            tokens[2 + j] = z[0]
        action = _run_mlp(_run_mixer(tokens, self.blocks)[2 + h:3 + h], self.action_head)
        if temperature > 0:
            action = action + temperature * torch.randn(action.shape, generator=gen, dtype=action.dtype)
        latents = tokens[2:2 + h]  # generation order
        if self.cfg.generation_order != "reverse":
            latents = latents.flip(0)
        subgoals = _run_mlp(latents, self.decoder)[None] if decode and h else (
            latents.new_zeros(1, 0, self.obs_dim) if decode else None)
        return action, latents[None], subgoals


class _AgentActor:
    """Any other registered agent (the baselines), rebuilt whole and acting through its own `act`."""

    def __init__(self, meta: PolicyMeta, agent_name: str, config: dict):
        from coghp_core.agents import get_agent

        agent_cls, cfg_cls = get_agent(agent_name)
        self.agent = agent_cls(meta.obs_dim, meta.action_dim, cfg_cls.from_dict(config))
        self.modules = {k: m for k, m in self.agent.modules().items() if not k.startswith("target")}

    def __call__(self, obs, goal, temperature, gen):
        out = self.agent.act(obs, goal, temperature, gen)
        return out["actions"], out["latents"], out["subgoals"]


def _check_output_shapes(meta: PolicyMeta, actor: Actor) -> None:
    """One probe forward: the networks must make what policy.json promises (H, feature_dim, action_dim)."""
    zeros = torch.zeros(1, meta.obs_dim)
    with torch.inference_mode():
        action, latents, subgoals = actor(zeros, zeros, 0.0, torch.Generator())
    h = meta.num_subgoals
    checks = [("action_dim", meta.action_dim, action.shape[-1]), ("num_subgoals", h, subgoals.shape[1]),
              ("feature_dim", meta.feature_dim, latents.shape[2] if h else meta.feature_dim)]
    for name, promised, made in checks:
        if promised != made:
            raise CheckpointError(f"policy.json says {name} {promised}, its networks make {made}: "
                                  "policy.json and the weights disagree; re-export the policy")


class Policy:
    def __init__(self, meta: PolicyMeta, actor: Actor, state: dict[str, torch.Tensor], num_threads: int | None = 1,
                 fast: bool = True, exact: bool = True):
        # coghp_core.threads' policy (0: a governor timed on `act`); None: the caller runs its own.
        self._governor = None if num_threads is None else governor_for(num_threads)
        self.meta, self._actor = meta, actor
        stray = sorted({k.split(".")[0] for k in state} - set(actor.modules))
        if stray:
            raise CheckpointError(f"policy weights hold networks {', '.join(stray)} that a {meta.agent} policy does "
                                  "not have: weights and policy.json come from different exports; re-export")
        for prefix, module in actor.modules.items():
            sub = {k[len(prefix) + 1:]: v for k, v in state.items() if k.startswith(prefix + ".")}
            try:
                module.load_state_dict(sub)
            except RuntimeError as exc:
                first = str(exc).splitlines()[0][:160]
                raise CheckpointError(f"policy weights do not match policy.json ({first})") from None
            module.eval()
        _check_output_shapes(meta, actor)
        # CoGHP acts through the flattened batch-1 forward unless asked not to (or its backbone has none).
        self._fast = None
        # The batch-1 fast path covers the mixer backbone (the paper's), with either subgoal head.
        if fast and isinstance(actor, _CoGHPActor) and actor.cfg.backbone == "mixer":
            with torch.no_grad():
                self._fast = _FastCoGHPActor(actor)
        self._exact = exact
        # One (1, obs_dim + goal_dim) input buffer; obs and goal are views of it.
        self._obs_goal = torch.zeros(1, meta.obs_dim + meta.goal_dim)
        self._obs, self._goal = self._obs_goal[:, :meta.obs_dim], self._obs_goal[:, meta.obs_dim:]
        self._obs_np, self._goal_np = self._obs.numpy(), self._goal.numpy()  # views: numpy writes are cheaper
        self._low = np.asarray(meta.action_low, dtype=np.float32)
        self._high = np.asarray(meta.action_high, dtype=np.float32)
        self._gen = torch.Generator()

    @classmethod
    def load(cls, path: str | Path, num_threads: int | None = 1, fast: bool = True, exact: bool = True,
             backend: str = "torch") -> "Policy":
        """Load an exported policy directory, or a shipped policy by name (`coghp_core.shipped_policies()`,
        e.g. "pointmaze-medium-navigate"); every failure is a one-line CheckpointError.

        `num_threads` follows `coghp_core.threads`: N > 0 fixes torch at N threads (1, the default,
        keeps a controller's latency predictable), 0 follows the machine's load, None leaves torch's
        setting alone (for a caller that runs its own thread policy).

        CoGHP policies act through a flattened batch-1 forward that gives the same numbers as the
        eager modules (and as `CoGHPAgent.act`); `fast=False` uses the eager modules instead.
        `exact=False` (CoGHP, erf-GELU policies only) swaps oneDNN's erf-GELU kernel, which costs
        about 7 us of fixed overhead per call, for ATen's vectorised one during `act`: about
        0.2 ms less per action for the shipped pointmaze policy, but the two kernels round
        differently (actions moved by up to 4e-6 there). It toggles torch's global oneDNN flag
        for the duration of the call, so do not run other torch work on other threads meanwhile.

        `backend="onnx"` acts through onnxruntime on POLICY_DIR/policy.onnx (`coghp export --onnx`;
        CoGHP, temperature 0 only); torch stays the reference. `"onnx-int8"` runs its int8 twin,
        POLICY_DIR/policy.int8.onnx (`--onnx-int8`), whose actions are close but not equal: evaluate it.
        """
        if backend not in BACKENDS:
            raise CheckpointError(f"backend '{backend}' is not one of: {', '.join(BACKENDS)}")
        path = resolve_policy(path)
        if backend != "torch":
            from coghp_core.onnx_backend import GRAPHS, OnnxPolicy  # onnxruntime only when asked for

            return OnnxPolicy.load(path, num_threads=num_threads or 1, model=Path(path) / GRAPHS[backend])
        meta, state = read_policy(path)
        try:
            entry = agent_entry(meta.agent)
            actor = (_CoGHPActor(meta, entry.config.from_dict(meta.config)) if entry.lean_export
                     else _AgentActor(meta, meta.agent, meta.config))
        except CoGHPError as exc:
            raise CheckpointError(f"{Path(path) / META_NAME}: {exc}") from None
        return cls(meta, actor, state, num_threads, fast, exact)

    @property
    def obs_dim(self) -> int:
        return self.meta.obs_dim

    @property
    def action_dim(self) -> int:
        return self.meta.action_dim

    @property
    def num_subgoals(self) -> int:
        return self.meta.num_subgoals

    def goal_from_xy(self, x: float, y: float) -> np.ndarray:
        if self.meta.xy_indices is None:
            raise ValueError(f"{self.meta.env_name} is not a navigation policy: it needs a full goal state, not x, y")
        goal = np.asarray(self.meta.goal_template, dtype=np.float32).copy()
        goal[self.meta.xy_indices[0]], goal[self.meta.xy_indices[1]] = x, y
        return goal

    @torch.inference_mode()
    def act(self, observation: np.ndarray, goal: np.ndarray, temperature: float = 0.0,
            rng: np.random.Generator | None = None, decode_subgoals: bool = True) -> PolicyOutput:
        """One control step. Inputs are assumed validated (finite, right length) by the caller.

        `decode_subgoals=False` skips the subgoal decoder (the output's `subgoals` is then None);
        the action and latents are the same either way.
        """
        start = time.perf_counter()
        self._obs_np[0] = observation
        self._goal_np[0] = goal
        if temperature > 0 and rng is not None:
            self._gen.manual_seed(int(rng.integers(2**63 - 1)))
        if self._fast is not None:
            if self._exact:
                action, latents, subgoals = self._fast.run(self._obs_goal, temperature, self._gen, decode_subgoals)
            else:
                was = torch._C._get_mkldnn_enabled()
                torch._C._set_mkldnn_enabled(False)  # ATen's erf-GELU kernel instead of oneDNN's
                try:
                    action, latents, subgoals = self._fast.run(self._obs_goal, temperature, self._gen, decode_subgoals)
                finally:
                    torch._C._set_mkldnn_enabled(was)
        else:
            action, latents, subgoals = self._actor(self._obs, self._goal, temperature, self._gen)
        act = np.clip(action[0].numpy(), self._low, self._high).astype(np.float32)
        sub = subgoals[0].numpy().copy() if decode_subgoals else None
        if self._governor is not None:
            self._governor.observe(time.perf_counter() - start)
        return PolicyOutput(action=act, subgoals=sub, latents=latents[0].numpy().copy())

    @torch.inference_mode()
    def act_batch(self, observations: np.ndarray, goals: np.ndarray, temperature: float = 0.0,
                  generator: torch.Generator | None = None) -> dict[str, np.ndarray]:
        """Many control steps at once, through the eager networks (what `coghp eval POLICY_DIR` runs):
        {"actions": (B, A) clipped to the bounds, "latents": (B, H, F), "subgoals": (B, H, obs_dim)}."""
        obs = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        goal = torch.as_tensor(np.asarray(goals, dtype=np.float32))
        action, latents, subgoals = self._actor(obs, goal, temperature, generator or self._gen)
        return {"actions": np.clip(action.numpy(), self._low, self._high).astype(np.float32),
                "latents": latents.numpy(), "subgoals": subgoals.numpy()}
