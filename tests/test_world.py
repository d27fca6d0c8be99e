"""Where state values are in the world (coghp_ros/world.py), checked against the envs' own MuJoCo data,
and the RViz markers that use it for the arm."""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time

from coghp_ros.markers import CHAIN_NS, GRIPPER_NS, SUBGOAL_NS, subgoal_markers
from coghp_ros.world import (CUBE_HALF_SIZE, PER_CUBE, PROPRIO_DIM, ant_yaw, chain_points, cube_goal, cube_positions,
                             cube_quaternions_xyzw, gripper_positions, num_cubes, quaternion_yaw)
from sim_bridge.sim import Simulation


@pytest.fixture(scope="module")
def cube_states() -> tuple[Simulation, np.ndarray, dict]:
    sim = Simulation("cube-double-play-v0", seed=0)
    obs, _ = sim.reset(2, seed=5)
    for t in range(5):
        obs = sim.step(np.cos(np.arange(5) * (t + 1))).observation
    return sim, obs, sim.env.unwrapped.compute_ob_info()


def test_cube_layout_matches_the_envs_own_state(cube_states):
    _, obs, info = cube_states
    assert num_cubes(len(obs)) == 2
    np.testing.assert_allclose(gripper_positions(obs)[0], info["proprio/effector_pos"], atol=1e-6)
    for i in range(2):
        np.testing.assert_allclose(cube_positions(obs)[0, i], info[f"privileged/block_{i}_pos"], atol=1e-6)
        w, x, y, z = info[f"privileged/block_{i}_quat"]
        np.testing.assert_allclose(cube_quaternions_xyzw(obs)[0, i], [x, y, z, w], atol=1e-6)
    np.testing.assert_allclose(chain_points("cube-double-play-v0", obs)[0], info["privileged/block_0_pos"], atol=1e-6)


def test_ant_yaw_is_the_torso_heading_for_any_quaternion_scale():
    yaw = 0.7
    q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])  # w, x, y, z: a turn about z
    for scale in (1.0, 0.93, 1.2):
        state = np.concatenate([[1.0, 2.0, 0.5], scale * q, np.zeros(22)])
        assert ant_yaw(state)[0] == pytest.approx(yaw)
    tilted = np.array([np.cos(0.2), np.sin(0.2), 0.0, 0.0])  # rolled about x only: still facing +x
    assert ant_yaw(np.concatenate([[0, 0, 0.5], tilted, np.zeros(22)]))[0] == pytest.approx(0.0, abs=1e-12)


def test_arm_markers_sit_at_the_subgoals_cube_and_gripper(cube_states):
    sim, obs, _ = cube_states
    goal = sim.goal
    chain = np.stack([goal, 0.5 * (goal + obs), obs + 0.1])  # far -> near
    msg = subgoal_markers(obs, chain, goal, None, "map", Time(), env_name=sim.env_name)
    spheres = [m for m in msg.markers if m.ns == SUBGOAL_NS]
    grippers = [m for m in msg.markers if m.ns == GRIPPER_NS]
    (line,) = [m for m in msg.markers if m.ns == CHAIN_NS]
    near_first = chain[::-1]

    def xyz(p) -> list[float]:
        return [p.x, p.y, p.z]

    np.testing.assert_allclose([xyz(m.pose.position) for m in spheres], cube_positions(near_first)[:, 0], atol=1e-6)
    np.testing.assert_allclose([xyz(m.pose.position) for m in grippers], gripper_positions(near_first), atol=1e-6)
    assert [m.id for m in spheres] == [m.id for m in grippers] == [0, 1, 2]
    assert [m.color for m in spheres] == [m.color for m in grippers]
    np.testing.assert_allclose([xyz(p) for p in line.points],
                               cube_positions(np.stack([obs, *near_first, goal]))[:, 0], atol=1e-6)
    assert spheres[0].scale.x < 0.1 and line.scale.x < 0.01  # cube-sized, not maze-sized
    # A maze keeps its x, y on the floor and has no gripper markers.
    maze = subgoal_markers(np.array([1.0, 2.0]), np.array([[3.0, 4.0]]), np.array([5.0, 6.0]), (0, 1), "map", Time(),
                           env_name="pointmaze-medium-navigate-v0")
    assert not [m for m in maze.markers if m.ns == GRIPPER_NS]
    assert xyz(maze.markers[0].pose.position) == [3.0, 4.0, 0.0] and maze.markers[0].scale.x == pytest.approx(0.6)


def test_a_cube_goal_round_trips_through_the_layout(cube_states):
    """goal_pose for the arm: the completed goal puts the cube where it was asked, turned as asked,
    and keeps everything else of the template (the arm, the other cube)."""
    sim, _, _ = cube_states
    template = sim.goal.astype(np.float32)
    yaw = 2.5
    goal = cube_goal(template, (0.40, -0.12, 0.0), yaw)  # z 0: a cube rests on the table, at its half size
    np.testing.assert_allclose(cube_positions(goal)[0, 0], [0.40, -0.12, CUBE_HALF_SIZE], atol=1e-6)
    x, y, z, w = cube_quaternions_xyzw(goal)[0, 0]
    assert quaternion_yaw(w, x, y, z) == pytest.approx(yaw, abs=1e-6) and (x, y) == (0.0, 0.0)
    np.testing.assert_allclose(goal[PROPRIO_DIM + 7:PROPRIO_DIM + 9], [np.cos(yaw), np.sin(yaw)], atol=1e-6)
    np.testing.assert_array_equal(goal[:PROPRIO_DIM], template[:PROPRIO_DIM])
    np.testing.assert_array_equal(goal[PROPRIO_DIM + PER_CUBE:], template[PROPRIO_DIM + PER_CUBE:])
    np.testing.assert_allclose(cube_positions(cube_goal(template, (0.3, 0.1, 0.1), 0.0))[0, 0], [0.3, 0.1, 0.1],
                               atol=1e-6)  # above the table: as given
