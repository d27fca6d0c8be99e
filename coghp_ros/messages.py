"""Validation and conversion between ROS messages and the policy's numpy arrays.

Plain functions over message objects (no node, no rclpy context), so every rule a controller must
enforce on its inputs is testable on its own. A rejected input raises `InvalidMessage` whose text is
one line naming the problem and the expected length.
"""
from __future__ import annotations

import array
from typing import TYPE_CHECKING, Protocol, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, Float64MultiArray, MultiArrayDimension

from coghp_ros.world import cube_goal, is_manipulation, quaternion_yaw

if TYPE_CHECKING:
    from coghp_core.policy_format import PolicyMeta

# Finite values beyond this are still nonsense for any OGBench state or goal (positions are tens of
# metres, joint values a few radians): reject them instead of feeding them to the networks.
MAX_ABS_VALUE = 1.0e6

SUBGOAL_DIM_LABEL = "subgoal (far to near: row 0 = z_H farthest, last row = z_1 nearest)"
STATE_DIM_LABEL = "state"
ACTION_DIM_LABEL = "action"


class InvalidMessage(ValueError):
    """An input message the controller refuses; str() is a one-line reason."""


class PoseGoals(Protocol):
    """The part of `coghp_core.runtime.Policy` that completes a target pose into a full goal vector."""

    meta: PolicyMeta

    def goal_from_xy(self, x: float, y: float) -> np.ndarray: ...


def vector_from_data(data: Sequence[float], expected: int, what: str) -> np.ndarray:
    """Checked float32 copy of a message's `data`: exactly `expected` finite values of sane size.

    The length is checked before any conversion, so a huge message costs nothing to reject.
    """
    n = len(data)
    if n == 0:
        raise InvalidMessage(f"empty {what}: expected {expected} values")
    if n != expected:
        raise InvalidMessage(f"{what} has length {n}, expected {expected}")
    vec = np.array(data, dtype=np.float32)
    finite = np.isfinite(vec)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise InvalidMessage(f"{what} has {vec[i]} at index {i}: expected {expected} finite values")
    big = np.abs(vec) > MAX_ABS_VALUE
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise InvalidMessage(
            f"{what} has {vec[i]:.3g} at index {i}, beyond |x| <= {MAX_ABS_VALUE:.0e}: "
            f"expected {expected} values of sane size")
    return vec


def goal_from_pose(msg: PoseStamped, policy: PoseGoals, frame_id: str, goal_dim: int) -> np.ndarray:
    """Full goal vector from a target pose, completed from the export's goal template.

    Navigation (RViz "2D Goal Pose"): x, y into the template. Cube envs: the position (and the yaw of
    the orientation) of the first cube. An empty header frame is taken to be `frame_id` (what `ros2
    topic pub` sends by default); any other frame is refused because the node has no transform to
    bring it into `frame_id`.
    """
    frame = msg.header.frame_id
    if frame and frame != frame_id:
        raise InvalidMessage(f"goal_pose is in frame '{frame}', expected '{frame_id}' (or empty)")
    p, o = msg.pose.position, msg.pose.orientation
    x, y, z = float(p.x), float(p.y), float(p.z)
    values = np.array([x, y, z, o.w, o.x, o.y, o.z], dtype=np.float64)
    if not np.isfinite(values).all() or np.abs(values).max() > MAX_ABS_VALUE:
        raise InvalidMessage(f"goal_pose position ({x}, {y}, {z}) or orientation is not finite or beyond "
                             f"|x| <= {MAX_ABS_VALUE:.0e}: expected a finite pose")
    meta = policy.meta
    if is_manipulation(meta.env_name):
        return cube_goal(meta.goal_template, (x, y, z), float(quaternion_yaw(o.w, o.x, o.y, o.z)))
    try:
        goal = policy.goal_from_xy(x, y)
    except ValueError as exc:
        raise InvalidMessage(
            f"goal_pose needs a navigation or cube policy ({exc}); publish a full goal of {goal_dim} values "
            "on the goal topic instead") from None
    return np.asarray(goal, dtype=np.float32)


def _float32_array(values: np.ndarray) -> array.array:
    """Bit-exact float32 copy in the type rclpy stores sequence fields as (no per-element checks)."""
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    return out


def vector_to_msg(values: np.ndarray, label: str) -> Float32MultiArray:
    """A 1-D array as Float32MultiArray with one dimension labelled `label` (e.g. STATE_DIM_LABEL)."""
    n = int(values.shape[0])
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n)]
    msg.data = _float32_array(values)
    return msg


def action_to_msg(action: np.ndarray) -> Float32MultiArray:
    """A 1-D action as Float32MultiArray with one labelled dimension."""
    return vector_to_msg(action, ACTION_DIM_LABEL)


def action_to_command(action: np.ndarray) -> Float64MultiArray:
    """The action as a ros2_control forward_command_controller takes it (float64, one labelled dimension)."""
    n = int(action.shape[0])
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=ACTION_DIM_LABEL, size=n, stride=n)]
    msg.data = array.array("d", np.asarray(action, dtype=np.float64).tobytes())
    return msg


def action_to_joint_state(action: np.ndarray, names: Sequence[str], field: str, stamp: Time) -> JointState:
    """The action as a stamped JointState: `names[i]` for channel i, the values in `field` (`velocity` or
    `effort`, see `world.action_channels`); the other fields empty, as the message allows."""
    msg = JointState(name=list(names))
    msg.header.stamp = stamp
    setattr(msg, field, array.array("d", np.asarray(action, dtype=np.float64).tobytes()))
    return msg


def subgoals_to_msg(subgoals: np.ndarray) -> Float32MultiArray:
    """The (H, obs_dim) subgoal chain, far to near, as a row-major 2-D Float32MultiArray."""
    h, d = (int(s) for s in subgoals.shape)
    msg = Float32MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=SUBGOAL_DIM_LABEL, size=h, stride=h * d),
        MultiArrayDimension(label=STATE_DIM_LABEL, size=d, stride=d),
    ]
    msg.data = _float32_array(subgoals)
    return msg


def subgoals_from_msg(msg: Float32MultiArray) -> np.ndarray:
    """Inverse of `subgoals_to_msg` for clients: an (H, state) array, row 0 the farthest subgoal."""
    dims = msg.layout.dim
    if len(dims) != 2:
        raise InvalidMessage(f"subgoals layout has {len(dims)} dims, expected 2 (subgoal x state)")
    h, d = dims[0].size, dims[1].size
    if len(msg.data) != h * d:
        raise InvalidMessage(f"subgoals has {len(msg.data)} values, expected {h} x {d} = {h * d}")
    return np.array(msg.data, dtype=np.float32).reshape(h, d)
