"""The pipeline on antmaze-medium-navigate-v0, as on pointmaze: presets, train, eval, plot, export and
the runtime, the plain simulation against `coghp eval`'s episode loop, and the ROS closed loop.

Everything runs on a tiny dataset walked by the untrained stand-in expert (`random_ant_expert`):
2 train episodes of 200 steps, a few dozen updates of small networks. What is checked is the
plumbing for a 29-value state / 8-value action robot, not the quality of any policy.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from coghp_core import presets
from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.cli import main as cli
from coghp_core.envs import make_env, reset_env
from coghp_core.errors import ConfigError
from coghp_core.evaluate import episode_seed, run_task
from coghp_core.runtime import Policy
from coghp_core.train import TrainSpec, make_config, train
from coghp_ros import demo
from sim_bridge.sim import Simulation
from recordings import rerun_cli, rrd_by_episode

ANT = "antmaze-medium-navigate-v0"
OBS, ACT = 29, 8  # ant qpos (15) + qvel (14); 8 joint torques
EPISODES, EPISODE_STEPS = 2, 200
SMALL = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 32}


@pytest.fixture(scope="session")
def tiny_antmaze(random_ant_expert, tmp_path_factory) -> Path:
    """antmaze-medium-navigate in OGBench's format: 2 train + 1 validation episodes of 200 steps."""
    from coghp_core.data.generate import generate

    out = tmp_path_factory.mktemp("ant-data")
    generate(ANT, out, episodes=EPISODES, seed=0, show_progress=False, max_episode_steps=EPISODE_STEPS,
             expert=random_ant_expert)
    return out


@pytest.fixture(scope="session")
def ant_run(tiny_antmaze, tmp_path_factory) -> Path:
    """30 updates of the paper preset with small networks and H = 2 (so chains have an order to get wrong)."""
    out = tmp_path_factory.mktemp("ant-run") / "run"
    return train(TrainSpec(env_name=ANT, steps=30, dataset_dir=str(tiny_antmaze), out=str(out),
                           overrides=dict(SMALL, num_subgoals=2), log_every=10, ckpt_every=30, threads=1),
                 show_progress=False)


@pytest.fixture(scope="session")
def ant_policy(ant_run, tmp_path_factory) -> Path:
    from coghp_core.export import export

    return export(ant_run, tmp_path_factory.mktemp("ant-policy") / "policy")


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def policy_act_fn(policy: Policy):
    """`coghp eval`'s act-function interface over the exported runtime, one call per episode (as policy_node)."""
    def act(obs: np.ndarray, goals: np.ndarray) -> dict[str, np.ndarray]:
        outs = [policy.act(o, g) for o, g in zip(obs, goals, strict=True)]
        return {"actions": np.stack([o.action for o in outs]), "subgoals": np.stack([o.subgoals for o in outs])}

    return act


def eval_trace(policy: Policy, task: int, seed: int, steps: int) -> dict[str, np.ndarray]:
    """Episode 0 of `task` through `coghp eval`'s own episode loop, cut at `steps`."""
    import ogbench

    env = ogbench.make_env_and_datasets(ANT, env_only=True, max_episode_steps=steps)
    try:
        res = run_task([env], policy_act_fn(policy), task, seed=episode_seed(seed, task, 0), record=True)
    finally:
        env.close()
    return dict(res["trace"], goal=res["goal"])


# --- presets, dataset, training ------------------------------------------------------------------

def test_paper_presets_for_antmaze():
    cfg = make_config(TrainSpec(env_name=ANT))  # coghp, paper preset
    assert (cfg.feature_dim, cfg.num_subgoals, cfg.subgoal_steps, cfg.subgoal_weight) == (32, 1, 25, 0.04)
    assert cfg.goal_encoding == "concat" and cfg.discount == 0.99
    giant = make_config(TrainSpec(env_name="antmaze-giant-navigate-v0"))
    assert (giant.feature_dim, giant.num_subgoals, giant.subgoal_steps, giant.discount) == (128, 2, 50, 0.995)
    # OGBench's published antmaze commands (impls/hyperparameters.sh) for the baselines.
    r = presets.resolve
    assert r("gcbc", ANT, "paper") == {}
    assert r("gcivl", ANT, "paper") == {"alpha": 10.0}
    assert r("gciql", ANT, "paper") == {"alpha": 0.3}
    assert r("qrl", ANT, "paper") == {"alpha": 0.003}
    assert r("crl", ANT, "paper") == {"alpha": 0.1}
    assert r("hiql", ANT, "paper") == {"high_alpha": 3.0, "low_alpha": 3.0, "subgoal_steps": 25}
    assert r("crl", "antmaze-giant-navigate-v0", "paper") == {"alpha": 0.1, "discount": 0.995}
    for agent in presets.BASELINES:  # each resolves to a valid config of its agent
        assert make_config(TrainSpec(env_name=ANT, agent=agent)).to_dict()
    with pytest.raises(ConfigError, match="actor_p_randomgoal"):
        r("hiql", "antmaze-medium-stitch-v0", "paper")


def test_tiny_dataset_is_ant_states(tiny_antmaze):
    data = np.load(tiny_antmaze / f"{ANT}.npz")
    n = EPISODES * EPISODE_STEPS
    assert data["observations"].shape == (n, OBS) and data["actions"].shape == (n, ACT)
    assert data["qpos"].shape == (n, 15) and data["qvel"].shape == (n, 14)
    # The observation is qpos then qvel, taken before each step.
    np.testing.assert_allclose(data["observations"], np.concatenate([data["qpos"], data["qvel"]], axis=1),
                               rtol=1e-6, atol=1e-6)
    assert np.array_equal(np.flatnonzero(data["terminals"]), [EPISODE_STEPS - 1, n - 1])


def test_cli_train_uses_the_antmaze_paper_preset(tiny_antmaze, tmp_path, capsys):
    sets = sum((["--set", f"{k}={json.dumps(v)}"] for k, v in SMALL.items()), [])
    assert cli(["train", "--env", ANT, "--dataset-dir", str(tiny_antmaze), "--print-config", *sets]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert (printed["feature_dim"], printed["num_subgoals"], printed["subgoal_steps"]) == (32, 1, 25)
    run = tmp_path / "run"
    assert cli(["train", "--env", ANT, "--dataset-dir", str(tiny_antmaze), "--steps", "6", "--out", str(run),
                "--threads", "1", "--log-every", "3", "--ckpt-every", "6", *sets]) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["obs_dim"] == OBS and cfg["action_dim"] == ACT
    assert cfg["dataset_size"] == EPISODES * (EPISODE_STEPS - 1)  # OGBench's loader: transitions with a next state
    assert cfg["config"]["subgoal_weight"] == 0.04 and cfg["config"]["hidden_dims"] == [32, 32]
    payload = load_checkpoint(run)
    assert payload["step"] == 6 and payload["env_name"] == ANT
    rows = (run / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["3", "6"]
    assert all(np.isfinite(float(v)) for v in rows[-1].split(",")[1:] if v)


# --- evaluation, plots, export and the runtime ---------------------------------------------------

def test_eval_runs_ogbenchs_five_tasks_at_the_registered_length(ant_run, tmp_path, capsys):
    env = make_env(ANT)
    limit = env.spec.max_episode_steps
    env.close()
    assert limit == 1000  # antmaze-medium-v0's registration
    out = tmp_path / "eval.json"
    assert cli(["eval", str(ant_run), "--episodes", "1", "--threads", "1", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["env_name"] == ANT and sorted(res["tasks"]) == ["1", "2", "3", "4", "5"]
    # 30 updates on random-walk data reach no goal 20 m away: every episode runs to the step limit.
    assert res["overall"] == 0.0 and res["env_steps"] == 5 * limit
    assert "all     0.0 %" in capsys.readouterr().out


def test_plot_draws_ant_rollouts_with_subgoal_chains_in_the_xy_plane(ant_run, ant_policy, tmp_path, one_thread):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coghp_core import plots

    assert cli(["plot", str(ant_run), "--tasks", "2", "--every", "250", "--out", str(tmp_path)]) == 0
    for name in ("curves.png", "rollout_task2.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000

    # The chain drawn at a step: the ant's x, y, then z_1 (nearest) .. z_H, then the goal's x, y.
    trace = eval_trace(Policy.load(ant_policy), task=2, seed=0, steps=30)
    assert trace["subgoals"].shape == (30, 2, OBS)  # far -> near rows of full 29-value states
    chain = plots.chain_xy(trace, 7)
    assert chain.shape == (4, 2)
    np.testing.assert_array_equal(chain[0], trace["observations"][7, :2])
    np.testing.assert_array_equal(chain[1], trace["subgoals"][7, 1, :2])  # z_1: the last (nearest) row
    np.testing.assert_array_equal(chain[2], trace["subgoals"][7, 0, :2])
    np.testing.assert_array_equal(chain[3], trace["goal"][:2])
    # The ant maze drawn is the env's own: one square per wall cell.
    env = make_env(ANT)
    fig, ax = plt.subplots()
    plots.draw_maze(ax, env)
    assert len(ax.patches) == int((np.asarray(env.unwrapped.maze_map) == 1).sum()) == 38
    plt.close(fig)
    env.close()


def test_export_and_runtime_serve_a_29_value_goal(tiny_antmaze, ant_run, ant_policy, one_thread):
    from builtin_interfaces.msg import Time

    from coghp_ros.markers import subgoal_markers

    meta = json.loads((ant_policy / "policy.json").read_text())
    assert meta["env_name"] == ANT and meta["agent"] == "coghp"
    assert (meta["obs_dim"], meta["goal_dim"], meta["action_dim"]) == (OBS, OBS, ACT)
    assert meta["num_subgoals"] == 2 and meta["subgoal_steps"] == 25 and meta["feature_dim"] == 32
    assert meta["xy_indices"] == [0, 1] and meta["action_low"] == [-1.0] * ACT and meta["action_high"] == [1.0] * ACT
    # The goal template is task 1's goal state after a seeded reset: the ant standing at the goal.
    env = make_env(ANT)
    _, info = reset_env(env, 0, dict(task_id=1, render_goal=False))
    goal_xy = np.asarray(env.unwrapped.task_infos[0]["goal_xy"])
    env.close()
    template = np.asarray(meta["goal_template"])
    np.testing.assert_array_equal(template, info["goal"])
    assert np.abs(template[:2] - goal_xy).max() <= 1.0 and 0.3 < template[2] < 1.0  # torso height

    policy = Policy.load(ant_policy)
    goal = policy.goal_from_xy(4.0, 8.0)
    np.testing.assert_array_equal(goal[:2], [4.0, 8.0])
    np.testing.assert_array_equal(goal[2:], template[2:].astype(np.float32))
    agent = build_agent(load_checkpoint(ant_run), with_optimizers=False)
    states = np.load(tiny_antmaze / f"{ANT}.npz")["observations"]
    for obs in states[::97][:5]:  # real ant states from both episodes
        out = policy.act(obs, goal)
        ref = agent.act(torch.from_numpy(obs[None]), torch.from_numpy(goal[None]))
        assert out.action.shape == (ACT,) and out.subgoals.shape == (2, OBS)
        np.testing.assert_allclose(out.action, ref["actions"][0].numpy(), atol=1e-6)
        np.testing.assert_allclose(out.subgoals, ref["subgoals"][0].numpy(), atol=1e-5)
    # RViz markers sit at the subgoals' x, y (indices 0, 1 of the 29-value states), nearest first.
    markers = subgoal_markers(obs, out.subgoals, goal, policy.meta.xy_indices, "map", Time()).markers
    spheres = [(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in markers[:2]]
    np.testing.assert_allclose(spheres, [[*out.subgoals[1, :2], 0.0], [*out.subgoals[0, :2], 0.0]], atol=1e-6)
    line = [(p.x, p.y) for p in markers[2].points]
    np.testing.assert_allclose(line, [obs[:2], out.subgoals[1, :2], out.subgoals[0, :2], goal[:2]], atol=1e-6)


# --- the simulation bridge -----------------------------------------------------------------------

def test_simulation_facts_for_the_ant():
    sim = Simulation(ANT, seed=0)
    assert (sim.max_episode_steps, sim.obs_dim, sim.action_dim, sim.num_tasks) == (1000, OBS, ACT, 5)
    assert sim.dt == pytest.approx(sim.env.unwrapped.dt) and sim.dt > 0
    obs, goal = sim.reset(3, seed=episode_seed(0, 3, 0))
    info = sim.env.unwrapped.task_infos[2]
    assert goal.shape == (OBS,) and np.abs(goal[:2] - np.asarray(info["goal_xy"])).max() <= 1.0
    # /sim/pose: the torso's position and its orientation (MuJoCo wxyz -> ROS xyzw), normalised.
    position, quat = sim.agent_pose()
    np.testing.assert_allclose(position, obs[:3], atol=1e-6)
    wxyz = obs[3:7].astype(np.float64) / np.linalg.norm(obs[3:7])
    np.testing.assert_allclose(quat, [*wxyz[1:], wxyz[0]], atol=1e-6)
    scene = sim.scene()
    assert scene.kind == "maze" and len(scene.centers) == 38
    r = sim.step([0.1, 0.2])
    assert r.rejected == "action has 2 values, expected 8" and np.array_equal(r.action, np.zeros(ACT))
    r = sim.step(np.full(ACT, 3.0))
    assert r.rejected == "" and np.array_equal(r.action, np.ones(ACT, np.float32))


def test_simulation_replays_coghp_evals_episode_loop_bit_for_bit(ant_policy, one_thread):
    """What sim_node does per step (Simulation.reset/step fed by Policy.act) == `coghp eval`'s run_task."""
    seed, steps = 4, 60
    policy = Policy.load(ant_policy)
    for task in (1, 5):
        ref = eval_trace(policy, task, seed, steps)
        sim = Simulation(ANT, max_steps=steps)
        obs, goal = sim.reset(task, seed=episode_seed(seed, task, 0))
        np.testing.assert_array_equal(goal, ref["goal"])
        observations, actions = [obs], []
        while not sim.done:
            out = policy.act(obs, goal)
            actions.append(out.action)
            obs = sim.step(out.action).observation
            observations.append(obs)
        np.testing.assert_array_equal(np.asarray(actions), ref["actions"])
        np.testing.assert_array_equal(np.asarray(observations), ref["observations"])
        assert len(actions) == steps and np.ptp(ref["observations"][:, :2], axis=0).max() > 0.01  # it moved


# --- demo: --env / --policy --------------------------------------------------------------------

def test_demo_env_and_policy_must_name_the_same_maze(tiny_policy_dir, ant_policy, tmp_path, monkeypatch, capsys):
    assert demo.ogbench_env(ANT) == demo.ogbench_env("antmaze-medium-stitch-v0") == "antmaze-medium-v0"
    assert demo.ogbench_env("scene-play-v0") == "scene-v0"
    assert demo.ogbench_env("antmaze-large-v0") == "antmaze-large-v0"
    assert demo.choose(None, ant_policy) == (ANT, ant_policy.resolve())
    assert demo.choose("antmaze-medium-stitch-v0", ant_policy) == ("antmaze-medium-stitch-v0", ant_policy.resolve())
    for env_name, policy, trained_on in ((ANT, tiny_policy_dir, "pointmaze-medium-navigate-v0"),
                                         ("pointmaze-medium-navigate-v0", ant_policy, ANT),
                                         ("antmaze-large-navigate-v0", ant_policy, ANT)):
        assert cli(["demo", "--env", env_name, "--policy", str(policy)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and err.startswith("coghp demo: error: policy ")
        assert f"was trained on {trained_on}, not in {env_name}'s environment ({demo.ogbench_env(env_name)})" in err
    # --env alone takes the shipped policy for that env, and says so when there is none.
    monkeypatch.setattr(demo.shipped, "policy_roots", lambda: [tmp_path])
    assert cli(["demo", "--env", ANT]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert f"no shipped policy for {ANT}: make one with `coghp datagen --env {ANT} " in err
    shipped = tmp_path / "antmaze-medium-navigate"
    shipped.mkdir()
    (shipped / "policy.json").write_text((ant_policy / "policy.json").read_text())
    assert demo.choose(ANT, None) == (ANT, shipped)
    with pytest.raises(ConfigError, match="no shipped policy for pointmaze-medium-navigate-v0"):
        demo.choose(None, None)  # neither: the default env's shipped policy


# --- the ROS closed loop ---------------------------------------------------------------------------

def test_demo_runs_the_ant_and_replays_coghp_eval_step_for_step(ros_env, ant_policy, tmp_path, capsys, one_thread):
    from coghp_ros.rerun_log import chain_points

    seed, steps = 2, 20
    rrd = tmp_path / "ant.rrd"
    args = argparse.Namespace(policy=ant_policy, env_name=ANT, episodes=1, rrd=rrd, seed=seed, max_steps=steps,
                              domain_id=int(ros_env["ROS_DOMAIN_ID"]), camera_every=0, camera_size=(240, 240))
    assert demo.run(args) == 0
    out = capsys.readouterr().out
    assert f"demo: {ANT}, policy {ant_policy.resolve()}" in out
    for task in range(1, 6):
        assert f"episode {task}/5 task {task}: failure after {steps} steps" in out
    assert "summary: 0/5 episodes succeeded (0.0%)" in out

    rerun_cli("rrd", "verify", str(rrd))
    policy = Policy.load(ant_policy, num_threads=1)
    actions = rrd_by_episode(rrd, "/action", "Scalars:scalars")
    agents = rrd_by_episode(rrd, "/world/agent", "Arrows3D:origins")
    headings = rrd_by_episode(rrd, "/world/agent", "Arrows3D:vectors")
    paths = rrd_by_episode(rrd, "/world/path", "LineStrips3D:strips")
    chains = rrd_by_episode(rrd, "/world/subgoals", "Points3D:positions")
    goals = rrd_by_episode(rrd, "/world/goal", "Points3D:positions")
    assert sorted(actions) == [1, 2, 3, 4, 5]
    recorded_chains = 0
    for episode, task in enumerate(range(1, 6), start=1):
        ref = eval_trace(policy, task, seed, steps)
        # 8 joint torques per step, bit for bit what coghp eval's loop applies.
        got = np.array([v for _, v in actions[episode]])
        assert got.shape == (steps, ACT)
        np.testing.assert_array_equal(got, ref["actions"].astype(np.float64))
        # The ant's torso after each step, and its x, y path on the floor.
        torso = np.array([v[0] for _, v in agents[episode]])
        np.testing.assert_allclose(torso, ref["observations"][1:, :3], atol=1e-5)
        # ... drawn as an arrow along its heading, from the torso quaternion (w, x, y, z) after each step.
        w, x, y, z = ref["observations"][1:, 3:7].T.astype(np.float64)
        yaw = np.arctan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)
        arrows = np.array([v[0] for _, v in headings[episode]])
        np.testing.assert_allclose(arrows[:, :2] / np.linalg.norm(arrows[:, :2], axis=1, keepdims=True),
                                   np.stack([np.cos(yaw), np.sin(yaw)], axis=1), atol=1e-5)
        final_path = np.asarray(paths[episode][-1][1][0])
        np.testing.assert_allclose(final_path, chain_points(ANT, ref["observations"][1:]), atol=1e-5)
        np.testing.assert_allclose(goals[episode][0][1][0], [*ref["goal"][:2], 0.0], atol=1e-5)
        # Each chain at the step of the state it came from: x, y of the decoded 29-value subgoals.
        first_step = actions[episode][0][0] - 1
        for step, positions in chains.get(episode, []):
            want = chain_points(ANT, ref["subgoals"][step - first_step])[::-1]  # nearest first
            np.testing.assert_allclose(positions, want, atol=1e-5)
            recorded_chains += 1
    assert recorded_chains == 5 * steps, recorded_chains


def test_policy_node_recording_draws_the_ant_in_the_xy_plane(ant_policy, tiny_antmaze, tmp_path, one_thread):
    """policy_node's Rerun recorder (rerun_mode save) on ant states: position, goal and chain at x, y."""
    from coghp_ros.node_rerun import make_recorder

    policy = Policy.load(ant_policy)
    goal = policy.goal_from_xy(12.0, 4.0)
    states = np.load(tiny_antmaze / f"{ANT}.npz")["observations"][:6]
    rec = make_recorder("save", str(tmp_path / "node.rrd"), ANT)
    outs = []
    for obs in states:
        out = policy.act(obs, goal)
        outs.append(out)
        rec.log(obs, goal, out.action, out.subgoals)
    rec.close()
    rerun_cli("rrd", "verify", str(tmp_path / "node.rrd"))
    agents = rrd_by_episode(tmp_path / "node.rrd", "/world/agent", "Arrows3D:origins")
    chains = rrd_by_episode(tmp_path / "node.rrd", "/world/subgoals", "Points3D:positions")
    goals = rrd_by_episode(tmp_path / "node.rrd", "/world/goal", "Points3D:positions")
    assert list(agents) == [0] and len(agents[0]) == len(states)  # one goal: one segment, one row per action
    np.testing.assert_allclose([v[0] for _, v in agents[0]], [[*s[:2], 0.0] for s in states], atol=1e-6)
    np.testing.assert_allclose(goals[0][0][1], [[12.0, 4.0, 0.0]])
    for (_, got), out in zip(chains[0], outs, strict=True):
        np.testing.assert_allclose(got, [[*out.subgoals[1, :2], 0.0], [*out.subgoals[0, :2], 0.0]], atol=1e-6)


def test_the_branch_diagnostic_reads_an_ant_run_with_the_ant_standing_at_each_point(ant_run, tiny_antmaze):
    """On the ant the diagnostic's points and goals are the task's goal state moved to each x, y (29 values, the
    pose kept), and its pairs are the dataset's own states."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from branch_diagnostic import diagnose, states_at

    env = make_env(ANT)
    template = reset_env(env, 0, dict(task_id=4))[1]["goal"]
    env.close()
    moved = states_at(template, [[1.0, 2.0], [3.0, 4.0]])
    assert moved.shape == (2, OBS) and moved[:, :2].tolist() == [[1.0, 2.0], [3.0, 4.0]]
    np.testing.assert_array_equal(moved[:, 2:], np.tile(template[2:].astype(np.float32), (2, 1)))
    d = diagnose(str(ant_run), str(tiny_antmaze), task=4, point=np.array([16.1, 20.4]), radius=50.0, episodes=0)
    from coghp_core.data.dataset import load

    n = len(load(ANT, tiny_antmaze)[1]["observations"])  # the transitions OGBench's loader makes of the file
    modes = d["H1_modes"]
    assert modes["toward"]["pairs"] + modes["away"]["pairs"] == n  # every state is within 50 of the point
    path = [p for p, _ in d["H1_value_along_path"]]
    assert path[0] == [16.0, 20.0] and path[-1] == [0.0, 20.0]  # task 4: the dead-end start to the west goal
    assert d["H2_cos_task_goal_vs"]["(6, 1)"] == pytest.approx(1.0, abs=1e-5)  # the goal's cell is the task's goal
    assert d["H2_cos_task_goal_vs"]["(6, 5)"] < 0.999  # another cell is another goal
