"""Where the things in an OGBench state vector are in the world (metres, the sim's `map` frame).

Plain NumPy, no ROS and no Rerun: the Rerun recorder, the RViz markers and the sim share it, so a
subgoal is drawn at the same place everywhere.

Layouts (read off OGBench's own observation code):
- mazes: x, y first; the ant's torso continues with z and its orientation quaternion (w, x, y, z).
- cube envs (manipspace, UR5e): 6 joint angles, 6 joint velocities, the effector position, cos/sin
  of its yaw, gripper opening and contact (19 values), then per cube 9 values: position, quaternion
  (w, x, y, z), cos/sin of its yaw. Positions are stored as (p - CUBE_CENTER) * CUBE_SCALE.

Action channels (`action_channels`, read off OGBench's step code and MJCF): pointmaze adds 0.2 × the
action to the ball's x, y each step (a velocity); the ant's 8 motors are torques in its actuator order;
manipspace (cube, scene, puzzle) moves the effector by x, y, z, yaw and the gripper opening per step.
"""
from __future__ import annotations

import numpy as np

from coghp_core.env_names import parse_env_name

CUBE_CENTER = np.array([0.425, 0.0, 0.0])
CUBE_SCALE = 10.0
EFFECTOR_POS = slice(12, 15)
PROPRIO_DIM = 19
PER_CUBE = 9
CUBE_HALF_SIZE = 0.02  # OGBench's cubes are 4 cm on a side


# domain -> (the sensor_msgs/JointState field the action fills, one name per channel)
ACTION_CHANNELS = {
    "pointmaze": ("velocity", ("vx", "vy")),
    "antmaze": ("effort", ("hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3")),
    **dict.fromkeys(("cube", "scene", "puzzle"), (
        "velocity", ("effector_x", "effector_y", "effector_z", "effector_yaw", "gripper_opening"))),
}


def action_channels(env_name: str, action_dim: int) -> tuple[str, tuple[str, ...]]:
    """(JointState field, channel names) of an env's action; `effort` and `action_0`... where the env's
    layout is not known here or has another length."""
    field, names = ACTION_CHANNELS.get(parse_env_name(env_name).domain, ("effort", ()))
    if len(names) != action_dim:
        return "effort", tuple(f"action_{i}" for i in range(action_dim))
    return field, names


def is_manipulation(env_name: str) -> bool:
    return parse_env_name(env_name).domain == "cube"


def is_ant(env_name: str) -> bool:
    return parse_env_name(env_name).domain == "antmaze"


def _rows(states) -> np.ndarray:
    return np.atleast_2d(np.asarray(states, dtype=np.float64))


def num_cubes(obs_dim: int) -> int:
    return (obs_dim - PROPRIO_DIM) // PER_CUBE


def cube_positions(states) -> np.ndarray:
    """(N, cubes, 3) world positions of every cube."""
    s = _rows(states)
    n = num_cubes(s.shape[1])
    idx = PROPRIO_DIM + PER_CUBE * np.arange(n)[:, None] + np.arange(3)
    return s[:, idx] / CUBE_SCALE + CUBE_CENTER


def cube_quaternions_xyzw(states) -> np.ndarray:
    """(N, cubes, 4) orientation of every cube as x, y, z, w (Rerun's and ROS's order)."""
    s = _rows(states)
    n = num_cubes(s.shape[1])
    wxyz = s[:, PROPRIO_DIM + PER_CUBE * np.arange(n)[:, None] + 3 + np.arange(4)]
    return wxyz[..., [1, 2, 3, 0]]


def gripper_positions(states) -> np.ndarray:
    """(N, 3) world position of the gripper (the effector site)."""
    return _rows(states)[:, EFFECTOR_POS] / CUBE_SCALE + CUBE_CENTER


def chain_points(env_name: str, states) -> np.ndarray:
    """World positions (N, 3) of what a goal is about in each state (N, obs_dim).

    Mazes: the agent's x, y (first two state dims) on the floor. Cube envs: the first cube's position.
    """
    s = _rows(states)
    if is_manipulation(env_name):
        return cube_positions(s)[:, 0]
    return np.concatenate([s[:, :2], np.zeros((len(s), 1))], axis=1)


def quaternion_yaw(w, x, y, z):
    """Heading in radians of a rotation given as a quaternion: where its x axis points in the floor
    plane (0 = +x). Holds for an unnormalised quaternion (OGBench's reset noise leaves the ant's so)."""
    return np.arctan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)


def ant_yaw(states) -> np.ndarray:
    """(N,) heading of the ant's torso in radians."""
    s = _rows(states)
    return quaternion_yaw(s[:, 3], s[:, 4], s[:, 5], s[:, 6])


def cube_goal(template, position, yaw: float, cube: int = 0) -> np.ndarray:
    """A full cube-env goal state: `template` (the export's goal state: arm pose and the other cubes)
    with cube `cube` at world `position` (x, y, z in m) turned `yaw` radians about z, stored as the
    env stores it: (p - CUBE_CENTER) * CUBE_SCALE, quaternion w, x, y, z, then cos and sin of the yaw.
    A z below the table top plus half a cube is raised to it: a cube rests on the table."""
    goal = np.array(template, dtype=np.float64)
    base = PROPRIO_DIM + PER_CUBE * cube
    p = np.array(position, dtype=np.float64)
    p[2] = max(p[2], CUBE_HALF_SIZE)
    goal[base:base + 3] = (p - CUBE_CENTER) * CUBE_SCALE
    goal[base + 3:base + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    goal[base + 7:base + 9] = [np.cos(yaw), np.sin(yaw)]
    return goal.astype(np.float32)
