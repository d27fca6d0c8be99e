"""Input validation and message conversion (no ROS context needed)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float32MultiArray

from coghp_ros.messages import (
    MAX_ABS_VALUE, STATE_DIM_LABEL, InvalidMessage, action_to_msg, goal_from_pose, subgoals_from_msg,
    subgoals_to_msg, vector_from_data,
)
from coghp_ros.world import cube_positions


def _data(values) -> object:
    """What a subscriber callback sees in msg.data (an array.array('f'))."""
    return Float32MultiArray(data=list(values)).data


class _NavigationGoals:
    """Stands in for Policy.goal_from_xy: a 4-value template with x, y at indices 0, 1."""

    meta = SimpleNamespace(env_name="pointmaze-medium-navigate-v0")

    def goal_from_xy(self, x: float, y: float) -> np.ndarray:
        return np.array([x, y, 0.5, -0.5], dtype=np.float32)


class _NoPosition:
    meta = SimpleNamespace(env_name="scene-play-v0")

    def goal_from_xy(self, x: float, y: float) -> np.ndarray:
        raise ValueError("this policy has no xy_indices")


class _CubeGoals:
    """A cube-single policy: 28-value template (19 arm values, then one cube's 9)."""

    meta = SimpleNamespace(env_name="cube-single-noisy-v0", goal_template=tuple(np.linspace(-1.0, 1.0, 28)))

    def goal_from_xy(self, x: float, y: float) -> np.ndarray:
        raise AssertionError("a cube goal is not an x, y goal")


def test_valid_vector_is_an_exact_float32_copy():
    values = [0.1, -2.5, 3.0e5, 7.0]
    vec = vector_from_data(_data(values), 4, "observation")
    assert vec.dtype == np.float32
    np.testing.assert_array_equal(vec, np.array(values, dtype=np.float32))


@pytest.mark.parametrize("values, expected_text", [
    ([], "empty observation: expected 4 values"),
    ([1.0, 2.0, 3.0], "observation has length 3, expected 4"),
    ([0.0] * 100_000, "observation has length 100000, expected 4"),
    ([1.0, 2.0, float("nan"), 4.0], "observation has nan at index 2: expected 4 finite values"),
    ([1.0, float("-inf"), 3.0, 4.0], "observation has -inf at index 1: expected 4 finite values"),
    ([1.0, 2.0, 3.0, 1e30], "observation has 1e+30 at index 3, beyond |x| <= 1e+06: expected 4 values"),
])
def test_bad_vector_names_problem_and_expected_length(values, expected_text):
    with pytest.raises(InvalidMessage) as info:
        vector_from_data(_data(values), 4, "observation")
    text = str(info.value)
    assert text.startswith(expected_text)
    assert "\n" not in text


def test_limit_is_inclusive():
    vec = vector_from_data(_data([MAX_ABS_VALUE, -MAX_ABS_VALUE]), 2, "goal")
    np.testing.assert_array_equal(vec, [MAX_ABS_VALUE, -MAX_ABS_VALUE])


def test_action_message_round_trips_bit_exact():
    action = np.array([0.123456789, -1.0, 1.0], dtype=np.float32)
    msg = action_to_msg(action)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [("action", 3, 3)]
    np.testing.assert_array_equal(np.asarray(msg.data, dtype=np.float32), action)


def test_subgoal_layout_is_subgoal_by_state_far_to_near():
    subgoals = np.arange(12, dtype=np.float32).reshape(3, 4) / 7  # rows: z_3 (far), z_2, z_1 (near)
    msg = subgoals_to_msg(subgoals)
    sub_dim, state_dim = msg.layout.dim
    assert sub_dim.label.startswith("subgoal") and "far to near" in sub_dim.label
    assert "row 0 = z_H farthest" in sub_dim.label and "last row = z_1 nearest" in sub_dim.label
    assert (sub_dim.size, sub_dim.stride) == (3, 12)
    assert (state_dim.label, state_dim.size, state_dim.stride) == (STATE_DIM_LABEL, 4, 4)
    np.testing.assert_array_equal(subgoals_from_msg(msg), subgoals)


def test_empty_subgoal_chain_has_consistent_layout():
    msg = subgoals_to_msg(np.zeros((0, 4), dtype=np.float32))
    assert [d.size for d in msg.layout.dim] == [0, 4]
    assert subgoals_from_msg(msg).shape == (0, 4)


def test_subgoals_from_inconsistent_message_is_refused():
    msg = subgoals_to_msg(np.zeros((2, 4), dtype=np.float32))
    msg.data = msg.data[:-1]
    with pytest.raises(InvalidMessage, match="expected 2 x 4 = 8"):
        subgoals_from_msg(msg)


def _pose(x: float, y: float, frame: str = "") -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, 3.0
    return msg


@pytest.mark.parametrize("frame", ["", "map"])
def test_goal_pose_writes_xy_into_template(frame):
    goal = goal_from_pose(_pose(12.5, -3.25, frame), _NavigationGoals(), "map", 4)
    assert goal.dtype == np.float32
    np.testing.assert_array_equal(goal, [12.5, -3.25, 0.5, -0.5])


def test_goal_pose_in_another_frame_is_refused():
    with pytest.raises(InvalidMessage, match="frame 'odom', expected 'map'"):
        goal_from_pose(_pose(1.0, 2.0, "odom"), _NavigationGoals(), "map", 4)


@pytest.mark.parametrize("x", [float("nan"), float("inf"), 1e9])
def test_goal_pose_with_bad_position_is_refused(x):
    with pytest.raises(InvalidMessage, match=r"is not finite or beyond \|x\| <= 1e\+06: expected a finite pose"):
        goal_from_pose(_pose(x, 0.0), _NavigationGoals(), "map", 4)


def test_goal_pose_for_policy_without_position_points_to_goal_topic():
    with pytest.raises(InvalidMessage, match="needs a navigation or cube policy.*full goal of 9 values"):
        goal_from_pose(_pose(1.0, 2.0), _NoPosition(), "map", 9)


def test_goal_pose_for_the_arm_places_the_cube_with_the_poses_yaw():
    msg = _pose(0.5, -0.1)  # z = 3.0 in _pose: above the table, kept
    yaw = -2.0
    msg.pose.orientation.w, msg.pose.orientation.z = np.cos(yaw / 2), np.sin(yaw / 2)
    goal = goal_from_pose(msg, _CubeGoals(), "map", 28)
    np.testing.assert_allclose(cube_positions(goal)[0, 0], [0.5, -0.1, 3.0], atol=1e-6)
    np.testing.assert_allclose(goal[19 + 7:], [np.cos(yaw), np.sin(yaw)], atol=1e-6)
    np.testing.assert_array_equal(goal[:19], np.float32(_CubeGoals.meta.goal_template[:19]))  # the arm: template
    msg.pose.orientation.x = float("nan")
    with pytest.raises(InvalidMessage, match="orientation is not finite"):
        goal_from_pose(msg, _CubeGoals(), "map", 28)
