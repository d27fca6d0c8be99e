"""`coghp demo` ends an episode that makes no progress with policy_node's reason instead of waiting forever."""
from __future__ import annotations

import argparse
import signal
from pathlib import Path

import pytest

from coghp_core.errors import CoGHPError
from coghp_core.policy_format import read_policy, write_policy
from coghp_ros import demo

WAITING = ("[WARN] [1.5] [sim_node]: lockstep: no action for step {} within 0.5 s; sending the goal and the "
           "observation again\n")


def test_stall_watch_needs_the_same_step_waiting_for_the_whole_stall_time(tmp_path):
    log = tmp_path / "sim.log"
    log.write_text("[INFO] [1.0] [sim_node]: started\n" + WAITING.format(3))
    watch = demo.StallWatch(log, stall_s=10.0)
    assert watch.stalled_step(0, now=100.0) is None  # first seen now
    with log.open("a") as f:
        f.write(WAITING.format(3))
    assert watch.stalled_step(0, now=109.0) is None  # waiting, but not for 10 s yet
    with log.open("a") as f:
        f.write(WAITING.format(3) + WAITING.format(4)[:20])  # and half a line still being written
    assert watch.stalled_step(0, now=110.0) == 3
    # An episode ended in between: its steps count afresh, step 4's half line is read once complete.
    with log.open("a") as f:
        f.write(WAITING.format(4)[20:] + WAITING.format(3))
    assert watch.stalled_step(1, now=111.0) is None
    with log.open("a") as f:
        f.write(WAITING.format(3))
    assert watch.stalled_step(1, now=121.0) == 3


def test_node_reason_is_the_last_warning_without_the_ros_prefix(tmp_path):
    log = tmp_path / "policy.log"
    log.write_text("[INFO] [1.0] [policy_node]: loaded\n[WARN] [2.0] [policy_node]: rejected: first\n"
                   "[WARN] [3.0] [policy_node]: rejected: policy produced an invalid action [nan, nan]\n"
                   "[INFO] [4.0] [policy_node]: still here\n")
    assert demo.node_reason(log) == "rejected: policy produced an invalid action [nan, nan]"
    assert "never received the observation or the goal" in demo.node_reason(tmp_path / "missing.log")


@pytest.fixture
def nan_policy(tiny_policy_dir: Path, tmp_path: Path) -> Path:
    """The tiny policy with its goal encoder scaled to overflow: every action it computes is NaN."""
    meta, state = read_policy(tiny_policy_dir)
    state = {k: v * 1e38 if k == "goal_rep.mlp.net.0.weight" else v for k, v in state.items()}
    return write_policy(tmp_path / "nan-policy", meta, state)


def test_demo_ends_an_episode_whose_every_action_is_refused_with_the_nodes_reason(ros_env, nan_policy, tmp_path,
                                                                                 monkeypatch):
    monkeypatch.setattr(demo, "STALL_S", 4.0)  # sim_node warns every 5 s: the second warning is the stall
    args = argparse.Namespace(policy=nan_policy, env_name=None, episodes=1, rrd=tmp_path / "demo.rrd", seed=0,
                              max_steps=5, camera_every=0, camera_size=(8, 8), domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    def hung(signum, frame):
        raise AssertionError("the demo still waits on a policy whose every action is refused")

    previous = signal.signal(signal.SIGALRM, hung)  # a hang guard: without the stall check it waits forever
    signal.alarm(300)  # generous: node start-up and shutdown on a loaded 2-core machine take minutes
    try:
        with pytest.raises(CoGHPError) as err:
            demo.run(args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    message = str(err.value)
    assert message.startswith("episode 1 made no progress: step 1 got no action for 4 s; policy_node says: ")
    assert "invalid action [nan, nan]" in message
