"""CoGHP: Chain-of-Goals Hierarchical Policy (ICML 2026), in PyTorch.

One MLP-Mixer policy autoregressively generates H latent subgoals, farthest first (z_H ... z_1),
then the primitive action, over the tokens [e_o, e_g, z_H..z_1 slots, action slot]. A shared
goal-conditioned value V(s, phi([s; g])) (two heads, Polyak target, expectile loss) gives every
step its advantage weight:

    subgoal i:  A^h = V(s_i, g) - V(s, g)
                loss  -lambda_h * gamma_h^(i-1) * E[exp(beta A^h) log pi(phi([s; s_i]) | ...)]
    action:     A^l = V(s', s_1) - V(s, s_1)      loss  -lambda_l * E[exp(beta A^l) log pi(a | ...)]

Teacher forcing: the ground-truth latents phi([s; s_i]) fill the subgoal slots. The target value
is a Polyak copy of the value heads read through the online phi (Eq. 9). Two update schemes
(`update_scheme`):

    alternating (the paper, "first update V_psi, then fix the value function and train the policy"):
        an Adam step on the value loss, then an Adam step on the policy losses with all of V_psi,
        phi included, frozen: actor gradients never move phi.
    joint (the authors' released code): one Adam over every parameter, one step on the summed
        value and policy losses, everything computed from the pre-step parameters (Polyak too);
        actor gradients reach phi through e_g and the teacher-forced tokens.

A subgoal decoder (latent -> state, trained on detached latents) makes every generated subgoal
visible in state space without changing behaviour.
"""
from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from coghp_core.agents.batch import to_device
from coghp_core.errors import CheckpointError, ConfigError
from coghp_core.nets.heads import GaussianHead, MixtureHead, gaussian_log_prob, mixture_log_prob, mixture_select
from coghp_core.nets.mixer import CAUSAL_MIXERS, MixerBackbone
from coghp_core.nets.mlp import MLP, Encoder
from coghp_core.nets.transformer import TransformerBackbone
from coghp_core.nets.value import GoalConditionedValue, expectile_loss, polyak_update

BACKBONES = ("mixer", "transformer")
ORDERS = ("reverse", "forward")
GOAL_ENCODINGS = ("concat", "separate")
PRECISIONS = ("fp32", "bf16")
UPDATE_SCHEMES = ("alternating", "joint")


@dataclass
class CoGHPConfig:
    """Every CoGHP hyperparameter and ablation switch (defaults: the paper's navigation-medium row)."""

    # Optimisation.
    lr: float = 3e-4
    batch_size: int = 256
    discount: float = 0.99  # 0.995 on giant mazes
    tau: float = 0.005  # Polyak rate of the target value
    expectile: float = 0.7
    update_scheme: str = "alternating"  # "alternating" (the paper) | "joint" (the authors' code); see the module doc
    # Architecture.
    hidden_dims: tuple[int, ...] = (512, 512, 512)  # value, encoders and heads
    feature_dim: int = 32  # token width = phi / e_o / subgoal latent dimension
    mixer_hidden: int = 32  # token- and channel-mixing MLP width
    num_mixer_blocks: int = 1
    backbone: str = "mixer"  # "mixer" | "transformer" (ablation)
    transformer_layers: int = 2
    causal_mixer: str = "learnable"  # see coghp_core.nets.mixer: learnable | fixed | none | transposed | full
    mixer_layer_norm: bool = True  # the paper's block; the reference code has none (False)
    goal_encoding: str = "concat"  # e_g = phi([s; g]) ("concat", navigation) or feature MLP of g ("separate")
    decoder_hidden_dims: tuple[int, ...] = (256, 256)
    layer_norm_eps: float = 1e-5  # torch's default; Flax's, so the authors' code's, is 1e-6
    # GELU: "none" is the exact (erf) GELU of the paper's definition, and 4x faster per call here than
    # "tanh", the approximation (Flax's default, so the JAX reference code's); they differ by < 5e-4.
    gelu: str = "none"
    # Method.
    num_subgoals: int = 1  # H (0..10)
    # K: 1 is the paper's Gaussian subgoal head; K > 1 a mixture of K unit-variance Gaussians (not in the
    # paper: multimodal subgoals), whose heaviest component is the subgoal at temperature 0.
    subgoal_components: int = 1
    subgoal_steps: int = 25  # k
    generation_order: str = "reverse"  # z_H first ("reverse", the paper) or z_1 first ("forward")
    teacher_forcing: bool = True
    subgoal_alpha: float = 3.0  # beta for the subgoal losses
    action_alpha: float = 3.0  # beta for the action loss
    adv_clip: float = 100.0  # clip of exp(beta * A)
    subgoal_weight: float = 0.04  # lambda_h (= 1 / k in the paper's table)
    subgoal_loss_mean: bool = False  # divide the summed subgoal loss by H (the authors' code); Eq. 8 sums
    subgoal_discount: float = 0.8  # gamma_h; the nearest subgoal has weight 1
    action_weight: float = 1.0  # lambda_l
    # Value goal sampling (actor goals are uniform future states of the trajectory).
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3
    # Execution.
    precision: str = "fp32"  # "bf16": autocast matmuls in bf16, losses in fp32

    def validate(self) -> "CoGHPConfig":
        choices = {"gelu": ("tanh", "none"), "backbone": BACKBONES, "causal_mixer": CAUSAL_MIXERS,
                   "generation_order": ORDERS, "goal_encoding": GOAL_ENCODINGS, "precision": PRECISIONS,
                   "update_scheme": UPDATE_SCHEMES}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name}={getattr(self, name)!r} is not one of {', '.join(allowed)}")
        if not 0 <= self.num_subgoals <= 10:
            raise ConfigError(f"num_subgoals must be in 0..10, got {self.num_subgoals}")
        if not 1 <= self.subgoal_components <= 16:
            raise ConfigError(f"subgoal_components must be in 1..16, got {self.subgoal_components}")
        if self.subgoal_components > 1 and not self.teacher_forcing:
            raise ConfigError("a mixture subgoal head (subgoal_components > 1) needs teacher_forcing=true")
        if self.subgoal_steps < 1 or self.batch_size < 1 or self.feature_dim < 1:
            raise ConfigError("subgoal_steps, batch_size and feature_dim must be positive")
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CoGHPConfig":
        from coghp_core.config import from_dict  # the typed config base shared by every agent

        values = {k: v for k, v in d.items() if k not in LEGACY_KEYS}
        # Runs saved before the `gelu` field existed were trained with the exact erf GELU.
        values.setdefault("gelu", "none")
        return from_dict(cls, values)


# Keys of configs saved by earlier versions, ignored on load. `actor_grad_to_phi` belonged to the removed
# two-optimiser update (phi in both a value and an actor Adam); acting is unaffected by it.
LEGACY_KEYS = ("actor_grad_to_phi",)


class ChainOfGoalsPolicy(nn.Module):
    """The MLP-Mixer policy: encoders, learnable initial tokens, backbone, subgoal/action heads."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: CoGHPConfig):
        super().__init__()
        f, h = cfg.feature_dim, cfg.num_subgoals
        self.cfg = cfg
        self.num_tokens = h + 3
        self.state_encoder = Encoder(obs_dim, cfg.hidden_dims, f, gelu=cfg.gelu,
                                     ln_eps=cfg.layer_norm_eps)  # e_o (and e_g for "separate")
        # z~_1..H slots in generation order, then z~_a.
        self.init_tokens = nn.Parameter(torch.randn(h + 1, f) * 0.1)
        if cfg.backbone == "mixer":
            self.backbone = MixerBackbone(self.num_tokens, f, cfg.num_mixer_blocks, cfg.mixer_hidden, cfg.mixer_hidden,
                                          cfg.causal_mixer, cfg.mixer_layer_norm, cfg.gelu, cfg.layer_norm_eps)
        else:
            self.backbone = TransformerBackbone(self.num_tokens, f, cfg.transformer_layers)
        self.subgoal_head = (GaussianHead(f, cfg.hidden_dims, f, cfg.gelu) if cfg.subgoal_components == 1
                             else MixtureHead(f, cfg.hidden_dims, f, cfg.subgoal_components, cfg.gelu))
        self.action_head = GaussianHead(f, cfg.hidden_dims, action_dim, cfg.gelu)

    def embed(self, obs: torch.Tensor, goal: torch.Tensor,
              value: GoalConditionedValue) -> tuple[torch.Tensor, torch.Tensor]:
        e_o = self.state_encoder(obs)
        e_g = value.phi(obs, goal) if self.cfg.goal_encoding == "concat" else self.state_encoder(goal)
        return e_o, e_g

    def tokens(self, e_o: torch.Tensor, e_g: torch.Tensor, filled: torch.Tensor) -> torch.Tensor:
        """(B, T, F) sequence with the first `filled.shape[1]` subgoal slots filled (generation order)."""
        b, j = e_o.shape[0], filled.shape[1]
        rest = self.init_tokens[j:].unsqueeze(0).expand(b, -1, -1)
        return torch.cat([e_o.unsqueeze(1), e_g.unsqueeze(1), filled, rest.to(e_o.dtype)], dim=1)

    def teacher_forced_heads(self, e_o: torch.Tensor, e_g: torch.Tensor, gen_latents: torch.Tensor):
        """All H + 1 generation steps in one backbone call, slots filled with ground-truth latents.

        gen_latents: (B, H, F) in generation order. Returns the subgoal head's output in generation
        order (Gaussian: means (B, H, F); mixture: means (B, H, K, F) and logits (B, H, K)) and the
        action mean (B, A).
        """
        b, h = gen_latents.shape[:2]
        steps = [self.tokens(e_o, e_g, gen_latents[:, :j]) for j in range(h + 1)]
        out = self.backbone(torch.cat(steps, dim=0)).view(h + 1, b, self.num_tokens, -1)
        # Step j reads the hidden state at slot j (position 2 + j); the action step at position H + 2.
        idx = torch.arange(h + 1, device=out.device)  # CPU indices would cost an H2D copy (a sync) on CUDA
        picked = out[idx, :, 2 + idx].transpose(0, 1)  # (B, H + 1, F)
        sub = self.subgoal_head(picked[:, :h])
        return sub, self.action_head(picked[:, h])

    def teacher_forced(self, e_o: torch.Tensor, e_g: torch.Tensor,
                       gen_latents: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Like `teacher_forced_heads`, with each subgoal as generation picks it at temperature 0 (B, H, F)."""
        sub, action = self.teacher_forced_heads(e_o, e_g, gen_latents)
        return (sub if self.cfg.subgoal_components == 1 else mixture_select(*sub)), action

    def generate(self, e_o: torch.Tensor, e_g: torch.Tensor, temperature: float = 0.0,
                 generator: torch.Generator | None = None, grad_through_samples: bool = False,
                 subgoal_noise: float = 0.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Autoregressive generation. Returns (subgoal means, subgoal samples, action mean + noise).

        Latent means/samples are (B, H, F) in generation order. With temperature 0 the samples are
        the means (OGBench's deterministic evaluation). `subgoal_noise` > 0 adds N(0, sigma^2) to
        every generated latent before later steps and the action see it (the paper's "-noise"
        ablation).
        """
        b, h = e_o.shape[0], self.cfg.num_subgoals
        filled = e_o.new_zeros(b, 0, e_o.shape[-1])
        means = []
        for j in range(h):
            hid = self.backbone(self.tokens(e_o, e_g, filled))[:, 2 + j]
            if self.cfg.subgoal_components == 1:
                mean = self.subgoal_head(hid)
                z = mean
                if temperature > 0:
                    z = mean + temperature * torch.randn(mean.shape, generator=generator, dtype=mean.dtype,
                                                         device=mean.device)
            else:
                mix = self.subgoal_head(hid)
                mean = mixture_select(*mix)
                z = mixture_select(*mix, temperature, generator) if temperature > 0 else mean
            if subgoal_noise > 0:
                z = z + subgoal_noise * torch.randn(z.shape, generator=generator, dtype=z.dtype, device=z.device)
            means.append(mean)
            filled = torch.cat([filled, (z if grad_through_samples else z.detach()).unsqueeze(1)], dim=1)
        hid = self.backbone(self.tokens(e_o, e_g, filled))[:, 2 + h]
        action = self.action_head(hid)
        if temperature > 0:
            action = action + temperature * torch.randn(action.shape, generator=generator, dtype=action.dtype,
                                                        device=action.device)
        sub_means = torch.stack(means, dim=1) if h else filled
        return sub_means, filled, action


def to_generation_order(far_to_near: torch.Tensor, order: str) -> torch.Tensor:
    return far_to_near if order == "reverse" else far_to_near.flip(1)


def from_generation_order(gen: torch.Tensor, order: str) -> torch.Tensor:
    return gen if order == "reverse" else gen.flip(1)


class CoGHPAgent:
    """Networks, optimisers and the CoGHP update. Batches come from `GoalSampler.sample`."""

    name = "coghp"

    def __init__(self, obs_dim: int, action_dim: int, cfg: CoGHPConfig, device: str | torch.device = "cpu",
                 seed: int = 0):
        cfg.validate()
        torch.manual_seed(seed)
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        self.device = torch.device(device)
        self.value = GoalConditionedValue(obs_dim, cfg.feature_dim, cfg.hidden_dims, cfg.hidden_dims,
                                          gelu=cfg.gelu, ln_eps=cfg.layer_norm_eps).to(self.device)
        self.target_heads = self.value.target_heads()
        self.policy = ChainOfGoalsPolicy(obs_dim, action_dim, cfg).to(self.device)
        self.decoder = MLP(cfg.feature_dim, cfg.decoder_hidden_dims, obs_dim, gelu=cfg.gelu,
                           ln_eps=cfg.layer_norm_eps).to(self.device)
        # Fused Adam: one kernel per step instead of a dozen elementwise ops per parameter.
        actor_params = [*self.policy.parameters(), *self.decoder.parameters()]
        if cfg.update_scheme == "joint":
            self.optimizers = {"joint": torch.optim.Adam([*self.value.parameters(), *actor_params], lr=cfg.lr,
                                                         fused=True)}
        else:
            self.optimizers = {"value": torch.optim.Adam(self.value.parameters(), lr=cfg.lr, fused=True),
                               "actor": torch.optim.Adam(actor_params, lr=cfg.lr, fused=True)}
        self.step = 0

    # ---- helpers -------------------------------------------------------------------------
    def autocast(self) -> contextlib.AbstractContextManager:
        if self.cfg.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def to_tensors(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return to_device(batch, self.device)

    @property
    def actor_optimizer(self) -> torch.optim.Optimizer:
        """The optimiser that steps the policy's parameters (the joint one under "joint")."""
        return self.optimizers.get("actor") or self.optimizers["joint"]

    # ---- losses --------------------------------------------------------------------------
    def value_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """IVL expectile loss; the expectile weight uses the target network's advantage.

        Targets: the Polyak heads over the online phi (no gradient); phi([s; g]) is evaluated once and
        shared by the online value (with gradient) and the target (detached).
        """
        obs, nxt, goals = b["observations"], b["next_observations"], b["value_goals"]
        n, g = obs.shape[0], self.cfg.discount
        with self.autocast():
            rep = self.value.phi(obs, goals)
            v = self.value.from_rep(obs, rep).float()
            with torch.no_grad():
                reps_t = torch.cat([self.value.phi(nxt, goals), rep.detach()])
                v_t = self.value.target(self.target_heads, torch.cat([nxt, obs]), None, reps_t).float()
        next_v_t, cur_v_t = v_t[:, :n], v_t[:, n:]
        q = b["rewards"] + g * b["masks"] * next_v_t.min(dim=0).values
        adv = q - cur_v_t.mean(dim=0)
        q_heads = b["rewards"] + g * b["masks"] * next_v_t  # each head regresses its own target
        loss = expectile_loss(adv, q_heads - v, self.cfg.expectile).mean(dim=1).sum()
        return loss, {"value/loss": loss.detach(), "value/v_mean": v.detach().mean(), "value/v_min": v.detach().min()}

    @torch.no_grad()
    def advantages(self, b: dict[str, torch.Tensor], phi_goal: torch.Tensor | None = None,
                   phi_near: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(A^h (B, H) far->near, A^l (B,)), from one batched call of the online value heads (mean).

        phi_goal = phi([s; g]) and phi_near = phi([s; s_1]) may be passed in when the actor's forward
        already computed them (e_g and the nearest target latent), so phi runs only on the inputs
        nobody else evaluates: [s_i; g] and [s'; s_1].
        """
        obs, nxt, goals, targets = b["observations"], b["next_observations"], b["actor_goals"], b["subgoal_targets"]
        bsz, h = obs.shape[0], targets.shape[1]
        nearest = targets[:, -1] if h else goals  # s_1, the action's goal
        sub_states = targets.transpose(0, 1).reshape(h * bsz, obs.shape[1])
        states = torch.cat([obs, sub_states, obs, nxt])
        with self.autocast():
            if phi_goal is None or phi_near is None:
                reps = self.value.phi(states, torch.cat([goals, goals.repeat(h, 1), nearest, nearest]))
            else:
                fresh = self.value.phi(torch.cat([sub_states, nxt]), torch.cat([goals.repeat(h, 1), nearest]))
                reps = torch.cat([phi_goal, fresh[:h * bsz], phi_near, fresh[h * bsz:]])
            v = self.value.from_rep(states, reps).float().mean(dim=0)
        v_sg = v[:bsz]
        v_sub = v[bsz:bsz + h * bsz].view(h, bsz).T
        v_s_near, v_next_near = v[bsz + h * bsz:bsz * (h + 2)], v[bsz * (h + 2):]
        return v_sub - v_sg[:, None], v_next_near - v_s_near

    def subgoal_weights(self) -> torch.Tensor:
        """gamma_h^(i-1) for i = H..1 (far->near): the nearest subgoal has weight 1."""
        i = torch.arange(self.cfg.num_subgoals, 0, -1, dtype=torch.float32, device=self.device)
        return self.cfg.subgoal_discount ** (i - 1)

    def actor_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg = self.cfg
        obs, goals, targets = b["observations"], b["actor_goals"], b["subgoal_targets"]
        h = targets.shape[1]
        # Under "alternating" V_psi (phi included) is fixed during the policy step; under "joint" actor
        # gradients reach phi through e_g and the teacher-forced tokens, as in the authors' code.
        phi_grad = contextlib.nullcontext() if cfg.update_scheme == "joint" else torch.no_grad()
        with self.autocast():
            with phi_grad:
                latents = self.value.phi(obs.unsqueeze(1).expand(-1, h, -1), targets)  # (B, H, F) far->near
                e_g = self.value.phi(obs, goals) if cfg.goal_encoding == "concat" else None
            e_o = self.policy.state_encoder(obs)
            if e_g is None:
                e_g = self.policy.state_encoder(goals)
            mixture = None
            if cfg.teacher_forcing:
                gen_latents = to_generation_order(latents, cfg.generation_order)
                sub_gen, act_mean = self.policy.teacher_forced_heads(e_o, e_g, gen_latents)
                if cfg.subgoal_components > 1:
                    mixture = tuple(from_generation_order(x.float(), cfg.generation_order) for x in sub_gen)
                    sub_gen = mixture_select(*sub_gen)
            else:
                sub_gen, _, act_mean = self.policy.generate(e_o, e_g, temperature=1.0, grad_through_samples=True)
            decoded = self.decoder(latents.detach())
        # The advantages reuse phi([s; g]) (e_g) and phi([s; s_1]) from this forward, in their own
        # autocast region (weight casts cached under no_grad must not meet the graph above).
        if cfg.goal_encoding == "concat":
            adv_h, adv_l = self.advantages(b, e_g.detach(), (latents[:, -1] if h else e_g).detach())
        else:
            adv_h, adv_l = self.advantages(b)
        sub_means = from_generation_order(sub_gen.float(), cfg.generation_order)  # far->near
        target_lat = latents.detach().float()
        info: dict[str, torch.Tensor] = {}
        sub_loss = obs.new_zeros(())
        if h:
            w_h = torch.exp(cfg.subgoal_alpha * adv_h).clamp(max=cfg.adv_clip)
            logp_h = (gaussian_log_prob(sub_means, target_lat) if mixture is None
                      else mixture_log_prob(*mixture, target_lat))
            per_step = -(w_h * logp_h).mean(dim=0)  # (H,) far->near
            sub_loss = cfg.subgoal_weight * (self.subgoal_weights() * per_step).sum()
            if cfg.subgoal_loss_mean:
                sub_loss = sub_loss / h
            info.update({"subgoal/loss": sub_loss.detach(), "subgoal/adv": adv_h.mean(),
                         "subgoal/mse": (sub_means.detach() - target_lat).square().sum(-1).mean()})
        w_l = torch.exp(cfg.action_alpha * adv_l).clamp(max=cfg.adv_clip)
        act_loss = -cfg.action_weight * (w_l * gaussian_log_prob(act_mean.float(), b["actions"])).mean()
        dec_loss = (decoded.float() - targets).square().sum(-1).mean() if h else obs.new_zeros(())
        info.update({"action/loss": act_loss.detach(), "action/adv": adv_l.mean(),
                     "action/mse": (act_mean.detach().float() - b["actions"]).square().sum(-1).mean(),
                     "decoder/mse": dec_loss.detach()})
        return sub_loss + act_loss + dec_loss, info

    # ---- update --------------------------------------------------------------------------
    def value_step(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The alternating scheme's value step: an Adam step on the value loss, then the Polyak target.

        It reads only the batch's value fields, never the policy: a run of value steps alone trains the
        same value as the full alternating update on the same batches (benchmarks/value_horizon.py).
        """
        v_loss, info = self.value_loss(b)
        opt = self.optimizers["value"]
        opt.zero_grad(set_to_none=True)
        v_loss.backward()
        opt.step()
        polyak_update(self.target_heads, self.value.heads, self.cfg.tau)
        return info

    def update(self, batch: dict[str, np.ndarray] | dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One update under `cfg.update_scheme`. Metrics stay 0-d tensors (no device sync per step)."""
        b = batch if isinstance(next(iter(batch.values())), torch.Tensor) else self.to_tensors(batch)
        opts = self.optimizers
        if self.cfg.update_scheme == "joint":
            v_loss, info = self.value_loss(b)
            a_loss, a_info = self.actor_loss(b)
            opts["joint"].zero_grad(set_to_none=True)
            (v_loss + a_loss).backward()
            polyak_update(self.target_heads, self.value.heads, self.cfg.tau)  # from the pre-step weights
            opts["joint"].step()
        else:
            info = self.value_step(b)
            a_loss, a_info = self.actor_loss(b)
            opts["actor"].zero_grad(set_to_none=True)
            a_loss.backward()
            opts["actor"].step()
        self.step += 1
        info.update(a_info)
        return info

    # ---- acting --------------------------------------------------------------------------
    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goals: torch.Tensor, temperature: float = 0.0,
            generator: torch.Generator | None = None, subgoal_noise: float = 0.0) -> dict[str, torch.Tensor]:
        """Batched actions (clipped to [-1, 1]), subgoal latents and decoded subgoals, far->near.

        Always fp32, whatever the training precision: evaluation then computes exactly what the
        exported runtime computes on a robot. `subgoal_noise`: see `ChainOfGoalsPolicy.generate`.
        """
        e_o, e_g = self.policy.embed(obs, goals, self.value)
        _, filled, action = self.policy.generate(e_o, e_g, temperature, generator, subgoal_noise=subgoal_noise)
        latents = from_generation_order(filled, self.cfg.generation_order)
        return {"actions": action.clamp(-1.0, 1.0), "latents": latents, "subgoals": self.decoder(latents)}

    # ---- state ---------------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        return {"value": self.value, "target_heads": self.target_heads, "policy": self.policy, "decoder": self.decoder}

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {k: m.state_dict() for k, m in self.modules().items()}
        state["optimizers"] = {k: o.state_dict() for k, o in self.optimizers.items()}
        state["step"] = self.step
        return state

    def load_state_dict(self, state: dict[str, Any], with_optimizers: bool = True) -> None:
        if "target_heads" not in state:
            raise CheckpointError("checkpoint from the removed two-optimiser CoGHP update (it has a private phi "
                                  "copy in its target): export or evaluate it with a checkout before 2026-12-15, "
                                  "or retrain")
        for k, m in self.modules().items():
            m.load_state_dict(state[k])
        if with_optimizers:
            saved = state["optimizers"]
            if set(saved) != set(self.optimizers):
                raise CheckpointError(f"checkpoint has optimisers {sorted(saved)} but update_scheme="
                                      f"{self.cfg.update_scheme!r} needs {sorted(self.optimizers)}")
            for k, o in self.optimizers.items():
                o.load_state_dict(saved[k])
        self.step = int(state["step"])

