"""`coghp demo` with the arm (cube-single-noisy-v0): the closed ROS loop, its recording, shipped-policy lookup.

The policy is a real one made by the real datagen → train → export path, from a tiny generated cube
dataset and two updates: untrained, so only the plumbing and the drawing are under test.
"""
from __future__ import annotations

import argparse
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coghp_core.cli import main as cli
from coghp_core.runtime import Policy
from coghp_ros import demo
from coghp_ros.world import cube_positions, gripper_positions
from coghp_core.envs import episode_seed
from sim_bridge.sim import Simulation
from recordings import rrd_by_episode, rrd_print_rows

CUBE = "cube-single-noisy-v0"
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cube_policy(tmp_path_factory) -> Path:
    from coghp_core.data.generate import generate
    from coghp_core.export import export
    from coghp_core.train import TrainSpec, train

    out = tmp_path_factory.mktemp("cube")
    generate(CUBE, out / "data", episodes=2, seed=0, show_progress=False, max_episode_steps=120)
    small = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 16, "num_subgoals": 2}
    run = train(TrainSpec(env_name=CUBE, steps=2, dataset_dir=str(out / "data"), out=str(out / "run"),
                          overrides=small, log_every=10, ckpt_every=10, threads=1), show_progress=False)
    return export(run, out / "policy")


def test_demo_runs_the_arm_and_records_the_robot(ros_env, cube_policy, tmp_path, capsys, monkeypatch):
    from PIL import Image

    seed, steps, every, (w, h) = 4, 6, 3, (64, 48)
    rrd = tmp_path / "arm.rrd"
    args = argparse.Namespace(policy=None, env_name=CUBE, episodes=1, rrd=rrd, seed=seed, max_steps=steps,
                              domain_id=int(ros_env["ROS_DOMAIN_ID"]), camera_every=every, camera_size=(w, h))
    # `--env` alone takes the shipped policy for the arm: here the tiny one, as if it were installed.
    roots = tmp_path / "share"
    shutil.copytree(cube_policy, roots / "cube-single-noisy")
    monkeypatch.setattr(demo.shipped, "policy_roots", lambda: [roots])
    assert demo.run(args) == 0
    out = capsys.readouterr().out
    assert f"demo: {CUBE}, policy {roots / 'cube-single-noisy'}" in out
    for task in range(1, 6):
        assert f"episode {task}/5 task {task}: failure after {steps} steps" in out
    assert "summary: 0/5 episodes succeeded (0.0%)" in out

    rows = rrd_print_rows(rrd)
    total = 5 * steps
    assert rows[("/camera", "EncodedImage")] == 5 * (1 + steps // every)  # each episode's start, then every 3rd
    assert rows[("/world/table", "Boxes3D")] == 1 and rows[("/world/scene", "Boxes3D")] == 1
    assert rows[("/world/goal", "Boxes3D")] == 5  # the goal cube's pose, once per episode
    assert rows[("/world/object", "Boxes3D")] == rows[("/world/agent", "Points3D")] == total
    assert rows[("/action", "Scalars")] == total and rows[("/action", "SeriesLines")] == 1
    chains = rows[("/world/subgoals", "Points3D")]
    assert chains >= 5 * (steps - 1) and rows[("/world/subgoal_grippers", "Points3D")] == chains
    assert rows[("/world/chain", "LineStrips3D")] == chains

    # A person sees a real JPEG of the scene at the configured size.
    blobs = rrd_by_episode(rrd, "/camera", "EncodedImage:blob")
    image = Image.open(io.BytesIO(bytes(blobs[1][0][1][0])))
    assert image.format == "JPEG" and image.size == (w, h)
    assert np.asarray(image).std() > 5  # a rendered scene, not a blank frame

    # Everything drawn is where the replayed simulation and policy put it.
    policy = Policy.load(roots / "cube-single-noisy", num_threads=1)
    actions = rrd_by_episode(rrd, "/action", "Scalars:scalars")
    grippers = rrd_by_episode(rrd, "/world/agent", "Points3D:positions")
    cubes = rrd_by_episode(rrd, "/world/object", "Boxes3D:centers")
    goals = rrd_by_episode(rrd, "/world/goal", "Boxes3D:centers")
    subgoals = dict(rrd_by_episode(rrd, "/world/subgoals", "Points3D:positions"))
    sub_grippers = rrd_by_episode(rrd, "/world/subgoal_grippers", "Points3D:positions")
    strips = rrd_by_episode(rrd, "/world/chain", "LineStrips3D:strips")
    sim = Simulation(CUBE, max_steps=steps)
    checked = 0
    for episode, task in enumerate(range(1, 6), start=1):
        obs, goal = sim.reset(task, seed=episode_seed(seed, task, 0))
        np.testing.assert_allclose(goals[episode][0][1], cube_positions(goal)[0], atol=1e-5)
        first_step = actions[episode][0][0] - 1
        chain_at = {s: (z, g, st) for (s, z), (_, g), (_, st) in zip(subgoals.get(episode, []), sub_grippers[episode],
                                                                      strips[episode], strict=True)}
        for t, (_, action) in enumerate(actions[episode]):
            out_ = policy.act(obs, goal)
            np.testing.assert_array_equal(action, out_.action.astype(np.float64))
            if first_step + t in chain_at:
                z, g, (cube_strip, gripper_strip) = chain_at[first_step + t]
                near_first = out_.subgoals[::-1]
                np.testing.assert_allclose(z, cube_positions(near_first)[:, 0], atol=1e-5)
                np.testing.assert_allclose(g, gripper_positions(near_first), atol=1e-5)
                np.testing.assert_allclose(cube_strip, [cube_positions(obs)[0, 0], *cube_positions(near_first)[:, 0],
                                                        cube_positions(goal)[0, 0]], atol=1e-5)
                np.testing.assert_allclose(gripper_strip, [gripper_positions(obs)[0], *gripper_positions(near_first)],
                                           atol=1e-5)
                checked += 1
            obs = sim.step(action).observation
            np.testing.assert_allclose(grippers[episode][t][1][0], gripper_positions(obs)[0], atol=1e-5)
            np.testing.assert_allclose(grippers[episode][t][1][0], sim.agent_pose()[0], atol=1e-5)
            np.testing.assert_allclose(cubes[episode][t][1][0], cube_positions(obs)[0, 0], atol=1e-5)
    assert checked == chains


def test_demo_without_a_shipped_policy_says_how_to_make_one(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(demo.shipped, "policy_roots", lambda: [tmp_path])
    assert cli(["demo", "--env", CUBE]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"coghp demo: error: no shipped policy for {CUBE}: make one with ")
    assert f"`coghp datagen --env {CUBE} --out data" in err and "--steps 25000" in err and "--threads 0" in err
    assert "then pass --policy policies/cube-single-noisy" in err


def test_shipped_policies_come_from_the_installed_share_directory(tmp_path):
    """A non-editable `pip install .` (into a prefix): the demo finds its policies without the source tree."""
    src = tmp_path / "src"
    skip = {".git", ".venv", "data", "runs", "logs_local", "build", "install", "log", "__pycache__", ".pytest_cache"}
    shutil.copytree(REPO, src, ignore=lambda d, names: [n for n in names if n in skip or n.endswith(".egg-info")])
    prefix = tmp_path / "prefix"
    # --ignore-installed: without it pip would first uninstall the venv's own (editable) coghp_ros.
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--ignore-installed", "--prefix", str(prefix), str(src)], check=True, capture_output=True,
                   timeout=600)
    assert Path(sys.executable).with_name("sim_node").exists()  # the venv's install is untouched
    shutil.rmtree(src)  # nothing may come from the tree it was built from
    site = next(prefix.glob("lib/python3*/site-packages"))
    code = ("from coghp_ros import demo; print(demo.__file__); "
            "print(demo.choose(None, None)[1]); print(demo.choose('antmaze-medium-navigate-v0', None)[1])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, check=True,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(site)}).stdout.split()
    assert Path(out[0]).is_relative_to(site)
    share = prefix / "share" / "coghp_ros" / "policies"
    assert out[1:] == [str(share / "pointmaze-medium-navigate"), str(share / "antmaze-medium-navigate")]
    for name in ("pointmaze-medium-navigate", "pointmaze-medium-navigate-mixture", "antmaze-medium-navigate"):
        assert (share / name / "policy.json").read_bytes() == (REPO / "policies" / name / "policy.json").read_bytes()


def test_policy_by_shipped_name_from_any_folder(monkeypatch, tmp_path, cube_policy):
    roots = tmp_path / "share"
    shutil.copytree(cube_policy, roots / "cube-single-noisy-h2")
    monkeypatch.setattr(demo.shipped, "policy_roots", lambda: [roots])
    monkeypatch.chdir(tmp_path)
    assert demo.choose(None, Path("cube-single-noisy-h2")) == (CUBE, roots / "cube-single-noisy-h2")
    assert demo.choose(None, Path("share/cube-single-noisy-h2"))[1] == roots / "cube-single-noisy-h2"  # a path
    with pytest.raises(Exception, match="not an exported policy"):
        demo.choose(None, Path("no-such-policy"))


def test_source_checkout_reads_the_trees_policies():
    assert demo.shipped_policy(demo.DEFAULT_ENV) == REPO / "policies" / "pointmaze-medium-navigate"


def test_shipped_policies_come_from_a_colcon_installs_share_directory(tmp_path):
    colcon = Path(sys.executable).with_name("colcon")
    subprocess.run([str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(REPO),
                    "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
                   cwd=tmp_path, check=True, capture_output=True, timeout=600,
                   env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    site = next((tmp_path / "install" / "coghp_ros" / "lib").glob("python3*/site-packages"))
    code = "from coghp_ros import demo; print(demo.__file__); print(demo.choose(None, None)[1])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, check=True,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(site)}).stdout.split()
    assert Path(out[0]).is_relative_to(site)
    assert out[1] == str(tmp_path / "install" / "coghp_ros" / "share" / "coghp_ros" / "policies"
                         / "pointmaze-medium-navigate")
