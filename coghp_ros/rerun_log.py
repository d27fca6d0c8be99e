"""Rerun recording of a run: the scene, the agent's path, the goal and every decoded subgoal chain.

Plain Python (rerun-sdk), shared by `sim_node` and the policy node. One `.rrd` per run, indexed by
the `step` timeline (simulation steps since the run started, monotonic across episodes) and the
`episode` timeline. Entities:

    world/scene      maze walls or the manipulation workspace (static boxes)
    world/goal       the episode's goal
    world/agent      the robot (point/ant body, or the gripper), every step
    world/object     the cube a manipulation goal is about, every step (manipulation only)
    world/path       the episode's path so far, re-logged every `path_every` steps and at the end
    world/subgoals   the latest decoded subgoals z_1..z_H (nearest blue, green, farthest red)
    world/chain      line strip agent → z_1 → … → z_H → goal
    world/success    a marker at the goal when an episode succeeds
    action           the applied action, one series per dimension
    events           text log: episode start/end, rejected actions
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

import rerun as rr
import rerun.blueprint as rrb

NEAR, MID, FAR = (np.array(c, dtype=np.float64) for c in ([40, 110, 255], [40, 200, 80], [230, 40, 40]))
GOAL_COLOR = [255, 190, 0]
AGENT_COLOR = [30, 30, 30]
PATH_COLOR = [120, 120, 120]
CHAIN_COLOR = [150, 150, 150]
WALL_COLOR = [160, 160, 170]
SUCCESS_COLOR = [0, 200, 0]
# Cube observation layout (OGBench manipspace): block 0 position at dims 19:22, stored as (pos - center) * 10.
CUBE_POS = slice(19, 22)
CUBE_CENTER = np.array([0.425, 0.0, 0.0])
CUBE_SCALE = 10.0


def chain_points(env_name: str, states: np.ndarray) -> np.ndarray:
    """World positions (N, 3) of what a goal is about in each state (N, obs_dim).

    Mazes: the agent's x, y (first two state dims) on the floor. Cube envs: the first cube's position.
    """
    s = np.atleast_2d(np.asarray(states, dtype=np.float64))
    if env_name.startswith("cube-"):
        return s[:, CUBE_POS] / CUBE_SCALE + CUBE_CENTER
    return np.concatenate([s[:, :2], np.zeros((len(s), 1))], axis=1)


def subgoal_colors(h: int) -> np.ndarray:
    """Colors for z_1..z_H (nearest first): blue → green → red along the chain (H=2: blue, red)."""
    t = np.linspace(0.0, 1.0, h)[:, None]
    out = np.where(t <= 0.5, NEAR + 2 * t * (MID - NEAR), MID + (2 * t - 1) * (FAR - MID))
    return out.round().astype(np.uint8)


class RunRecorder:
    """Writes one run to `path`; call `start_episode`, then `log_step`/`log_subgoals`, then `end_episode`."""

    def __init__(self, path: str | Path, *, env_name: str, scene=None, path_every: int = 10,
                 application_id: str = "coghp_ros") -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.env_name = env_name
        self.path_every = max(1, int(path_every))
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(self.path, default_blueprint=self._blueprint(scene))
        if scene is not None:
            self.rec.log("world/scene", rr.Boxes3D(centers=scene.centers, half_sizes=scene.half_sizes,
                                                  colors=WALL_COLOR, fill_mode="solid" if scene.kind == "maze"
                                                  else "majorwireframe"), static=True)
        self.step = 0
        self.episode = -1
        self._goal: np.ndarray | None = None
        self._trail: list[np.ndarray] = []

    def _set_time(self, step: int | None = None) -> None:
        self.rec.set_time("step", sequence=self.step if step is None else step)
        self.rec.set_time("episode", sequence=max(self.episode, 0))

    def start_episode(self, episode: int, task_id: int, goal: np.ndarray) -> None:
        """`goal` is the goal state (obs_dim); it is drawn where `chain_points` puts it."""
        self.episode = int(episode)
        self._goal = chain_points(self.env_name, goal)[0]
        self._trail = []
        self._set_time()
        self.rec.log("world/goal", rr.Points3D([self._goal], colors=GOAL_COLOR, radii=0.3 * self._scale(),
                                               labels=["goal"]))
        for entity in ("world/success", "world/subgoals", "world/chain", "world/path"):
            self.rec.log(entity, rr.Clear(recursive=False))  # nothing of the last episode lingers
        self.rec.log("events", rr.TextLog(f"episode {episode} start (task {task_id})", level="INFO"))

    def log_step(self, step: int, agent: np.ndarray, action: np.ndarray, state: np.ndarray | None = None) -> None:
        """One simulation step: `agent` xyz of the robot, the applied `action`, the new `state`."""
        self.step = int(step)
        self._set_time()
        self.rec.log("world/agent", rr.Points3D([agent], colors=AGENT_COLOR, radii=0.2 * self._scale()))
        self.rec.log("action", rr.Scalars(np.asarray(action, dtype=np.float64)))
        point = chain_points(self.env_name, state)[0] if state is not None else np.asarray(agent, np.float64)
        if self.env_name.startswith("cube-") and state is not None:
            self.rec.log("world/object", rr.Points3D([point], colors=[200, 60, 200], radii=0.2 * self._scale()))
        self._trail.append(point)
        if len(self._trail) % self.path_every == 0:
            self._log_trail()

    def log_subgoals(self, subgoals_far_to_near: np.ndarray, state: np.ndarray, step: int | None = None) -> None:
        """A decoded chain (H, obs_dim), rows FAR→NEAR as the policy generates it, from `state`.

        `step`: the step of `state` when the chain arrives after the simulation moved on (default: now).
        """
        z = chain_points(self.env_name, subgoals_far_to_near)[::-1]  # nearest first: z_1..z_H
        h = len(z)
        self._set_time(step)
        self.rec.log("world/subgoals", rr.Points3D(z, colors=subgoal_colors(h), radii=0.25 * self._scale(),
                                                   labels=[f"z_{i + 1}" for i in range(h)]))
        strip = [chain_points(self.env_name, state)[0], *z]
        if self._goal is not None:
            strip.append(self._goal)
        self.rec.log("world/chain", rr.LineStrips3D([strip], colors=CHAIN_COLOR, radii=0.04 * self._scale()))

    def log_event(self, text: str, level: str = "WARN") -> None:
        self._set_time()
        self.rec.log("events", rr.TextLog(text, level=level))

    def end_episode(self, success: bool, steps: int) -> None:
        self._set_time()
        self._log_trail()
        if success and self._goal is not None:
            self.rec.log("world/success", rr.Points3D([self._goal], colors=SUCCESS_COLOR,
                                                      radii=0.45 * self._scale(), labels=["success"]))
        outcome = "success" if success else "failure"
        self.rec.log("events", rr.TextLog(f"episode {self.episode} {outcome} after {steps} steps",
                                          level="INFO" if success else "WARN"))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()  # finishes the file (footer) and releases the sink

    def _log_trail(self) -> None:
        if len(self._trail) >= 2:
            self.rec.log("world/path", rr.LineStrips3D([np.asarray(self._trail)], colors=PATH_COLOR,
                                                       radii=0.05 * self._scale()))

    def _scale(self) -> float:
        """Marker size unit: metres per maze cell are 4, a cube workspace is tens of centimetres."""
        return 0.05 if self.env_name.startswith("cube-") else 1.0

    def _blueprint(self, scene) -> rrb.Blueprint:
        eye = None
        if scene is not None and len(scene.centers):
            lo = (scene.centers - scene.half_sizes).min(axis=0)
            hi = (scene.centers + scene.half_sizes).max(axis=0)
            center, extent = (lo + hi) / 2, float(np.max(hi - lo))
            # Nearly top-down, tilted a little so "up" stays well defined.
            eye = rrb.EyeControls3D(position=center + [0.0, -0.35 * extent, 1.1 * extent], look_target=center,
                                    eye_up=[0.0, 0.0, 1.0])
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/world", name="scene", eye_controls=eye),
                rrb.Vertical(rrb.TimeSeriesView(origin="/action", name="action"),
                             rrb.TextLogView(origin="/events", name="events")),
                column_shares=[3, 1],
            ),
            rrb.TimePanel(timeline="step"),
            collapse_panels=True,
        )
