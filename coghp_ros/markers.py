"""RViz markers for a decoded subgoal chain: a sphere per subgoal and a line strip agent -> goal.

Colours come from `coghp_core.palette` (nearest subgoal blue, then green, farthest red), so the chain
reads the same in RViz as in the Rerun recordings and plots.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from coghp_core.palette import CHAIN_COLOR, rgb01, subgoal_colors

SUBGOAL_NS = "coghp_subgoals"
CHAIN_NS = "coghp_chain"
# Sized for OGBench mazes (4 m cells): visible at a whole-maze zoom without hiding the walls.
SPHERE_DIAMETER = 0.6
LINE_WIDTH = 0.08

def position(state: np.ndarray, xy_indices: tuple[int, int] | None) -> Point:
    """Where a state sits in the world: its x, y (z = 0) for navigation, else its first 3 dims."""
    if xy_indices is not None:
        return Point(x=float(state[xy_indices[0]]), y=float(state[xy_indices[1]]), z=0.0)
    xyz = [float(v) for v in state[:3]] + [0.0] * max(0, 3 - len(state))
    return Point(x=xyz[0], y=xyz[1], z=xyz[2])


def subgoal_color(rank: int, count: int) -> ColorRGBA:
    """Colour of the subgoal `rank` steps from the agent (0 = nearest) in a chain of `count`."""
    r, g, b = rgb01(subgoal_colors(count)[rank])
    return ColorRGBA(r=r, g=g, b=b, a=1.0)


def subgoal_markers(observation: np.ndarray, subgoals: np.ndarray, goal: np.ndarray,
                    xy_indices: tuple[int, int] | None, frame_id: str, stamp: Time) -> MarkerArray:
    """Spheres for `subgoals` (far -> near rows, as the policy returns them) and the chain line.

    Marker ids are the subgoal's distance rank (0 = nearest), so each publication replaces the last.
    """
    near_to_far = subgoals[::-1]
    count = len(near_to_far)
    markers: list[Marker] = []
    for rank, state in enumerate(near_to_far):
        m = Marker(ns=SUBGOAL_NS, id=rank, type=Marker.SPHERE, action=Marker.ADD)
        m.header.frame_id, m.header.stamp = frame_id, stamp
        m.pose.position = position(state, xy_indices)
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = SPHERE_DIAMETER
        m.color = subgoal_color(rank, count)
        markers.append(m)
    line = Marker(ns=CHAIN_NS, id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    line.header.frame_id, line.header.stamp = frame_id, stamp
    line.pose.orientation.w = 1.0
    line.scale.x = LINE_WIDTH
    r, g, b = rgb01(CHAIN_COLOR)
    line.color = ColorRGBA(r=r, g=g, b=b, a=0.8)
    line.points = [position(s, xy_indices) for s in (observation, *near_to_far, goal)]
    markers.append(line)
    return MarkerArray(markers=markers)


def clear_markers(frame_id: str, stamp: Time) -> MarkerArray:
    """One DELETEALL marker: removes the chain from RViz when the goal is forgotten."""
    m = Marker(action=Marker.DELETEALL)
    m.header.frame_id, m.header.stamp = frame_id, stamp
    return MarkerArray(markers=[m])
