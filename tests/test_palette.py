"""One colour palette for every view (Rerun, RViz markers, plots), readable on Rerun's dark background."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from coghp_core import palette

REPO = Path(__file__).resolve().parents[1]
DRAWN_IN_RERUN = ("SUBGOAL_NEAR", "SUBGOAL_MID", "SUBGOAL_FAR", "GOAL_COLOR", "GOAL_CUBE_COLOR", "AGENT_COLOR",
                  "OBJECT_COLOR", "PATH_COLOR", "CHAIN_COLOR", "GRIPPER_CHAIN_COLOR", "WALL_COLOR", "WORKSPACE_COLOR",
                  "SUCCESS_COLOR")


def test_contrast_ratio_is_wcag():
    assert round(palette.contrast_ratio([0, 0, 0], [255, 255, 255]), 2) == 21.0
    assert palette.contrast_ratio([30, 30, 30], [30, 30, 30]) == 1.0
    assert round(palette.contrast_ratio([118, 118, 118], [255, 255, 255]), 1) == 4.5  # WCAG's grey at AA


def test_every_colour_drawn_in_rerun_reads_on_the_dark_background():
    ratios = {name: palette.contrast_ratio(getattr(palette, name), palette.DARK_BACKGROUND) for name in DRAWN_IN_RERUN}
    assert all(r >= 3.0 for r in ratios.values()), ratios
    for colors in (palette.ACTION_COLORS, palette.subgoal_colors(5)):
        assert all(palette.contrast_ratio(c, palette.DARK_BACKGROUND) >= 3.0 for c in colors)
    # The agent used to be [30, 30, 30]: invisible there.
    assert palette.contrast_ratio([30, 30, 30], palette.DARK_BACKGROUND) < 1.2


def test_subgoal_colours_run_near_blue_to_far_red():
    np.testing.assert_array_equal(palette.subgoal_colors(1), [palette.SUBGOAL_NEAR])
    np.testing.assert_array_equal(palette.subgoal_colors(2), [palette.SUBGOAL_NEAR, palette.SUBGOAL_FAR])
    np.testing.assert_array_equal(palette.subgoal_colors(3), [palette.SUBGOAL_NEAR, palette.SUBGOAL_MID,
                                                              palette.SUBGOAL_FAR])
    assert palette.subgoal_colors(0).shape == (0, 3)
    assert palette.rgb01([255, 0, 51]) == (1.0, 0.0, 0.2)


def test_no_other_module_defines_a_palette():
    """RGB triples for drawing live in coghp_core/palette.py only (the three palettes that disagreed)."""
    triple = re.compile(r"(COLOR|_NEAR|_MID|_FAR)\w*\s*=\s*[\[(]\s*\d")
    offenders = [str(p.relative_to(REPO)) for d in ("coghp_core", "coghp_ros", "sim_bridge")
                 for p in (REPO / d).rglob("*.py") if p.name != "palette.py" and triple.search(p.read_text())]
    assert offenders == []
    for consumer in ("coghp_ros/markers.py", "coghp_ros/rerun_log.py", "coghp_core/plots.py"):
        assert "coghp_core.palette import" in (REPO / consumer).read_text(), consumer
