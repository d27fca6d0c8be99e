"""Shortest-path distances in an OGBench maze, by the environment's own BFS oracle, for batches of points.

The distance from xy to a goal is the oracle's route: straight to the centre of the next cell the
oracle picks (`get_oracle_subgoal`), then one cell width per cell the oracle's BFS map counts from
there to the goal's cell. The oracle's choice depends only on (cell, goal cell), so it is tabulated
once per goal cell and a batch of pairs is an array lookup. Used by the branch diagnostic's reference
value and by the oracle-critic ablation (coghp_core/agents/coghp_oracle.py).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


class MazeGeodesic:
    """Oracle path lengths (maze units) from points to goals, x y in the first two coordinates."""

    def __init__(self, maze):
        self.maze = maze
        self.rows, self.cols = maze.maze_map.shape
        self.origin = np.asarray(maze.ij_to_xy((0, 0)), float)
        self.unit = float(np.linalg.norm(np.subtract(maze.ij_to_xy((0, 1)), self.origin)))
        shape = (self.rows, self.cols, self.rows, self.cols)  # (goal cell, cell)
        self.next_xy = np.zeros(shape + (2,))
        self.cells_left = np.zeros(shape)
        self.tabulated = np.zeros((self.rows, self.cols), bool)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(i, j) of the cells holding each point: the environment's `xy_to_ij`, vectorised."""
        ij = np.floor((np.asarray(xy, float)[..., 1::-1] - self.origin[::-1]) / self.unit + 0.5).astype(int)
        return np.clip(ij[..., 0], 0, self.rows - 1), np.clip(ij[..., 1], 0, self.cols - 1)

    def goal_cells(self, goal_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(i, j) of each goal's cell, with its tables built (`_tabulate`, once per goal cell)."""
        gi, gj = self.cells(goal_xy)
        for cell in set(zip(gi.tolist(), gj.tolist())):
            if not self.tabulated[cell]:
                self._tabulate(*cell)
        return gi, gj

    def _tabulate(self, gi: int, gj: int) -> None:
        goal = np.asarray(self.maze.ij_to_xy((gi, gj)), float)
        for i in range(self.rows):
            for j in range(self.cols):
                sub, bfs = self.maze.get_oracle_subgoal(np.asarray(self.maze.ij_to_xy((i, j)), float), goal)
                self.next_xy[gi, gj, i, j] = sub
                self.cells_left[gi, gj, i, j] = bfs[self.maze.xy_to_ij(sub)]
        self.tabulated[gi, gj] = True

    def distance(self, xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """Path length from each point (N, >= 2) to its goal ((N, >= 2), or one goal for all)."""
        xy = np.asarray(xy, float)[:, :2]
        gi, gj = self.goal_cells(np.broadcast_to(np.asarray(goal_xy, float)[..., :2], xy.shape))
        i, j = self.cells(xy)
        return np.linalg.norm(xy - self.next_xy[gi, gj, i, j], axis=-1) + self.unit * self.cells_left[gi, gj, i, j]


def reference_value(distance: np.ndarray | torch.Tensor, speed: float, discount: float) -> np.ndarray | torch.Tensor:
    """-(1 - discount^n) / (1 - discount), n = distance / speed steps: the value of walking the oracle's path
    at `speed` units per step with reward -1 per step until the goal (for a numpy array or a torch tensor:
    coghp-qd applies it to its learned distance in steps, speed 1)."""
    return -(1 - discount ** (distance / speed)) / (1 - discount)
