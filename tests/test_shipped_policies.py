"""Shipped policies load by name from any folder; a path that is not there says so."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import coghp_core
from coghp_core.errors import CheckpointError
from coghp_core.evaluate import load_evaluable
from coghp_core.runtime import Policy
from coghp_core.shipped import resolve_policy

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.parent.name for p in (REPO / "policies").glob("*/policy.json"))


def test_shipped_policies_lists_every_policy_of_the_tree():
    found = coghp_core.shipped_policies()
    assert sorted(found) == SHIPPED and "pointmaze-medium-navigate" in found
    assert all((path / "policy.json").is_file() and path.name == name for name, path in found.items())


def test_policy_loads_by_name_from_another_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no policies/ here
    policy = Policy.load("pointmaze-medium-navigate")
    same = Policy.load("pointmaze-medium-navigate-v0")  # the env's dataset name works too
    assert policy.meta.env_name == same.meta.env_name == "pointmaze-medium-navigate-v0"
    goal = policy.goal_from_xy(20.0, 20.0)
    out = policy.act(np.zeros(2, np.float32), goal)
    assert out.action.shape == (2,) and out.subgoals.shape == (1, 2)
    assert np.array_equal(out.action, same.act(np.zeros(2, np.float32), goal).action)


def test_eval_takes_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    source = load_evaluable("cube-single-noisy")
    recorded = json.loads((REPO / "policies" / "cube-single-noisy" / "policy.json").read_text())["training_step"]
    assert source.env_name == "cube-single-noisy-v0" and source.step == recorded


def test_a_missing_path_does_not_exist_and_names_what_would_load(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CheckpointError, match=r"^nope does not exist: .*shipped policies load by name: "
                                              r"antmaze-medium-navigate, cube-single-noisy"):
        Policy.load("nope")
    # The README's old form, from a folder without policies/: the name alone is the fix.
    with pytest.raises(CheckpointError, match=r"does not exist.*by its name alone: 'pointmaze-medium-navigate'"):
        Policy.load("policies/pointmaze-medium-navigate")


def test_an_existing_folder_that_is_no_policy_says_so(tmp_path):
    with pytest.raises(CheckpointError, match="is not an exported policy"):
        Policy.load(tmp_path)
    assert resolve_policy(tmp_path) == tmp_path  # a path that exists is taken as given, never a shipped one


H3 = "pointmaze-medium-navigate-h3"


def test_shipped_policies_say_their_h_in_the_readme():
    """The README's table of shipped policies gives each one's H as its policy.json has it."""
    readme = (REPO / "README.md").read_text()
    for name in SHIPPED:
        h = json.loads((REPO / "policies" / name / "policy.json").read_text())["num_subgoals"]
        assert re.search(rf"^\| `{re.escape(name)}` \|.*\| {h} \|$", readme, re.M), name
    assert json.loads((REPO / "policies" / H3 / "policy.json").read_text())["num_subgoals"] == 3


def test_the_h3_policy_demo_records_a_chain_of_three_distinct_subgoals(ros_env, tmp_path):
    from argparse import Namespace

    from coghp_ros import demo
    from recordings import rrd_by_episode

    rrd = tmp_path / "h3.rrd"
    args = Namespace(policy=Path(H3), env_name=None, episodes=1, rrd=rrd, seed=0, max_steps=6,
                     domain_id=int(ros_env["ROS_DOMAIN_ID"]), camera_every=0, camera_size=(64, 48))
    assert demo.run(args) == 0
    chains = [points for rows in rrd_by_episode(rrd, "/world/subgoals", "Points3D:positions").values()
              for _, points in rows]
    assert len(chains) >= 5 * 5  # a chain per step after the first, in each of the 5 episodes
    for points in chains:
        z = np.asarray(points)
        assert z.shape == (3, 3)  # z_1..z_3, each (x, y, 0)
        assert min(np.linalg.norm(z[i] - z[j]) for i in range(3) for j in range(i + 1, 3)) > 0.1
