"""Subgoal markers for RViz (message construction only; no ROS context needed)."""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from visualization_msgs.msg import Marker

from coghp_core.palette import SUBGOAL_FAR, SUBGOAL_MID, SUBGOAL_NEAR
from coghp_ros.markers import CHAIN_NS, SUBGOAL_NS, clear_markers, position, subgoal_color, subgoal_markers

STAMP = Time(sec=12, nanosec=34)


def _rgb(c) -> tuple[int, int, int]:
    """A ColorRGBA (float32 0..1) back on the palette's 0..255 scale."""
    return (round(c.r * 255), round(c.g * 255), round(c.b * 255))


BLUE, GREEN, RED = tuple(SUBGOAL_NEAR), tuple(SUBGOAL_MID), tuple(SUBGOAL_FAR)


def _xy(p) -> tuple[float, float, float]:
    return (p.x, p.y, p.z)


def test_colors_nearest_blue_middle_green_farthest_red():
    assert [_rgb(subgoal_color(i, 3)) for i in range(3)] == [BLUE, GREEN, RED]
    assert [_rgb(subgoal_color(i, 2)) for i in range(2)] == [BLUE, RED]
    assert _rgb(subgoal_color(0, 1)) == BLUE
    # H = 5 interpolates: blue, blue-green, green, green-red, red.
    half = [tuple(round((a + b) / 2) for a, b in zip(x, y)) for x, y in ((BLUE, GREEN), (GREEN, RED))]
    assert [_rgb(subgoal_color(i, 5)) for i in range(5)] == [BLUE, half[0], GREEN, half[1], RED]


def test_position_uses_xy_indices_else_first_dims():
    state = np.array([9.0, 1.5, 2.5, 3.5, 4.5], dtype=np.float32)
    assert _xy(position(state, (1, 3))) == (1.5, 3.5, 0.0)
    assert _xy(position(state, None)) == (9.0, 1.5, 2.5)
    assert _xy(position(state[:2], None)) == (9.0, 1.5, 0.0)


def test_markers_spheres_and_chain_in_order():
    obs = np.array([0.0, 0.0, 0.1, 0.2], dtype=np.float32)
    goal = np.array([9.0, 9.0, 0.0, 0.0], dtype=np.float32)
    far_to_near = np.array([[6.0, 6.0, 0, 0], [4.0, 4.0, 0, 0], [2.0, 2.0, 0, 0]], dtype=np.float32)
    arr = subgoal_markers(obs, far_to_near, goal, (0, 1), "map", STAMP)
    spheres = [m for m in arr.markers if m.ns == SUBGOAL_NS]
    (line,) = [m for m in arr.markers if m.ns == CHAIN_NS]
    assert [m.type for m in spheres] == [Marker.SPHERE] * 3
    assert [m.id for m in spheres] == [0, 1, 2]  # id = rank from the agent
    assert [_xy(m.pose.position) for m in spheres] == [(2, 2, 0), (4, 4, 0), (6, 6, 0)]
    assert [_rgb(m.color) for m in spheres] == [BLUE, GREEN, RED]
    assert line.type == Marker.LINE_STRIP
    assert [_xy(p) for p in line.points] == [(0, 0, 0), (2, 2, 0), (4, 4, 0), (6, 6, 0), (9, 9, 0)]
    for m in arr.markers:
        assert m.header.frame_id == "map"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (12, 34)
        assert m.action == Marker.ADD
        assert m.pose.orientation.w == 1.0


def test_no_subgoals_leaves_the_line_agent_to_goal():
    arr = subgoal_markers(np.zeros(2, np.float32), np.zeros((0, 2), np.float32), np.ones(2, np.float32),
                          None, "world", STAMP)
    assert [m.ns for m in arr.markers] == [CHAIN_NS]
    assert [_xy(p) for p in arr.markers[0].points] == [(0, 0, 0), (1, 1, 0)]


@pytest.mark.parametrize("frame", ["map", "odom"])
def test_clear_is_one_deleteall(frame):
    arr = clear_markers(frame, STAMP)
    assert [(m.action, m.header.frame_id) for m in arr.markers] == [(Marker.DELETEALL, frame)]


def test_every_marker_expires_unless_renewed():
    arr = subgoal_markers(np.zeros(2, np.float32), np.ones((3, 2), np.float32), np.ones(2, np.float32),
                          (0, 1), "map", STAMP)
    assert [(m.lifetime.sec, m.lifetime.nanosec) for m in arr.markers] == [(1, 0)] * 4  # 0 would mean forever
