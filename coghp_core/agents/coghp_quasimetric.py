"""CoGHP with a learned quasimetric subgoal critic (`coghp-qd`; beyond the paper, the branch-stall issue).

CoGHP's learned value ranks the dead end of pointmaze-medium's task 4 above its only exit, and swapping
in the maze's BFS oracle as the subgoal critic (coghp-oracle) fixes the task. This agent learns that
critic instead of reading the maze: a quasimetric distance d(s, g) = IQE(psi(s), psi(g)), QRL's value
network with its own encoder psi, trained with QRL's objective (coghp_core/agents/qrl.py):

    L_d   = E[100 softplus(5 - d(s, g) / 100)] + sg(lambda) * E[relu(d(s, s') - 1)^2]   g: random dataset states
    L_lam = lambda * (eps - sg(E[relu(d(s, s') - 1)^2]))                               dual ascent, lambda = exp(.)

Every IQE obeys the triangle inequality d(s, g) <= d(s, exit) + d(exit, g) by construction, and
maximising d under the one-step constraints pushes d(s, g) up to that bound: at the optimum d is the
shortest-path step count, for which a dead end lies farther from g than its only exit. (Short of the
optimum the ranking can still be wrong; benchmarks/branch_diagnostic.py measures it.) The subgoal
advantage is

    A^h = V_d(s_i, g) - V_d(s, g),   V_d = -(1 - gamma^d) / (1 - gamma),

the value of walking d steps at reward -1 (coghp-oracle's formula with the learned step count in place of
the oracle's). Its sign is that of d(s, g) - d(s_i, g), so it ranks the subgoals exactly as the
undiscounted progress does; the discounted scale keeps A^h on the value's scale that beta = 3 and the
clip at 100 were chosen for (undiscounted, 25 steps of progress would put every forward subgoal at the
clip), and makes a run directly comparable with the oracle cell. Its price: while d overestimates the
step count (early in training, the one-step constraint still violated), V_d saturates near -1 / (1 - gamma)
far from the goal and A^h there is near 0.

Everything else is CoGHP's: the value and phi (e_g, the subgoal latents, A^l = V(s', s_1) - V(s, s_1)),
the policy, decoder and losses. With `distance_levels = "both"` the action's advantage comes from the
distance too, A^l = V_d(s', s_1) - V_d(s, s_1), as coghp-oracle's `oracle_levels = "both"` (with the
oracle at both levels task 3 of pointmaze-medium was 70-100 % on a 10-episode curve, against 54 % at
25 k with the oracle at the subgoal level only); the value then serves phi alone.

The distance is stepped in the value step, with its own Adam, after CoGHP's value; it draws no random
numbers (its random goals are the batch's own states, shifted by one row) and is built after every CoGHP
network, so under the alternating update the value, its target and its optimiser are bit for bit those of
a `coghp` run with the same seed. The joint update (the authors' scheme, `--preset authors`) has no value
step of its own: there the distance steps after the joint step, so that, as in that scheme, every loss of
an update reads the critics from before it. (Its value is not `coghp`'s bit for bit: in that scheme the
actor's AWR-weighted loss trains phi too.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.agents.qrl import LogScalar, QuasimetricValue, quasimetric_losses
from coghp_core.errors import ConfigError
from coghp_core.maze_geodesic import reference_value


@dataclass
class CoGHPQDConfig(CoGHPConfig):
    # The distance network: OGBench's QRL sizes (3x512 MLP, 512-wide latent in IQE components of 8).
    distance_hidden_dims: tuple[int, ...] = (512, 512, 512)
    distance_latent_dim: int = 512
    distance_dim_per_component: int = 8
    distance_eps: float = 0.05  # QRL's margin of the one-step constraint E[relu(d(s, s') - 1)^2] <= eps
    distance_levels: str = "subgoal"  # "subgoal": A^h from the distance; "both": A^l = V_d(s', s_1) - V_d(s, s_1) too

    def validate(self) -> "CoGHPQDConfig":
        super().validate()
        if self.distance_levels not in ("subgoal", "both"):
            raise ConfigError(f"distance_levels must be subgoal or both, got {self.distance_levels!r}")
        if self.distance_latent_dim % self.distance_dim_per_component:
            raise ConfigError(f"distance_latent_dim {self.distance_latent_dim} must be a multiple of "
                              f"distance_dim_per_component {self.distance_dim_per_component}")
        return self


class CoGHPQDAgent(CoGHPAgent):
    name = "coghp-qd"

    def __init__(self, obs_dim: int, action_dim: int, cfg: CoGHPQDConfig, device: str | torch.device = "cpu",
                 seed: int = 0):
        super().__init__(obs_dim, action_dim, cfg, device, seed)  # seeds torch, then builds CoGHP's networks
        self.distance = QuasimetricValue(obs_dim, cfg.distance_hidden_dims, cfg.distance_latent_dim,
                                         cfg.distance_dim_per_component, gelu=cfg.gelu).to(self.device)
        self.distance_lam = LogScalar().to(self.device)
        self.optimizers["distance"] = torch.optim.Adam([*self.distance.parameters(), *self.distance_lam.parameters()],
                                                       lr=cfg.lr, fused=True)

    def subgoal_critic(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """V_d(s, g) = -(1 - gamma^d(s, g)) / (1 - gamma) for (N, obs) states and goals."""
        return reference_value(self.distance(states, goals), 1.0, self.cfg.discount)

    def distance_step(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One Adam step on QRL's distance objective and its dual variable, in fp32 whatever the precision:
        the constraint d(s, s') <= 1 needs a resolution well below one step at distances of a few hundred."""
        z, z_next = self.distance.phi(torch.cat([b["observations"], b["next_observations"]])).chunk(2)
        # The batch's states are i.i.d. dataset states, so each row's neighbour is an independent random goal:
        # QRL's goals without drawing from the sampler's generator (which stays exactly coghp's), and without
        # a third pass of psi.
        lam = self.distance_lam()
        d_loss, lam_loss, d_random, d_step = quasimetric_losses(self.distance.iqe, lam, z, z_next, z.roll(1, dims=0),
                                                                self.cfg.distance_eps)
        opt = self.optimizers["distance"]
        opt.zero_grad(set_to_none=True)
        (d_loss + lam_loss).backward()
        opt.step()
        return {"distance/loss": d_loss.detach(), "distance/d_random": d_random.detach().mean(),
                "distance/d_step": d_step.detach().mean(), "distance/lam": lam.detach()}

    def value_step(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """CoGHP's value step, then the distance's: both critics are fixed during the policy step."""
        info = super().value_step(b)
        info.update(self.distance_step(b))
        return info

    def update(self, batch: dict[str, np.ndarray] | dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """CoGHP's update; under the joint scheme (no value step) the distance's step follows it."""
        b = batch if isinstance(next(iter(batch.values())), torch.Tensor) else self.to_tensors(batch)
        info = super().update(b)
        if self.cfg.update_scheme == "joint":
            info.update(self.distance_step(b))
        return info

    @torch.no_grad()
    def advantages(self, b: dict[str, torch.Tensor], phi_goal: torch.Tensor | None = None,
                   phi_near: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A^h from the distance (B, H) far->near; A^l from the learned value, as in CoGHP, or with
        distance_levels "both" from the distance too."""
        obs, goals, targets = b["observations"], b["actor_goals"], b["subgoal_targets"]
        bsz, h = targets.shape[:2]
        states, to = [obs, targets.reshape(bsz * h, -1)], [goals, goals.repeat_interleave(h, 0)]  # s, then s_i
        both = self.cfg.distance_levels == "both"
        if both:
            near = targets[:, -1] if h else goals  # s_1, the action's goal
            states, to = states + [b["next_observations"], obs], to + [near, near]
        v = self.subgoal_critic(torch.cat(states), torch.cat(to))  # one pass of psi for every pair
        adv_h = v[bsz:bsz * (h + 1)].view(bsz, h) - v[:bsz, None]
        if both:
            return adv_h, v[bsz * (h + 1):bsz * (h + 2)] - v[bsz * (h + 2):]
        return adv_h, super().advantages(b, phi_goal, phi_near)[1]

    def modules(self) -> dict[str, nn.Module]:
        return {**super().modules(), "distance": self.distance, "distance_lam": self.distance_lam}
