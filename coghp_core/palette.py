"""The colours every view of a run shares: Rerun recordings, RViz markers and the PNG plots (0..255 RGB).

Subgoals run from the nearest (blue) through green to the farthest (red), interpolated for longer
chains. Every colour Rerun draws keeps a contrast ratio of at least 3:1 (WCAG 2) against
`DARK_BACKGROUND`, which the recording's blueprint sets as the 3D view's background, so the ratio
holds for the colour actually behind the points (the table top, a surface, is the exception).
"""
from __future__ import annotations

import numpy as np

SUBGOAL_NEAR, SUBGOAL_MID, SUBGOAL_FAR = [70, 140, 255], [40, 210, 90], [240, 60, 60]
GOAL_COLOR = [255, 190, 0]
GOAL_CUBE_COLOR = [255, 190, 0, 110]  # translucent: the cube shows through when it reaches its goal
AGENT_COLOR = [0, 225, 225]
OBJECT_COLOR = [235, 90, 235]
PATH_COLOR = [175, 175, 195]
CHAIN_COLOR = [225, 225, 225]
GRIPPER_CHAIN_COLOR = [0, 160, 160]
WALL_COLOR = [160, 160, 170]
WORKSPACE_COLOR = [110, 110, 125]
TABLE_COLOR = [90, 75, 60]
SUCCESS_COLOR = [0, 230, 0]
# Action channels: eight hues that tell apart on a dark plot (the ant has eight joints).
ACTION_COLORS = [[230, 159, 0], [86, 180, 233], [0, 200, 140], [240, 228, 66], [80, 140, 255],
                 [235, 110, 30], [220, 120, 180], [200, 200, 200]]
DARK_BACKGROUND = [22, 24, 29]


def subgoal_colors(h: int) -> np.ndarray:
    """(h, 3) uint8 colours of z_1..z_h, nearest first: blue -> green -> red (h = 2: blue, red)."""
    near, mid, far = (np.array(c, dtype=np.float64) for c in (SUBGOAL_NEAR, SUBGOAL_MID, SUBGOAL_FAR))
    t = np.linspace(0.0, 1.0, max(h, 0))[:, None]
    out = np.where(t <= 0.5, near + 2 * t * (mid - near), mid + (2 * t - 1) * (far - mid))
    return out.round().astype(np.uint8).reshape(max(h, 0), 3)


def rgb01(color) -> tuple[float, float, float]:
    """A 0..255 colour as the 0..1 floats that matplotlib and ROS ColorRGBA take."""
    r, g, b = (float(v) / 255.0 for v in color[:3])
    return r, g, b


def contrast_ratio(a, b) -> float:
    """WCAG 2 contrast ratio of two 0..255 colours (1: identical, 21: black on white)."""
    def luminance(c) -> float:
        lin = [v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4 for v in rgb01(c)]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    hi, lo = sorted((luminance(a), luminance(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)
