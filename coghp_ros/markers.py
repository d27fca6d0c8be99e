"""RViz markers for a decoded subgoal chain: a sphere per subgoal and a line strip agent -> goal.

Colours come from `coghp_core.palette` (nearest subgoal blue, then green, farthest red), so the chain
reads the same in RViz as in the Rerun recordings and plots.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from coghp_core.palette import CHAIN_COLOR, rgb01, subgoal_colors
from coghp_ros.world import chain_points, gripper_positions, is_manipulation

SUBGOAL_NS = "coghp_subgoals"
GRIPPER_NS = "coghp_subgoal_grippers"  # manipulation: where each subgoal puts the gripper
CHAIN_NS = "coghp_chain"
# Sized for OGBench mazes (4 m cells): visible at a whole-maze zoom without hiding the walls.
SPHERE_DIAMETER = 0.6
LINE_WIDTH = 0.08
# The arm's workspace is 0.35 x 0.7 m and its cubes 4 cm: markers the size of a cube.
MANIPULATION_SPHERE_DIAMETER = 0.04
MANIPULATION_LINE_WIDTH = 0.005
# Markers vanish this long after their last publication, so RViz never shows the chain of a node that
# stopped acting (or died) as if it were current. The node republishes them at 10 Hz while acting.
LIFETIME = Duration(sec=1, nanosec=0)

def position(state: np.ndarray, xy_indices: tuple[int, int] | None, env_name: str = "") -> Point:
    """Where a state sits in the world: its x, y (z = 0) for navigation, the cube's position for
    manipulation (`env_name` cube-*), else its first 3 dims."""
    if xy_indices is not None:
        return Point(x=float(state[xy_indices[0]]), y=float(state[xy_indices[1]]), z=0.0)
    if is_manipulation(env_name):
        return _point(chain_points(env_name, state)[0])
    xyz = [float(v) for v in state[:3]] + [0.0] * max(0, 3 - len(state))
    return Point(x=xyz[0], y=xyz[1], z=xyz[2])


def subgoal_color(rank: int, count: int) -> ColorRGBA:
    """Colour of the subgoal `rank` steps from the agent (0 = nearest) in a chain of `count`."""
    r, g, b = rgb01(subgoal_colors(count)[rank])
    return ColorRGBA(r=r, g=g, b=b, a=1.0)


def _point(xyz: np.ndarray) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def subgoal_markers(observation: np.ndarray, subgoals: np.ndarray, goal: np.ndarray,
                    xy_indices: tuple[int, int] | None, frame_id: str, stamp: Time,
                    env_name: str = "") -> MarkerArray:
    """Spheres for `subgoals` (far -> near rows, as the policy returns them) and the chain line.

    Marker ids are the subgoal's distance rank (0 = nearest), so each publication replaces the last.
    """
    near_to_far = subgoals[::-1]
    diameter = MANIPULATION_SPHERE_DIAMETER if is_manipulation(env_name) else SPHERE_DIAMETER
    count = len(near_to_far)
    markers: list[Marker] = []
    for rank, state in enumerate(near_to_far):
        m = Marker(ns=SUBGOAL_NS, id=rank, type=Marker.SPHERE, action=Marker.ADD)
        m.header.frame_id, m.header.stamp = frame_id, stamp
        m.pose.position = position(state, xy_indices, env_name)
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = diameter
        m.color = subgoal_color(rank, count)
        m.lifetime = LIFETIME
        markers.append(m)
        if is_manipulation(env_name):  # a smaller sphere where this subgoal puts the gripper
            grip = Marker(ns=GRIPPER_NS, id=rank, type=Marker.SPHERE, action=Marker.ADD, color=m.color,
                       lifetime=m.lifetime)
            grip.header.frame_id, grip.header.stamp = frame_id, stamp
            grip.pose.position = _point(gripper_positions(state)[0])
            grip.pose.orientation.w = 1.0
            grip.scale.x = grip.scale.y = grip.scale.z = diameter / 2
            markers.append(grip)
    line = Marker(ns=CHAIN_NS, id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    line.header.frame_id, line.header.stamp = frame_id, stamp
    line.pose.orientation.w = 1.0
    line.scale.x = MANIPULATION_LINE_WIDTH if is_manipulation(env_name) else LINE_WIDTH
    r, g, b = rgb01(CHAIN_COLOR)
    line.color = ColorRGBA(r=r, g=g, b=b, a=0.8)
    line.points = [position(s, xy_indices, env_name) for s in (observation, *near_to_far, goal)]
    line.lifetime = LIFETIME
    markers.append(line)
    return MarkerArray(markers=markers)


def clear_markers(frame_id: str, stamp: Time) -> MarkerArray:
    """One DELETEALL marker: removes the chain from RViz when the goal is forgotten or the node stops."""
    m = Marker(action=Marker.DELETEALL)
    m.header.frame_id, m.header.stamp = frame_id, stamp
    return MarkerArray(markers=[m])
