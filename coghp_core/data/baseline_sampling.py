"""Goal rules the baselines need beyond `GoalSampler` (OGBench's HGCDataset, facts from its datasets.py).

`GoalSampler` already covers the flat baselines: their value-goal mixtures are just other
probabilities (GCBC/GCIVL/GCIQL 0.2/0.5/0.3, QRL all random, CRL all geometric future) and actor
goals are uniform future states. HIQL additionally needs, per sampled index t:

- high-level actor goal g: a uniform future state of the trajectory (`actor_goals`), and the
  high-level target s[min(t + k, g)] (`subgoal_targets[:, 0]` with H = 1);
- low-level actor goal s[min(t + k, trajectory end)] (`low_actor_goals`): clipped at the end of
  the trajectory, not at g.
"""
from __future__ import annotations

import numpy as np

from coghp_core.data.sampling import GoalSampler, GoalSampling


class HierarchicalGoalSampler(GoalSampler):
    def sample(self, batch_size: int, rng: np.random.Generator,
               idxs: np.ndarray | None = None) -> dict[str, np.ndarray]:
        if idxs is None:
            idxs = rng.integers(0, self.size, size=batch_size)
        batch = super().sample(batch_size, rng, idxs)
        low = np.minimum(idxs + self.cfg.subgoal_steps, self.final_index(idxs))
        batch["low_actor_goals"] = self.dataset["observations"][low]
        return batch


def hierarchical_sampler(cfg, dataset: dict[str, np.ndarray]) -> HierarchicalGoalSampler:
    return HierarchicalGoalSampler(dataset, GoalSampling(
        discount=cfg.discount, value_p_curgoal=cfg.value_p_curgoal, value_p_trajgoal=cfg.value_p_trajgoal,
        value_p_randomgoal=cfg.value_p_randomgoal, num_subgoals=1, subgoal_steps=cfg.subgoal_steps))
