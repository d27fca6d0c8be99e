"""CoGHP with an oracle subgoal critic: a diagnostic ablation for the branch-stall issue, not a method.

Everything is CoGHP's (value, phi, policy, action loss, decoder), except the advantage that weights
the subgoal losses: instead of the learned value it comes from the maze's own BFS oracle,

    A^h = V_ref(s_i, g) - V_ref(s, g),   V_ref = -(1 - gamma^n) / (1 - gamma),  n = path length / speed,

the value of walking the oracle's shortest path at the dataset's mean speed (coghp_core.maze_geodesic).
At a dead end it ranks the way out above the way in, as any Bellman-consistent value does. The value
is still trained as in CoGHP (phi is the latent space, A^l uses it); under the alternating update it
is bit for bit the value of a `coghp` run with the same seed. So a run of this agent answers: with
subgoal weights from a value that ranks the branch right, does the chain stop stalling? With
`oracle_levels = "both"` the action's advantage A^l = V_ref(s', s_1) - V_ref(s, s_1) comes from the
oracle too, which asks the same of the step toward the nearest subgoal. With `oracle_radius` > 0 the
oracle scores only the rows whose state s lies within that distance of `oracle_center` (x, y), the
learned value the rest: does the oracle need to fix the ranking everywhere, or only at the branch? It
reads privileged state (x, y and the maze), so its policies are for analysis, not deployment.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
from coghp_core.env_names import parse_env_name
from coghp_core.errors import ConfigError
from coghp_core.maze_geodesic import MazeGeodesic, reference_value


@dataclass
class CoGHPOracleConfig(CoGHPConfig):
    oracle_env: str = "pointmaze-medium-navigate-v0"  # the maze whose BFS oracle scores the subgoals
    oracle_levels: str = "subgoal"  # "subgoal": A^h from the oracle; "both": A^l = V_ref(s', s_1) - V_ref(s, s_1) too
    oracle_speed: float = 0.191  # units per step: the pointmaze navigate data's mean speed (medium 0.191, large 0.190)
    oracle_radius: float = 0.0  # > 0: the oracle scores only rows with ||xy(s) - oracle_center|| <= radius; 0: all
    oracle_center: tuple[float, ...] = ()  # (x, y), required with oracle_radius > 0

    def validate(self) -> "CoGHPOracleConfig":
        super().validate()
        if not self.oracle_env or not parse_env_name(self.oracle_env).domain.endswith("maze"):
            raise ConfigError(f"the oracle critic needs oracle_env = a maze dataset name (e.g. "
                              f"pointmaze-medium-navigate-v0), got {self.oracle_env!r}")
        if self.oracle_levels not in ("subgoal", "both"):
            raise ConfigError(f"oracle_levels must be subgoal or both, got {self.oracle_levels!r}")
        if self.oracle_speed <= 0:
            raise ConfigError(f"oracle_speed must be positive, got {self.oracle_speed}")
        if self.oracle_radius < 0 or (self.oracle_radius > 0 and len(self.oracle_center) != 2):
            raise ConfigError(f"oracle_radius {self.oracle_radius} needs oracle_radius >= 0 and, when > 0, "
                              f"oracle_center = [x, y] (got {list(self.oracle_center)})")
        return self


class CoGHPOracleAgent(CoGHPAgent):
    name = "coghp-oracle"

    def __init__(self, obs_dim: int, action_dim: int, cfg: CoGHPOracleConfig, device: str | torch.device = "cpu",
                 seed: int = 0):
        super().__init__(obs_dim, action_dim, cfg, device, seed)
        from coghp_core.envs import make_env  # MuJoCo, only for this ablation

        env = make_env(cfg.oracle_env)
        self.geodesic = MazeGeodesic(env.unwrapped)
        env.close()

    def reference_value(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """V_ref(s, g) for (N, obs) states and goals."""
        dist = self.geodesic.distance(states.detach().cpu().double().numpy(), goals.detach().cpu().double().numpy())
        v = reference_value(dist, self.cfg.oracle_speed, self.cfg.discount)
        return torch.as_tensor(v, dtype=torch.float32, device=states.device)

    @torch.no_grad()
    def advantages(self, b: dict[str, torch.Tensor], phi_goal: torch.Tensor | None = None,
                   phi_near: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A^h from the oracle's reference value (B, H) far->near; A^l from the learned value, as in CoGHP, or
        with oracle_levels "both" from the reference value too; with oracle_radius > 0 only for the rows near
        oracle_center, the learned value's elsewhere."""
        cfg = self.cfg
        obs, goals, targets = b["observations"], b["actor_goals"], b["subgoal_targets"]
        bsz, h = targets.shape[:2]
        local = cfg.oracle_radius > 0
        learned = super().advantages(b, phi_goal, phi_near) if local or cfg.oracle_levels != "both" else None
        v = self.reference_value(torch.cat([obs, targets.reshape(bsz * h, -1)]),  # s, then s_i row by row
                                 torch.cat([goals, goals.repeat_interleave(h, 0)]))
        adv_h = v[bsz:].view(bsz, h) - v[:bsz, None]
        if cfg.oracle_levels == "both":
            near = targets[:, -1] if h else goals  # s_1, the action's goal
            v_l = self.reference_value(torch.cat([b["next_observations"], obs]), torch.cat([near, near]))
            adv_l = v_l[:bsz] - v_l[bsz:]
        else:  # A^l from the learned value, as in CoGHP
            adv_l = learned[1]
        if local:
            center = torch.tensor(cfg.oracle_center, dtype=obs.dtype, device=obs.device)
            inside = (obs[:, :2] - center).norm(dim=1) <= cfg.oracle_radius
            adv_h = torch.where(inside[:, None], adv_h, learned[0])
            if cfg.oracle_levels == "both":  # otherwise A^l is the learned value's on every row already
                adv_l = torch.where(inside, adv_l, learned[1])
        return adv_h, adv_l
