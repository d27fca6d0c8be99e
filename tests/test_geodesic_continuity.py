"""The continuous geodesic field of benchmarks/geodesic_continuity.py, against which the oracle critic's cell
distance (coghp_core.maze_geodesic) is measured for issue 32: what makes it a fair yardstick."""
from __future__ import annotations

import numpy as np
import pytest

from coghp_core.envs import make_env
from coghp_core.maze_geodesic import MazeGeodesic
from benchmark_modules import benchmark_module

OCTILE = np.sqrt(4 - 2 * np.sqrt(2))  # 8-connected lattice length / straight length, at most (22.5 degrees)
TASK4_GOAL = np.array([0.0, 20.0])  # pointmaze-medium cell (6, 1)


geo = benchmark_module("geodesic_continuity")


@pytest.fixture(scope="module")
def maze():
    env = make_env("pointmaze-medium-navigate-v0")
    yield env.unwrapped
    env.close()


@pytest.fixture(scope="module")
def field(maze):
    return geo.GeodesicField(maze, per_cell=8)


def test_continuous_through_corners_where_the_cell_distance_jumps(maze, field):
    from branch_diagnostic import bfs_path  # on sys.path through the benchmark module

    step = 0.02
    cell = MazeGeodesic(maze)
    task4 = bfs_path(maze, np.asarray(maze.ij_to_xy((6, 5)), float), TASK4_GOAL)
    for waypoints in (geo.ISSUE_PATH, task4):
        pts = geo.densify(waypoints, step)
        assert np.abs(np.diff(cell.distance(pts, TASK4_GOAL))).max() > 1.5  # the issue's jump, ~1.55 at a turn
        # Bilinear over nodes whose neighbours differ by at most one lattice step: |grad| <= sqrt 2.
        assert np.abs(np.diff(field.distance(pts, TASK4_GOAL))).max() <= step * np.sqrt(2) + 1e-9


def test_equals_the_straight_line_in_an_open_straight_corridor(maze, field):
    goal = np.asarray(maze.ij_to_xy((2, 4)), float)  # (12, 4): cells (2, 4) .. (5, 4) are free, a column
    y = np.linspace(4.0, 17.9, 140)
    on_axis = np.c_[np.full_like(y, 12.0), y]
    np.testing.assert_allclose(field.distance(on_axis, goal), y - 4.0, atol=1e-9)
    rng = np.random.default_rng(0)
    off_axis = np.c_[12.0 + rng.uniform(-1.99, 1.99, 200), rng.uniform(4.0, 17.9, 200)]
    straight = np.linalg.norm(off_axis - goal, axis=1)
    d = field.distance(off_axis, goal)
    assert (d >= straight - 1e-9).all() and (d <= OCTILE * (straight + field.h * np.sqrt(2))).all()


def test_never_below_the_straight_line_nor_above_the_cell_route(maze, field):
    rng = np.random.default_rng(1)
    free = np.argwhere(maze.maze_map == 0)
    centres = np.array([maze.ij_to_xy(tuple(c)) for c in free], float)
    pts = centres[rng.integers(len(free), size=2000)] + rng.uniform(-2.0, 2.0, size=(2000, 2))
    goals = centres[rng.integers(len(free), size=2000)]
    d = field.distance(pts, goals)
    assert (d >= np.linalg.norm(pts - goals, axis=1) - 1e-9).all()
    # The cell route (to the next cell's centre, then centre to centre) is a path in the free space too.
    assert (d <= OCTILE * (MazeGeodesic(maze).distance(pts, goals) + field.h * np.sqrt(2))).all()


def test_increases_into_the_dead_end_and_does_not_pass_its_pinch(field):
    # Task 4's start cell (6, 5), x 14..18 at y 18..22, is a dead end open to the east; its south-west corner
    # (14, 18) touches the free cell (5, 4) diagonally, between two walls. Westward, deeper in, the goal (0, 20) is
    # nearer as the crow flies and through the pinch, but the way out is back east.
    for y in (18.3, 20.0, 21.7):
        pts = np.c_[np.linspace(18.0, 14.05, 200), np.full(200, y)]
        assert (np.diff(field.distance(pts, TASK4_GOAL)) > 0).all(), y


def test_advantage_factors_into_a_level_and_the_progress():
    rng = np.random.default_rng(2)
    d_s, d_t = rng.uniform(0, 40, 100), rng.uniform(0, 40, 100)
    np.testing.assert_allclose(geo.advantage(d_s, d_t, 0.191, 0.99, level_of=d_s),
                               geo.advantage(d_s, d_t, 0.191, 0.99), rtol=1e-9, atol=1e-9)
