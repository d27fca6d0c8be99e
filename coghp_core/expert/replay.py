"""Fixed-size replay buffer of torch tensors, sampled uniformly with its own generator."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

KEYS = ("observations", "actions", "rewards", "masks", "next_observations")


class ReplayBuffer:
    def __init__(self, obs_dim: int, action_dim: int, capacity: int, seed: int = 0):
        shapes = {"observations": (obs_dim,), "actions": (action_dim,), "rewards": (), "masks": (),
                  "next_observations": (obs_dim,)}
        self.data = {k: torch.zeros((capacity, *s)) for k, s in shapes.items()}
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.gen = torch.Generator().manual_seed(seed)

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, mask: float, next_obs: np.ndarray) -> None:
        i = self.pos
        self.data["observations"][i] = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        self.data["actions"][i] = torch.from_numpy(np.asarray(action, dtype=np.float32))
        self.data["rewards"][i] = float(reward)
        self.data["masks"][i] = float(mask)
        self.data["next_observations"][i] = torch.from_numpy(np.asarray(next_obs, dtype=np.float32))
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        idx = torch.randint(self.size, (batch_size,), generator=self.gen)
        return {k: v[idx] for k, v in self.data.items()}

    def state_dict(self) -> dict[str, Any]:
        """Only the filled part is stored (a checkpoint at 400 k steps is ~115 MB, not 290)."""
        return {"data": {k: v[: self.size].clone() for k, v in self.data.items()}, "size": self.size,
                "pos": self.pos, "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        for k in KEYS:
            self.data[k][:n] = state["data"][k]
        self.size, self.pos = n, int(state["pos"])
        self.gen.set_state(state["gen"])
