"""Goal and subgoal sampling for training, vectorised in numpy.

Works on an OGBench "regular" dataset dict (`observations`, `next_observations`, `actions`,
`terminals`), where `terminals[t] == 1` marks the last transition of a trajectory. The rules are
DESIGN.md §4's: value goals are the current state (0.2), a geometric future state of the same
trajectory (0.5) or a random dataset state (0.3); actor goals are uniform future states of the
same trajectory; subgoal targets sit every k steps ahead, clipped at the actor goal's index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GoalSampling:
    discount: float = 0.99
    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3
    num_subgoals: int = 1  # H
    subgoal_steps: int = 25  # k


class GoalSampler:
    """Draws training batches of indices, goals, rewards, masks and subgoal targets."""

    def __init__(self, dataset: dict[str, np.ndarray], cfg: GoalSampling):
        terminals = np.asarray(dataset["terminals"])
        self.terminal_locs = np.nonzero(terminals > 0)[0]
        if len(self.terminal_locs) == 0 or self.terminal_locs[-1] != len(terminals) - 1:
            raise ValueError("dataset's last transition must be terminal (trajectory ends are needed for goals)")
        total = cfg.value_p_curgoal + cfg.value_p_trajgoal + cfg.value_p_randomgoal
        if not np.isclose(total, 1.0):
            raise ValueError(f"value goal probabilities must sum to 1, got {total}")
        self.dataset = dataset
        self.cfg = cfg
        self.size = len(terminals)

    def final_index(self, idxs: np.ndarray) -> np.ndarray:
        """Index of the last state of each index's trajectory."""
        return self.terminal_locs[np.searchsorted(self.terminal_locs, idxs)]

    def value_goal_indices(self, idxs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        final = self.final_index(idxs)
        # Geometric offset with p = 1 - discount, so the mean horizon matches the value's discount.
        offsets = rng.geometric(p=1.0 - cfg.discount, size=len(idxs))
        traj_goals = np.minimum(idxs + offsets, final)
        random_goals = rng.integers(0, self.size, size=len(idxs))
        u = rng.random(len(idxs))
        goals = np.where(u < cfg.value_p_curgoal, idxs,
                         np.where(u < cfg.value_p_curgoal + cfg.value_p_trajgoal, traj_goals, random_goals))
        return goals

    def actor_goal_indices(self, idxs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Uniform over the strictly later states of the trajectory (the state itself at its end)."""
        final = self.final_index(idxs)
        span = final - idxs
        offsets = 1 + np.floor(rng.random(len(idxs)) * span).astype(np.int64)
        return np.minimum(idxs + offsets, final)

    def subgoal_indices(self, idxs: np.ndarray, goal_idxs: np.ndarray) -> np.ndarray:
        """(B, H) indices s[min(t + i*k, goal)], ordered far -> near (column 0 is i = H)."""
        h = self.cfg.num_subgoals
        steps = np.arange(h, 0, -1, dtype=np.int64) * self.cfg.subgoal_steps
        return np.minimum(idxs[:, None] + steps[None, :], goal_idxs[:, None])

    def sample(self, batch_size: int, rng: np.random.Generator,
               idxs: np.ndarray | None = None) -> dict[str, np.ndarray]:
        ds = self.dataset
        if idxs is None:
            idxs = rng.integers(0, self.size, size=batch_size)
        value_goal_idxs = self.value_goal_indices(idxs, rng)
        actor_goal_idxs = self.actor_goal_indices(idxs, rng)
        subgoal_idxs = self.subgoal_indices(idxs, actor_goal_idxs)
        # Success is reaching the goal *state index*, as in OGBench's goal-conditioned datasets.
        successes = (idxs == value_goal_idxs).astype(np.float32)
        obs = ds["observations"]
        return {
            "observations": obs[idxs],
            "next_observations": ds["next_observations"][idxs],
            "actions": ds["actions"][idxs],
            "value_goals": obs[value_goal_idxs],
            "rewards": successes - 1.0,
            "masks": 1.0 - successes,
            "actor_goals": obs[actor_goal_idxs],
            "subgoal_targets": obs[subgoal_idxs],  # (B, H, obs_dim), far -> near
        }


def goal_sampler(cfg, dataset: dict[str, np.ndarray]) -> GoalSampler:
    """The sampler an agent config asks for: its goal mixture, and H subgoals k steps apart if it has them."""
    return GoalSampler(dataset, GoalSampling(
        discount=cfg.discount, value_p_curgoal=cfg.value_p_curgoal, value_p_trajgoal=cfg.value_p_trajgoal,
        value_p_randomgoal=cfg.value_p_randomgoal, num_subgoals=getattr(cfg, "num_subgoals", 0),
        subgoal_steps=getattr(cfg, "subgoal_steps", 1)))
