"""A plain simulation class around an OGBench (MuJoCo) environment; no ROS in here.

The ROS node (`sim_node`) and the tests drive the same object: `reset(task_id)` starts an episode
(1..5 = OGBench evaluation task, 0 = a random goal), `step(action)` validates the action and
advances one control step, and the episode ends on success or at the registered step limit, as in
OGBench's evaluation loop.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from coghp_core.env_names import parse_env_name
from coghp_core.envs import make_env
from coghp_core.errors import ConfigError

RANDOM_GOAL = 0
ARM_PREFIX = "ur5e/"  # manipspace's robot: the UR5e arm and its Robotiq gripper; the cubes are `object_*`
SUPPORTED_DOMAINS = ("pointmaze", "antmaze", "cube")
MAX_CAMERA_SIZE = 2048  # pixels per side


@dataclass(frozen=True)
class Scene:
    """Static geometry for visualisation: axis-aligned boxes in world coordinates (metres)."""

    kind: str  # "maze" (walls) or "workspace" (the manipulation bounds)
    centers: np.ndarray  # (N, 3)
    half_sizes: np.ndarray  # (N, 3)
    table: np.ndarray | None = None  # workspace: (2, 3) centre and half size of the walled table top


@dataclass(frozen=True)
class StepResult:
    observation: np.ndarray
    success: bool
    terminated: bool  # reached the goal (OGBench terminates there)
    truncated: bool  # hit the registered step limit
    step: int  # steps taken in this episode, this one included
    action: np.ndarray  # what was applied (zeros when rejected, clipped to the action space)
    rejected: str  # why the action was replaced by zeros; empty when it was applied

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


class Simulation:
    """One OGBench environment, made by dataset name (e.g. `pointmaze-medium-navigate-v0`).

    Determinism: a reset with a seed (and the first reset, with the constructor's `seed`) seeds the
    environment, its action space and NumPy's global generator; OGBench draws the maze start/goal
    noise from the global generator and the pre-goal "stabilising" random actions from the action
    space. Resets without a seed continue those streams.
    """

    def __init__(self, env_name: str, seed: int = 0, max_steps: int = 0, camera: tuple[int, int] = (0, 0)) -> None:
        """`max_steps`: end episodes earlier than the env's registered limit (0: the limit itself).
        `camera`: (width, height) in pixels of the frames `render()` returns ((0, 0): no renderer)."""
        name = parse_env_name(env_name)
        if name.domain not in SUPPORTED_DOMAINS or name.visual:  # state-based envs only
            raise ConfigError(f"unsupported env {env_name!r}: use an OGBench dataset name starting with "
                              f"{', '.join(SUPPORTED_DOMAINS)} (e.g. pointmaze-medium-navigate-v0)")
        width, height = (int(v) for v in camera)
        if (width == 0) != (height == 0) or not (0 <= width <= MAX_CAMERA_SIZE and 0 <= height <= MAX_CAMERA_SIZE):
            raise ConfigError(f"camera {width}x{height} out of range: width and height 1..{MAX_CAMERA_SIZE} "
                              "pixels, or both 0 (no camera)")
        self.camera = (width, height)
        render = {}
        if width:
            # Headless machines have no display: EGL renders offscreen (Mesa's software EGL here). It has to
            # be chosen before MuJoCo is first imported; a caller's own choice wins.
            os.environ.setdefault("MUJOCO_GL", "egl")
            render = dict(render_mode="rgb_array", width=width, height=height)
        self.env = make_env(env_name, **render)
        self.env_name = env_name
        self.seed = int(seed)
        self._u = self.env.unwrapped
        self.is_maze = hasattr(self._u, "maze_map")
        registered = int(self.env.spec.max_episode_steps)
        if not 0 <= max_steps <= registered:
            raise ConfigError(f"max_steps {max_steps} out of range: 1..{registered} ({env_name}'s limit) or 0")
        self.max_episode_steps = max_steps or registered
        self.action_dim = int(self.env.action_space.shape[0])
        self.obs_dim = int(self.env.observation_space.shape[0])  # manipspace recomputes the space per access
        self._low = self.env.action_space.low.astype(np.float64)
        self._high = self.env.action_space.high.astype(np.float64)
        # Control period: gymnasium MujocoEnv exposes `dt`; manipspace stores its control timestep.
        self.dt = float(getattr(self._u, "dt", None) or self._u._control_timestep)
        self.num_tasks = int(self._u.num_tasks)
        self._action_space = self._u.action_space  # one fixed Box: make_env pinned it
        self._rng = np.random.default_rng(self.seed)
        self._seeded = False
        self._info: dict = {}
        self.observation: np.ndarray | None = None
        self.goal: np.ndarray | None = None
        self.task_id: int | None = None
        self.episode_step = 0
        self.done = True

    def reset(self, task_id: int = 1, *, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode; returns (observation, goal observation)."""
        if not 0 <= task_id <= self.num_tasks:
            raise ConfigError(f"task_id {task_id} out of range: 1..{self.num_tasks} or 0 for a random goal")
        if seed is None and not self._seeded:
            seed = self.seed
        if seed is not None:
            np.random.seed(seed)
            self._action_space.seed(seed)
            self._rng = np.random.default_rng(seed)
            self._seeded = True
        if task_id == RANDOM_GOAL:
            options = dict(task_info=self._random_task(), render_goal=False)
        else:
            options = dict(task_id=task_id, render_goal=False)
        ob, info = self.env.reset(seed=seed, options=options)
        self._info = info
        self.observation = np.asarray(ob, dtype=np.float32)
        self.goal = np.asarray(info["goal"], dtype=np.float32)
        self.task_id = task_id
        self.episode_step = 0
        self.done = False
        return self.observation, self.goal

    def validate(self, action) -> tuple[np.ndarray, str]:
        """(action to apply, reason it was rejected or ''). Bad input becomes the zero action.

        The action goes to the env as float32, the action space's dtype, as OGBench's evaluation passes
        it: pointmaze computes 0.2·action in the action's precision, so float64 would drift by an ulp.
        """
        zero = np.zeros(self.action_dim, dtype=np.float32)
        try:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            return zero, "action is not numeric"
        if a.shape[0] != self.action_dim:
            return zero, f"action has {a.shape[0]} values, expected {self.action_dim}"
        if not np.all(np.isfinite(a)):
            return zero, "action contains NaN or Inf"
        # OGBench's evaluation clips to the action space; pointmaze itself would not (it adds 0.2·a to qpos).
        return np.clip(a, self._low, self._high).astype(np.float32), ""

    def step(self, action) -> StepResult:
        if self.done:
            raise RuntimeError("episode is over: call reset() first")
        applied, reason = self.validate(action)
        ob, _, terminated, truncated, info = self.env.step(applied)
        self._info = info
        self.observation = np.asarray(ob, dtype=np.float32)
        self.episode_step += 1
        truncated = bool(truncated) or self.episode_step >= self.max_episode_steps
        self.done = bool(terminated or truncated)
        return StepResult(self.observation, bool(info["success"]), bool(terminated), truncated,
                          self.episode_step, applied, reason)

    def agent_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position xyz, orientation quaternion xyzw) of the robot: point/ant body, or the gripper."""
        if self.is_maze:
            qpos = self._u.data.qpos
            if qpos.shape[0] >= 7:  # ant: free joint (x, y, z, qw, qx, qy, qz, ...)
                w, x, y, z = qpos[3:7]
                q = np.array([x, y, z, w], dtype=np.float64)
                return np.array(qpos[:3], dtype=np.float64), q / np.linalg.norm(q)  # reset noise unnormalises it
            return np.array([qpos[0], qpos[1], 0.0]), np.array([0.0, 0.0, 0.0, 1.0])
        info = self._info if "proprio/effector_pos" in self._info else self._u.compute_ob_info()
        yaw = float(np.asarray(info["proprio/effector_yaw"]).reshape(-1)[0])
        quat = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
        return np.asarray(info["proprio/effector_pos"], dtype=np.float64), quat

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position xyz, quaternion xyzw) in the world of the arm's base (manipulation; fixed)."""
        b = self._u.model.body(ARM_PREFIX + "base").id
        w, x, y, z = self._u.data.xquat[b]
        return np.array(self._u.data.xpos[b], dtype=np.float64), np.array([x, y, z, w])

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(names, positions rad, velocities rad/s) of the arm's joints, the gripper linkage's included
        (manipulation), as a sensor_msgs/JointState carries them; names without the model's prefix."""
        m, d = self._u.model, self._u.data
        joints = [j for j in range(m.njnt) if m.joint(j).name.startswith(ARM_PREFIX)]  # all hinges
        return ([m.joint(j).name.removeprefix(ARM_PREFIX) for j in joints],
                np.array([d.qpos[m.jnt_qposadr[j]] for j in joints]),
                np.array([d.qvel[m.jnt_dofadr[j]] for j in joints]))

    def cube_poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(position xyz, quaternion xyzw) in the world of each cube (manipulation), from the env's own state."""
        info = self._info if "privileged/block_0_pos" in self._info else self._u.compute_ob_info()
        poses = []
        for i in range(int(self._u._num_cubes)):
            w, x, y, z = info[f"privileged/block_{i}_quat"]
            poses.append((np.asarray(info[f"privileged/block_{i}_pos"], dtype=np.float64), np.array([x, y, z, w])))
        return poses

    def action_names(self) -> list[str]:
        """One name per action channel: the actuated joints (mazes), the effector deltas (manipulation)."""
        if self.is_maze:
            m = self._u.model
            return [m.joint(m.actuator_trnid[i][0]).name for i in range(m.nu)]
        return ["dx", "dy", "dz", "dyaw", "gripper"]  # manipspace's relative effector control

    def render(self) -> np.ndarray:
        """(height, width, 3) uint8 image of the scene from the env's default camera."""
        if not self.camera[0]:
            raise RuntimeError("Simulation made without a camera: pass camera=(width, height)")
        try:
            return np.asarray(self.env.render(), dtype=np.uint8)
        except Exception as exc:  # noqa: BLE001 - mujoco.FatalError and GL errors alike: one line for the user
            raise ConfigError(f"MuJoCo cannot render offscreen ({type(exc).__name__}: {exc}): start with "
                              "MUJOCO_GL=egl set (it must be chosen before mujoco is imported), or turn the camera "
                              "off") from None

    def scene(self) -> Scene:
        """Maze walls as boxes (read from the env's own maze map), or the manipulation workspace."""
        u = self._u
        if self.is_maze:
            unit, half_h = float(u._maze_unit), float(u._maze_height) * float(u._maze_unit) / 2
            ij = np.argwhere(np.asarray(u.maze_map) == 1)
            centers = np.stack([ij[:, 1] * unit - u._offset_x, ij[:, 0] * unit - u._offset_y,
                                np.full(len(ij), half_h)], axis=1)
            half = np.tile([unit / 2, unit / 2, half_h], (len(ij), 1))
            return Scene("maze", centers.astype(np.float64), half.astype(np.float64))
        lo, hi = np.asarray(u._workspace_bounds, dtype=np.float64)
        lo = np.array([lo[0], lo[1], 0.0])  # the table surface, not the lowest gripper height
        return Scene("workspace", ((lo + hi) / 2)[None], ((hi - lo) / 2)[None], table=self._table())

    def _table(self) -> np.ndarray:
        """The floor inside the model's four wall geoms (the table the cubes lie on), 1 cm thick."""
        m, d = self._u.model, self._u.data
        walls = [g for g in range(m.ngeom) if m.geom(g).name.startswith("wall_")]
        lo = np.min([d.geom_xpos[g] - m.geom_size[g] for g in walls], axis=0)
        hi = np.max([d.geom_xpos[g] + m.geom_size[g] for g in walls], axis=0)
        return np.array([[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -0.005],
                         [(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, 0.005]])

    def _random_task(self) -> dict:
        """A random start and goal in OGBench's task format (task_id 0)."""
        u = self._u
        if self.is_maze:
            free = np.argwhere(np.asarray(u.maze_map) == 0)
            i, j = self._rng.choice(len(free), size=2, replace=False)
            return dict(init_ij=tuple(int(v) for v in free[i]), goal_ij=tuple(int(v) for v in free[j]))
        n = int(u._num_cubes)
        lo, hi = np.asarray(u._object_sampling_bounds, dtype=np.float64)
        init, goal = (self._spread_xyz(lo, hi, n) for _ in range(2))
        return dict(task_name="random", init_xyzs=init, goal_xyzs=goal)

    def _spread_xyz(self, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
        """n cube positions on the table at least two cube widths apart (so they do not overlap)."""
        while True:
            xy = self._rng.uniform(lo, hi, size=(n, 2))
            d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(n)
            if n == 1 or d.min() >= 0.08:
                return np.concatenate([xy, np.full((n, 1), 0.02)], axis=1)
