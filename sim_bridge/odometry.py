"""Odometry and TF frames of the simulated agent (REP-105 frames, REP-103 SI units); no node here.

The simulation knows the true pose, so `odom` coincides with `map` (an identity map -> odom, as a
perfect localiser would publish it) and odom -> base_link is the agent's pose. The arm is fixed:
base_link is its mount and the gripper is a frame of its own under it. Velocities are finite
differences over one control step: linear in m/s and angular in rad/s, both in the base_link frame
as nav_msgs/Odometry's twist is defined.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (x, y, z, w)."""
    return np.array([-q[0], -q[1], -q[2], q[3]])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vector `v` rotated by the unit quaternion `q` (x, y, z, w)."""
    return quat_mul(quat_mul(q, np.array([*v, 0.0])), quat_conj(q))[:3]


def body_twist(prev: tuple[np.ndarray, np.ndarray], now: tuple[np.ndarray, np.ndarray],
               dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(linear m/s, angular rad/s) in the body frame of `now`, from two (position, quaternion) poses."""
    (p0, q0), (p1, q1) = prev, now
    linear = rotate(quat_conj(q1), (p1 - p0) / dt)
    dq = quat_mul(quat_conj(q0), q1)  # rotation from the old body frame to the new one
    if dq[3] < 0:
        dq = -dq  # the short way round
    sin_half = float(np.linalg.norm(dq[:3]))
    angle = 2.0 * np.arctan2(sin_half, dq[3])
    angular = dq[:3] / sin_half * angle / dt if sin_half > 1e-12 else np.zeros(3)
    return linear, angular


def odometry_msg(stamp: Time, pose: tuple[np.ndarray, np.ndarray], twist: tuple[np.ndarray, np.ndarray],
                 odom_frame: str, base_frame: str) -> Odometry:
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, odom_frame, base_frame
    (p, q), (v, w) = pose, twist
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = (float(x) for x in p)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(x) for x in q)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = (float(x) for x in v)
    msg.twist.twist.angular.x, msg.twist.twist.angular.y, msg.twist.twist.angular.z = (float(x) for x in w)
    return msg  # covariances stay 0: the simulation's pose is exact


def relative_pose(parent: tuple[np.ndarray, np.ndarray], child: tuple[np.ndarray, np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The pose of `child` in the frame of `parent`, both (position, quaternion xyzw) in one frame."""
    (pp, pq), (cp, cq) = parent, child
    return rotate(quat_conj(pq), np.asarray(cp) - pp), quat_mul(quat_conj(pq), cq)


def transform(stamp: Time, parent_frame: str, child_frame: str, pose: tuple[np.ndarray, np.ndarray]
              ) -> TransformStamped:
    """`child_frame` at `pose` (position, quaternion xyzw) in `parent_frame`."""
    t = TransformStamped()
    t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, parent_frame, child_frame
    p, q = pose
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(x) for x in p)
    r = t.transform.rotation
    r.x, r.y, r.z, r.w = (float(x) for x in q)
    return t


IDENTITY = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))


def transforms(stamp: Time, pose: tuple[np.ndarray, np.ndarray], map_frame: str, odom_frame: str,
               base_frame: str) -> list[TransformStamped]:
    """map -> odom (identity) and odom -> base_link (the agent's pose), for a tf2_msgs/TFMessage."""
    return [transform(stamp, map_frame, odom_frame, IDENTITY), transform(stamp, odom_frame, base_frame, pose)]


def arm_transforms(stamp: Time, base: tuple[np.ndarray, np.ndarray], gripper: tuple[np.ndarray, np.ndarray],
                   map_frame: str, odom_frame: str, base_frame: str, gripper_frame: str) -> list[TransformStamped]:
    """A fixed arm: map -> odom (identity), odom -> base_link (the arm's mount), base_link -> gripper."""
    return [*transforms(stamp, base, map_frame, odom_frame, base_frame),
            transform(stamp, base_frame, gripper_frame, relative_pose(base, gripper))]
