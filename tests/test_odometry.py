"""sim_node's odometry and TF frames: body-frame velocities from two poses, REP-105 frame chain."""
import math

import numpy as np
from builtin_interfaces.msg import Time

from sim_bridge.odometry import body_twist, odometry_msg, rotate, transforms


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def test_rotate_by_a_quarter_turn_about_z():
    np.testing.assert_allclose(rotate(yaw_quat(math.pi / 2), np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0], atol=1e-12)


def test_twist_is_in_the_body_frame():
    # Facing +y (yaw 90 deg) and moving +y in the world at 2 m/s: forward (body +x) at 2 m/s.
    q = yaw_quat(math.pi / 2)
    linear, angular = body_twist((np.zeros(3), q), (np.array([0.0, 0.2, 0.0]), q), dt=0.1)
    np.testing.assert_allclose(linear, [2.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(angular, [0.0, 0.0, 0.0], atol=1e-12)


def test_turning_gives_the_yaw_rate_either_way():
    for yaw0, dyaw in ((0.3, 0.05), (3.1, 0.1), (-0.2, -0.08)):  # 3.1 + 0.1 wraps past pi
        _, angular = body_twist((np.zeros(3), yaw_quat(yaw0)), (np.zeros(3), yaw_quat(yaw0 + dyaw)), dt=0.05)
        np.testing.assert_allclose(angular, [0.0, 0.0, dyaw / 0.05], atol=1e-9)


def test_frames_chain_map_odom_base_link():
    stamp = Time(sec=3, nanosec=5)
    pose = (np.array([1.0, 2.0, 0.5]), yaw_quat(0.4))
    identity, base = transforms(stamp, pose, "map", "odom", "base_link")
    assert (identity.header.frame_id, identity.child_frame_id) == ("map", "odom")
    assert identity.transform.rotation.w == 1.0 and identity.transform.translation.x == 0.0
    assert (base.header.frame_id, base.child_frame_id) == ("odom", "base_link")
    t = base.transform.translation
    assert (t.x, t.y, t.z) == (1.0, 2.0, 0.5) and base.transform.rotation.z == yaw_quat(0.4)[2]
    odom = odometry_msg(stamp, pose, (np.array([1.0, 0, 0]), np.array([0, 0, 0.5])), "odom", "base_link")
    assert (odom.header.frame_id, odom.child_frame_id, odom.header.stamp) == ("odom", "base_link", stamp)
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (1.0, 0.5)
