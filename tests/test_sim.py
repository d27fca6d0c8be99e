"""The plain simulation classes, without ROS: tasks, action validation, determinism, limits, success, camera,
episode scheduling and subgoal-chain matching."""
from __future__ import annotations

import numpy as np
import pytest

from coghp_core.errors import ConfigError
from coghp_ros.world import chain_points
from sim_bridge.chains import ChainMatcher
from sim_bridge.episodes import ALL_TASKS, EpisodeResult, EpisodeSchedule, summary_line
from coghp_core.envs import episode_seed
from sim_bridge.sim import Simulation

MAZE = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def maze() -> Simulation:
    return Simulation(MAZE, seed=0)


def test_registration_facts(maze):
    assert maze.max_episode_steps == 1000
    assert maze.action_dim == 2 and maze.obs_dim == 2
    assert maze.dt == pytest.approx(0.1)  # frame_skip 5 × 0.02 s
    assert maze.num_tasks == 5


@pytest.mark.parametrize("task", [1, 2, 3, 4, 5])
def test_reset_gives_the_tasks_goal(maze, task):
    obs, goal = maze.reset(task)
    info = maze.env.unwrapped.task_infos[task - 1]
    # OGBench adds uniform noise of at most a quarter cell (1.0 m) per axis to start and goal.
    assert np.abs(goal[:2] - np.array(info["goal_xy"])).max() <= 1.0
    assert np.abs(obs[:2] - np.array(maze.env.unwrapped.ij_to_xy(info["init_ij"]))).max() <= 1.0
    np.testing.assert_allclose(goal[:2], maze.env.unwrapped.cur_goal_xy, atol=1e-5)
    assert maze.task_id == task and maze.episode_step == 0 and not maze.done


@pytest.mark.parametrize("bad, why", [
    ([0.5], "1 values, expected 2"),
    ([0.1, 0.2, 0.3], "3 values, expected 2"),
    ([np.nan, 0.0], "NaN or Inf"),
    ([0.0, np.inf], "NaN or Inf"),
    ("left", "not numeric"),
])
def test_bad_action_is_replaced_by_zero_action(bad, why):
    a, b = Simulation(MAZE, seed=4), Simulation(MAZE, seed=4)
    a.reset(2)
    b.reset(2)
    ra, rb = a.step(bad), b.step([0.0, 0.0])
    assert why in ra.rejected and rb.rejected == ""
    np.testing.assert_array_equal(ra.action, [0.0, 0.0])
    np.testing.assert_array_equal(ra.observation, rb.observation)
    assert ra.step == 1 and not ra.done  # the episode goes on
    assert a.step([0.3, -0.2]).rejected == ""


def test_actions_are_clipped_to_the_action_space(maze):
    maze.reset(1)
    r = maze.step([5.0, -3.0])
    np.testing.assert_array_equal(r.action, [1.0, -1.0])
    assert r.rejected == ""


def _rollout(sim: Simulation, tasks: list[int], steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(123)  # the same action sequence for every sim
    out = []
    for t in tasks:
        obs, goal = sim.reset(t)
        out += [obs, goal]
        for _ in range(steps):
            out.append(sim.step(rng.uniform(-1, 1, sim.action_dim)).observation)
    return out


def test_episode_seed_is_one_function_for_eval_and_the_sim():
    import coghp_core.evaluate
    import sim_bridge.episodes

    assert episode_seed(0, 1, 0) == 1000 and episode_seed(7, 3, 4) == 3011
    assert coghp_core.evaluate.episode_seed is episode_seed is sim_bridge.episodes.episode_seed


def test_seeded_reset_replays_the_episode(maze):
    a = maze.reset(3, seed=42)
    maze.step([1.0, 1.0])
    b = maze.reset(3, seed=42)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_same_seed_same_run_other_seed_other_run():
    a = _rollout(Simulation(MAZE, seed=7), [1, 3, 0], 20)
    b = _rollout(Simulation(MAZE, seed=7), [1, 3, 0], 20)
    c = _rollout(Simulation(MAZE, seed=8), [1, 3, 0], 20)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])  # start noise differs


def test_episode_ends_at_the_registered_step_limit():
    sim = Simulation(MAZE, seed=1)
    sim.reset(1)
    results = [sim.step([0.0, 0.0]) for _ in range(sim.max_episode_steps)]
    assert not any(r.done for r in results[:-1])
    last = results[-1]
    assert last.truncated and not last.terminated and not last.success and last.step == 1000
    with pytest.raises(RuntimeError, match="reset"):
        sim.step([0.0, 0.0])


def test_max_steps_cuts_episodes_short():
    sim = Simulation(MAZE, max_steps=7)
    sim.reset(1)
    results = [sim.step([0.0, 0.0]) for _ in range(7)]
    assert [r.done for r in results] == [False] * 6 + [True]
    assert results[-1].truncated and results[-1].step == 7
    with pytest.raises(ConfigError, match="1..1000"):
        Simulation(MAZE, max_steps=1001)


def test_success_when_the_agent_stands_on_the_goal():
    sim = Simulation(MAZE, seed=2)
    _, goal = sim.reset(4)
    r = sim.step([0.0, 0.0])
    assert not r.success
    sim.env.unwrapped.set_xy(goal[:2])
    r = sim.step([0.0, 0.0])
    assert r.success and r.terminated and r.done and r.step == 2


def test_random_goal_uses_two_distinct_free_cells(maze):
    u = maze.env.unwrapped
    seen = set()
    for _ in range(5):
        obs, goal = maze.reset(0)
        start_ij, goal_ij = u.xy_to_ij(obs[:2]), u.xy_to_ij(goal[:2])
        assert u.maze_map[start_ij] == 0 and u.maze_map[goal_ij] == 0
        assert start_ij != goal_ij and maze.task_id == 0
        seen.add(goal_ij)
    assert len(seen) > 1


def test_task_id_out_of_range(maze):
    with pytest.raises(ConfigError, match="1..5"):
        maze.reset(6)


def test_maze_walls_come_from_the_maze_map(maze):
    u = maze.env.unwrapped
    scene = maze.scene()
    assert scene.kind == "maze"
    assert len(scene.centers) == int((u.maze_map == 1).sum()) == 38
    np.testing.assert_allclose(scene.half_sizes, [[2.0, 2.0, 1.0]] * 38)  # 4 m cells, walls 0.5·4 m high
    i, j = np.argwhere(u.maze_map == 1)[5]
    assert tuple(scene.centers[5, :2]) == tuple(u.ij_to_xy((i, j)))
    # The MuJoCo model's own wall geoms sit where the scene says.
    geom = u.model.geom(f"block_{i}_{j}")
    np.testing.assert_allclose(u.data.geom_xpos[geom.id], scene.centers[5])
    np.testing.assert_allclose(geom.size, scene.half_sizes[5])


def test_pose_is_the_agent_position(maze):
    obs, _ = maze.reset(3)
    position, quat = maze.agent_pose()
    np.testing.assert_allclose(position, [obs[0], obs[1], 0.0], atol=1e-6)
    np.testing.assert_allclose(quat, [0, 0, 0, 1])


def test_unknown_env_is_a_config_error():
    with pytest.raises(ConfigError, match="unsupported env"):
        Simulation("humanoid-walk-v0")
    with pytest.raises(ConfigError, match="unknown environment"):
        Simulation("pointmaze-nowhere-navigate-v0")


def test_cube_single_task_goal_and_workspace():
    sim = Simulation("cube-single-play-v0", seed=0)
    assert sim.max_episode_steps == 200 and sim.action_dim == 5 and sim.obs_dim == 28
    assert sim.dt == pytest.approx(0.05)
    obs, goal = sim.reset(2, seed=11)
    # Its goal observation follows random "stabilising" actions: seeded, it replays exactly.
    obs2, goal2 = sim.reset(2, seed=11)
    np.testing.assert_array_equal(goal, goal2)
    np.testing.assert_array_equal(obs, obs2)
    assert not np.array_equal(sim.reset(2, seed=12)[1], goal)
    target = sim.env.unwrapped.task_infos[1]["goal_xyzs"][0]
    np.testing.assert_allclose(chain_points(sim.env_name, goal)[0], target, atol=0.01)
    r = sim.step([np.nan] * 5)
    assert "NaN" in r.rejected and not r.done
    position, quat = sim.agent_pose()
    assert sim.scene().kind == "workspace"
    lo, hi = sim.scene().centers[0] - sim.scene().half_sizes[0], sim.scene().centers[0] + sim.scene().half_sizes[0]
    assert np.all(position >= lo - 0.05) and np.all(position <= hi + 0.05)  # the gripper is over the table
    assert np.linalg.norm(quat) == pytest.approx(1.0)


def test_workspace_table_is_the_floor_inside_the_walls():
    sim = Simulation("cube-single-play-v0", seed=0)
    table = sim.scene().table
    m, d = sim.env.unwrapped.model, sim.env.unwrapped.data
    x_walls = [d.geom_xpos[m.geom(f"wall_{i}").id][0] for i in (0, 2)]  # the walls at either end in x
    y_walls = [d.geom_xpos[m.geom(f"wall_{i}").id][1] for i in (1, 3)]
    assert table[0, 0] - table[1, 0] < min(x_walls) and table[0, 0] + table[1, 0] > max(x_walls)
    assert table[0, 1] - table[1, 1] < min(y_walls) and table[0, 1] + table[1, 1] > max(y_walls)
    assert table[0, 2] + table[1, 2] == pytest.approx(0.0)  # its top is the floor the cubes rest on
    lo, hi = sim.env.unwrapped._object_sampling_bounds
    assert np.all(table[0, :2] - table[1, :2] < lo) and np.all(table[0, :2] + table[1, :2] > hi)


def test_action_names_per_robot(maze):
    assert maze.action_names() == ["ballx", "bally"]
    assert Simulation("antmaze-medium-navigate-v0").action_names() == [
        "hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]
    assert Simulation("cube-single-play-v0").action_names() == ["dx", "dy", "dz", "dyaw", "gripper"]


def test_camera_renders_the_scene_without_changing_the_run():
    plain = Simulation("cube-single-play-v0", seed=0)
    filmed = Simulation("cube-single-play-v0", seed=0, camera=(40, 30))
    with pytest.raises(RuntimeError, match="without a camera"):
        plain.render()
    frames = []
    for sim in (plain, filmed):
        sim.reset(3, seed=7)
    for t in range(6):
        a = np.sin(np.arange(5) + t)
        r1, r2 = plain.step(a), filmed.step(a)
        frames.append(filmed.render())
        np.testing.assert_array_equal(r1.observation, r2.observation)
    assert frames[0].shape == (30, 40, 3) and frames[0].dtype == np.uint8
    assert frames[0].std() > 5 and not np.array_equal(frames[0], frames[-1])  # a scene, and the arm moved


@pytest.mark.parametrize("camera", [(0, 10), (10, 0), (-1, -1), (4096, 10)])
def test_camera_size_out_of_range(camera):
    with pytest.raises(ConfigError, match="camera"):
        Simulation(MAZE, camera=camera)


# --- episode scheduling -------------------------------------------------------------------------

def test_schedule_all_tasks_runs_task_by_task_with_coghp_evals_seeds():
    s = EpisodeSchedule(ALL_TASKS, episodes=2, num_tasks=5, seed=9)
    assert s.total == 10
    plan = [s.episode(n) for n in range(10)]
    assert [(e.task_id, e.index) for e in plan] == [(t, k) for t in range(1, 6) for k in range(2)]
    assert [e.seed for e in plan] == [episode_seed(9, t, k) for t in range(1, 6) for k in range(2)]
    assert not s.finished(9) and s.finished(10)


def test_schedule_one_task_and_unbounded_runs():
    one = EpisodeSchedule(3, episodes=4, num_tasks=5)
    assert one.total == 4 and [(one.episode(n).task_id, one.episode(n).index) for n in range(3)] == [(3, 0), (3, 1),
                                                                                                       (3, 2)]
    forever = EpisodeSchedule(ALL_TASKS, episodes=0, num_tasks=5)
    assert forever.total == 0 and not forever.finished(10_000)
    assert [(forever.episode(n).task_id, forever.episode(n).index) for n in (0, 4, 5, 7)] == [(1, 0), (5, 0), (1, 1),
                                                                                              (3, 1)]


@pytest.mark.parametrize("task, episodes", [(6, 1), (-2, 1), (1, -1)])
def test_schedule_rejects_out_of_range(task, episodes):
    with pytest.raises(ConfigError, match="out of range"):
        EpisodeSchedule(task, episodes, num_tasks=5)


def test_summary_line_counts_per_task():
    results = [EpisodeResult(0, 1, True, 10), EpisodeResult(1, 1, False, 50), EpisodeResult(2, 2, True, 7)]
    assert summary_line(results) == "summary: 2/3 episodes succeeded (66.7%); task 1: 1/2, task 2: 1/1"
    assert summary_line([]) == "summary: no episode finished"


# --- subgoal chains to the states they came from -------------------------------------------------

def _state(i: int) -> np.ndarray:
    return np.full(2, float(i))


def test_chain_waits_for_a_later_action_then_takes_the_newest_earlier_one():
    m = ChainMatcher()
    assert m.action(100, _state(1), step=1) == []
    assert m.chain(100, np.ones((2, 2))) == []  # an action stamped later may still be on its way
    assert m.action(200, _state(2), step=2) != []  # ... it came: the chain belongs to the action at 100
    m2 = ChainMatcher()
    m2.action(100, _state(1), 1)
    m2.action(150, _state(5), 5)
    chain = np.zeros((2, 2))
    (match,) = m2.chain(170, chain) + m2.action(300, _state(3), 3)
    assert match.step == 5 and np.array_equal(match.state, _state(5)) and match.chain is chain


def test_chain_before_its_action_arrives_is_matched_when_the_action_comes():
    m = ChainMatcher()
    assert m.chain(100, np.ones((1, 2))) == []  # the chain overtook its action on the wire
    assert m.action(100, _state(1), step=1) == []  # equal stamps: still waiting for a later action
    (match,) = m.action(200, _state(2), step=2)
    assert match.step == 1


def test_end_of_episode_settles_waiting_chains_and_drops_stale_ones():
    m = ChainMatcher()
    m.action(100, _state(1), 1)
    m.chain(100, np.ones((1, 2)))
    (last,) = m.end_episode()  # no action will follow: the last chain is recorded now
    assert last.step == 1
    assert m.chain(150, np.ones((1, 2))) == []  # the previous episode's late chain ...
    assert m.action(400, _state(9), 9) == []  # ... is older than this episode's first action: dropped
    assert m.end_episode() == []


def test_the_arms_joints_cubes_and_base_come_from_the_model():
    """What sim_node publishes for the arm, against the env's own accounts (its info dict, MuJoCo's bodies)."""
    import mujoco

    from sim_bridge.odometry import arm_transforms, quat_mul, rotate

    sim = Simulation("cube-double-play-v0", seed=0)
    sim.reset(1, seed=4)
    for _ in range(5):
        sim.step([0.5, -0.5, -0.3, 0.4, 1.0])
    info = sim.env.unwrapped.compute_ob_info()
    names, positions, velocities = sim.joint_state()
    assert names[:6] == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                         "wrist_3_joint"] and len(names) == len(positions) == len(velocities) == 6 + 8  # + Robotiq
    assert all(n.startswith("robotiq/") for n in names[6:])
    np.testing.assert_allclose(positions[:6], info["proprio/joint_pos"], atol=1e-9)
    np.testing.assert_allclose(velocities[:6], info["proprio/joint_vel"], atol=1e-9)
    assert np.abs(velocities).max() > 0.01  # it moved: these are this step's values, not a reset's
    cubes = sim.cube_poses()
    assert len(cubes) == 2
    for i, (p, q) in enumerate(cubes):
        np.testing.assert_allclose(p, info[f"privileged/block_{i}_pos"], atol=1e-9)
        w, x, y, z = info[f"privileged/block_{i}_quat"]
        np.testing.assert_allclose(q, [x, y, z, w], atol=1e-9)  # ROS order: xyzw
    m, d = sim.env.unwrapped.model, sim.env.unwrapped.data
    base = sim.base_pose()
    np.testing.assert_allclose(base[0], d.xpos[m.body("ur5e/base").id])
    # base_link -> gripper composed onto odom -> base_link gives the gripper's world pose back.
    gripper = sim.agent_pose()
    tf = arm_transforms(None, base, gripper, "map", "odom", "base_link", "gripper")
    assert [(t.header.frame_id, t.child_frame_id) for t in tf] == [("map", "odom"), ("odom", "base_link"),
                                                                  ("base_link", "gripper")]
    t = tf[2].transform
    rel_p = np.array([t.translation.x, t.translation.y, t.translation.z])
    rel_q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w])
    np.testing.assert_allclose(base[0] + rotate(base[1], rel_p), gripper[0], atol=1e-9)
    np.testing.assert_allclose(quat_mul(base[1], rel_q), gripper[1], atol=1e-9)
    assert np.linalg.norm(rel_p - gripper[0]) > 0.1  # the base's 90° turn matters: not the world pose again
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, d.xquat[m.body("ur5e/base").id])
    np.testing.assert_allclose(rotate(base[1], [1.0, 0.0, 0.0]), mat.reshape(3, 3)[:, 0], atol=1e-9)
