"""Whether the robot has reached its goal, by the env's own success rule, and the life of one reach_goal request.

Plain NumPy, no ROS: `policy_node` serves `coghp/reach_goal` through `Controller`, which feeds a
`ReachTracker` every observation it acts on; the tests drive both directly.

OGBench's success rules (read off its env code), used here unchanged:
- mazes (`locomaze/maze.py`, `compute_success`): the agent's x, y within `_goal_tol` of the goal's x, y,
  1.0 for the point mass and 0.5 for the ant and the humanoid (`1.0 if loco_env_type == 'point' else 0.5`).
- cube (`manipspace/envs/cube_env.py`, `_compute_successes`): every cube's position within 0.04 m of its
  target position (evaluation needs all cubes).
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from coghp_core.env_names import parse_env_name
from coghp_ros.world import cube_positions

MAZE_TOLERANCE = {"pointmaze": 1.0, "antmaze": 0.5, "humanoidmaze": 0.5}  # OGBench's _goal_tol
CUBE_TOLERANCE = 0.04  # m, OGBench's cube-to-target threshold


class Outcome(IntEnum):
    """How a request ended; the values are ReachGoal.Result's constants."""

    REACHED = 1
    FAILED = 2
    TIMED_OUT = 3
    CANCELED = 4


@dataclass(frozen=True)
class SuccessRule:
    """An env's success rule over (state, goal state) vectors in the observation's layout."""

    tolerance: float
    cubes: bool  # cube envs: every cube's position; otherwise the x, y at `xy`
    xy: tuple[int, int] = (0, 0)

    def distance(self, state: np.ndarray, goal: np.ndarray) -> float:
        """Metres from the goal by this rule: the farthest cube's distance to its target, or the x, y distance."""
        if self.cubes:
            return float(np.linalg.norm(cube_positions(state)[0] - cube_positions(goal)[0], axis=-1).max())
        i = list(self.xy)
        return float(np.linalg.norm(np.asarray(state, np.float64)[i] - np.asarray(goal, np.float64)[i]))

    def reached(self, state: np.ndarray, goal: np.ndarray) -> bool:
        return self.distance(state, goal) <= self.tolerance


def success_rule(env_name: str, xy_indices: tuple[int, int] | None) -> SuccessRule | None:
    """OGBench's rule for `env_name`; None where this module knows none (scene, puzzle: no reach_goal)."""
    domain = parse_env_name(env_name).domain
    if domain == "cube":
        return SuccessRule(CUBE_TOLERANCE, cubes=True)
    if domain in MAZE_TOLERANCE and xy_indices is not None:
        return SuccessRule(MAZE_TOLERANCE[domain], cubes=False, xy=(int(xy_indices[0]), int(xy_indices[1])))
    return None


@dataclass(frozen=True)
class Feedback:
    goal_id: bytes
    distance: float
    tolerance: float
    elapsed: float  # seconds since the request started
    subgoals: np.ndarray | None = None  # the chain of the action this feedback goes with, far to near


@dataclass(frozen=True)
class Result:
    goal_id: bytes
    outcome: Outcome
    message: str
    distance: float  # NaN when no observation came
    tolerance: float


class ReachTracker:
    """At most one request at a time. `start` begins one (ending the previous as FAILED, preempted);
    `observe` judges each state it is given: REACHED within the tolerance, TIMED_OUT once `timeout`
    seconds (0: never) have passed, else feedback; `end` closes it for any other reason."""

    def __init__(self, rule: SuccessRule) -> None:
        self.rule = rule
        self.goal_id: bytes | None = None
        self._goal: np.ndarray | None = None
        self._start = 0.0
        self._timeout = 0.0
        self._distance = float("nan")

    @property
    def active(self) -> bool:
        return self.goal_id is not None

    def start(self, goal_id: bytes, goal: np.ndarray, now: float, timeout: float) -> Result | None:
        previous = self.end(Outcome.FAILED, "preempted by a newer reach_goal request")
        self.goal_id, self._goal, self._start, self._timeout = goal_id, goal, now, timeout
        self._distance = float("nan")
        return previous

    def observe(self, state: np.ndarray, now: float) -> Feedback | Result | None:
        if not self.active:
            return None
        self._distance = self.rule.distance(state, self._goal)
        if self._distance <= self.rule.tolerance:
            return self.end(Outcome.REACHED, f"reached: {self._distance:.3f} m from the goal, within "
                                             f"{self.rule.tolerance:g} m")
        return self.check_time(now) or Feedback(self.goal_id, self._distance, self.rule.tolerance, now - self._start)

    def check_time(self, now: float) -> Result | None:
        if self.active and self._timeout > 0 and now - self._start > self._timeout:
            return self.end(Outcome.TIMED_OUT, f"timed out after {self._timeout:g} s (reach_goal_timeout), "
                                               f"{self._distance:.3f} m from the goal")
        return None

    def end(self, outcome: Outcome, message: str) -> Result | None:
        """Close the running request with `outcome`; None when none runs."""
        if not self.active:
            return None
        result = Result(self.goal_id, outcome, message, self._distance, self.rule.tolerance)
        self.goal_id = self._goal = None
        return result
