"""Rerun recording of a run: the robot, its scene, the goal and every decoded subgoal chain.

Plain Python (rerun-sdk), shared by `sim_node` and the policy node. One `.rrd` per run (or a stream
to a viewer), indexed by three timelines: `step` (simulation steps since the run started, monotonic
across episodes), `episode_step` (steps since the current episode started: every episode from 0)
and `episode`. Entities:

    camera            MuJoCo's offscreen image of the scene every few steps (JPEG; when enabled)
    world/scene       maze walls or the manipulation workspace's reach (static boxes)
    world/table       the table the cubes lie on (manipulation, static)
    world/goal        the episode's goal: a point (mazes), the goal cube poses (manipulation)
    world/agent       the robot every step: point (point maze), torso arrow along the heading (ant),
                      the gripper (manipulation)
    world/object      the cubes' poses every step (manipulation)
    world/path        the episode's path so far, re-logged every `path_every` steps and at the end
    world/subgoals    the latest decoded subgoals z_1..z_H (nearest blue, green, farthest red): where
                      each puts the agent (mazes) or the cube (manipulation)
    world/subgoal_grippers  the gripper of each decoded subgoal (manipulation)
    world/chain       line strips agent → z_1 → … → z_H → goal (and gripper → its z_1..z_H)
    world/success     a marker at the goal when an episode succeeds
    action            the applied action, one named series per channel; action_now: it as bars
    events            text log: episode start/end, rejected actions
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

import rerun as rr
import rerun.blueprint as rrb
from coghp_core.palette import (ACTION_COLORS, AGENT_COLOR, CHAIN_COLOR, DARK_BACKGROUND, GOAL_COLOR, GOAL_CUBE_COLOR,
                                GRIPPER_CHAIN_COLOR, OBJECT_COLOR, PATH_COLOR, SUCCESS_COLOR, TABLE_COLOR, WALL_COLOR,
                                WORKSPACE_COLOR, subgoal_colors)
from coghp_ros.world import (CUBE_HALF_SIZE, ant_yaw, chain_points, cube_positions, cube_quaternions_xyzw,
                             gripper_positions, is_ant, is_manipulation)

ACTION_WINDOW = 200  # steps of action history the plot shows around the time cursor
ANT_ARROW_LENGTH = 3.0  # metres: three quarters of a maze cell, readable at a whole-maze zoom
CAMERA_JPEG_QUALITY = 85


class RunRecorder:
    """Writes one run to `path`; call `start_episode`, then `log_step`/`log_subgoals`/`log_image`,
    then `end_episode`. `action_names` label the action channels; `camera` adds the image view.
    Instead of a file: `spawn` starts a viewer and streams to it, `connect` streams to the viewer
    at that gRPC URL (`path` None for either)."""

    def __init__(self, path: str | Path | None, *, env_name: str, scene=None, path_every: int = 10,
                 application_id: str = "coghp_ros", action_names: Sequence[str] | None = None,
                 camera: bool = False, spawn: bool = False, connect: str | None = None) -> None:
        if (path is None) == (not spawn and connect is None):
            raise ValueError("RunRecorder: give exactly one sink: a path, spawn=True or connect=URL")
        self.path = None if path is None else Path(path)
        self.env_name = env_name
        self.manipulation = is_manipulation(env_name)
        self.path_every = max(1, int(path_every))
        self.rec = rr.RecordingStream(application_id)
        blueprint = self._blueprint(scene, camera)
        if spawn:
            self.rec.spawn(default_blueprint=blueprint)
        elif connect is not None:
            self.rec.connect_grpc(connect, default_blueprint=blueprint)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(self.path, default_blueprint=blueprint)
        if scene is not None:
            self.rec.log("world/scene", rr.Boxes3D(
                centers=scene.centers, half_sizes=scene.half_sizes,
                colors=WALL_COLOR if scene.kind == "maze" else WORKSPACE_COLOR,
                fill_mode="solid" if scene.kind == "maze" else "majorwireframe"), static=True)
            if getattr(scene, "table", None) is not None:
                self.rec.log("world/table", rr.Boxes3D(centers=scene.table[:1], half_sizes=scene.table[1:],
                                                      colors=TABLE_COLOR, fill_mode="solid"), static=True)
        if action_names:
            n = len(action_names)
            self.rec.log("action", rr.SeriesLines(names=list(action_names), widths=[1.5] * n,
                                                  colors=[ACTION_COLORS[i % len(ACTION_COLORS)] for i in range(n)]),
                         static=True)
        self.step = 0
        self.episode = -1
        self._episode_start = 0  # the `step` at which the current episode started
        self._goal: np.ndarray | None = None
        self._trail: list[np.ndarray] = []

    def _set_time(self, step: int | None = None) -> None:
        step = self.step if step is None else step
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("episode_step", sequence=max(step - self._episode_start, 0))
        self.rec.set_time("episode", sequence=max(self.episode, 0))

    def start_episode(self, episode: int, task_id: int, goal: np.ndarray) -> None:
        """`goal` is the goal state (obs_dim); it is drawn where `chain_points` puts it. The episode
        starts at the current `step` (its `episode_step` 0): the last step logged, the state it reset from."""
        self.episode = int(episode)
        self._episode_start = self.step
        self._goal = chain_points(self.env_name, goal)[0]
        self._trail = []
        self._set_time()
        if self.manipulation:
            self.rec.log("world/goal", rr.Boxes3D(centers=cube_positions(goal)[0],
                                                  quaternions=cube_quaternions_xyzw(goal)[0],
                                                  half_sizes=[CUBE_HALF_SIZE] * 3, colors=GOAL_CUBE_COLOR,
                                                  fill_mode="solid", labels=["goal"]))
        else:
            self.rec.log("world/goal", rr.Points3D([self._goal], colors=GOAL_COLOR, radii=0.3 * self._scale(),
                                                   labels=["goal"]))
        for entity in ("world/success", "world/subgoals", "world/subgoal_grippers", "world/chain", "world/path"):
            self.rec.log(entity, rr.Clear(recursive=False))  # nothing of the last episode lingers
        self.rec.log("events", rr.TextLog(f"episode {episode} start (task {task_id})", level="INFO"))

    def log_step(self, step: int, agent: np.ndarray, action: np.ndarray, state: np.ndarray | None = None) -> None:
        """One simulation step: `agent` xyz of the robot, the applied `action`, the new `state`
        (the ant's heading, the gripper and the cubes are read from `state`)."""
        self.step = int(step)
        self._set_time()
        agent = np.asarray(agent, dtype=np.float64)
        if self.manipulation and state is not None:
            agent = gripper_positions(state)[0]
            self.rec.log("world/object", rr.Boxes3D(centers=cube_positions(state)[0],
                                                    quaternions=cube_quaternions_xyzw(state)[0],
                                                    half_sizes=[CUBE_HALF_SIZE] * 3, colors=OBJECT_COLOR,
                                                    fill_mode="solid"))
        if is_ant(self.env_name) and state is not None:
            yaw = float(ant_yaw(state)[0])
            heading = ANT_ARROW_LENGTH * np.array([np.cos(yaw), np.sin(yaw), 0.0])
            self.rec.log("world/agent", rr.Arrows3D(origins=[agent], vectors=[heading], colors=AGENT_COLOR,
                                                    radii=0.25))
        else:
            self.rec.log("world/agent", rr.Points3D([agent], colors=AGENT_COLOR, radii=0.2 * self._scale()))
        a = np.asarray(action, dtype=np.float64)
        self.rec.log("action", rr.Scalars(a))
        self.rec.log("action_now", rr.BarChart(a))
        point = chain_points(self.env_name, state)[0] if state is not None else agent
        self._trail.append(point)
        if len(self._trail) % self.path_every == 0:
            self._log_trail()

    def log_image(self, image: np.ndarray) -> None:
        """A camera frame (H, W, 3 uint8) of the scene at the current step."""
        self._set_time()
        self.rec.log("camera", rr.Image(image).compress(jpeg_quality=CAMERA_JPEG_QUALITY))

    def log_subgoals(self, subgoals_far_to_near: np.ndarray, state: np.ndarray, step: int | None = None) -> None:
        """A decoded chain (H, obs_dim), rows FAR→NEAR as the policy generates it, from `state`.

        `step`: the step of `state` when the chain arrives after the simulation moved on (default: now).
        """
        near_to_far = np.asarray(subgoals_far_to_near)[::-1]
        z = chain_points(self.env_name, near_to_far)  # z_1..z_H
        h = len(z)
        colors = subgoal_colors(h)
        self._set_time(step)
        self.rec.log("world/subgoals", rr.Points3D(z, colors=colors, radii=0.25 * self._scale(),
                                                   labels=[f"z_{i + 1}" for i in range(h)]))
        strips = [[chain_points(self.env_name, state)[0], *z, *([self._goal] if self._goal is not None else [])]]
        strip_colors = [CHAIN_COLOR]
        if self.manipulation:
            grippers = gripper_positions(near_to_far)
            self.rec.log("world/subgoal_grippers", rr.Points3D(grippers, colors=colors, radii=0.15 * self._scale(),
                                                               labels=[f"gripper z_{i + 1}" for i in range(h)]))
            strips.append([gripper_positions(state)[0], *grippers])
            strip_colors.append(GRIPPER_CHAIN_COLOR)
        self.rec.log("world/chain", rr.LineStrips3D(strips, colors=strip_colors, radii=0.04 * self._scale()))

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

    def close(self, timeout: float | None = None) -> None:
        """Finish the recording; `timeout`: raise if the sink has not taken everything by then."""
        self.rec.flush(timeout_sec=1e38 if timeout is None else timeout)
        self.rec.disconnect()  # finishes the file (footer) and releases the sink

    def _log_trail(self) -> None:
        if len(self._trail) >= 2:
            self.rec.log("world/path", rr.LineStrips3D([np.asarray(self._trail)], colors=PATH_COLOR,
                                                       radii=0.05 * self._scale()))

    def _scale(self) -> float:
        """Marker size unit: metres per maze cell are 4, a cube workspace is tens of centimetres."""
        return 0.05 if self.manipulation else 1.0

    def _blueprint(self, scene, camera: bool) -> rrb.Blueprint:
        eye = None
        if scene is not None and len(scene.centers):
            lo = (scene.centers - scene.half_sizes).min(axis=0)
            hi = (scene.centers + scene.half_sizes).max(axis=0)
            center, extent = (lo + hi) / 2, float(np.max(hi - lo))
            if scene.kind == "maze":  # nearly top-down, tilted a little so "up" stays well defined
                position = center + [0.0, -0.35 * extent, 1.1 * extent]
            else:  # the arm from the front-side, as OGBench's own camera sees it
                position = center + [0.85 * extent, -0.65 * extent, 0.55 * extent]
            eye = rrb.EyeControls3D(position=position, look_target=center, eye_up=[0.0, 0.0, 1.0])
        window = rrb.VisibleTimeRange("step", start=rrb.TimeRangeBoundary.cursor_relative(seq=-ACTION_WINDOW),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
        side = [
            rrb.TimeSeriesView(origin="/action", name="action", axis_y=rrb.ScalarAxis(range=(-1.05, 1.05)),
                               time_ranges=window),
            rrb.BarChartView(origin="/action_now", name="action now"),
            rrb.TextLogView(origin="/events", name="events"),
        ]
        if camera:
            side.insert(0, rrb.Spatial2DView(origin="/camera", name="camera"))
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/world", name="scene", eye_controls=eye, background=DARK_BACKGROUND),
                rrb.Vertical(*side, row_shares=[3, 2, 1, 1] if camera else [2, 1, 1]),
                column_shares=[3, 2] if camera else [3, 1],
            ),
            rrb.TimePanel(timeline="step"),
            collapse_panels=True,
        )
