"""The controller behind policy_node, driven directly (no ROS), with a real exported policy."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from coghp_core.runtime import Policy
from coghp_ros.controller import ConfigurationError, Controller, RejectedAction
from coghp_ros.diagnostics import NO_ACTION_YET, WAITING_FOR_GOAL, WAITING_FOR_OBSERVATION, Level
from coghp_ros.messages import InvalidMessage

# Small networks and H = 2 (two subgoals): the behaviour under test does not depend on their size.


@pytest.fixture(scope="module")
def policy(tiny_policy_dir) -> Policy:
    return Policy.load(tiny_policy_dir, num_threads=1)


@pytest.fixture
def event(policy) -> Controller:
    return Controller(policy, event_mode=True)


def _obs(i: int = 0) -> list[float]:
    return [1.0 + 0.5 * i, 2.0 - 0.25 * i]


GOAL = [20.0, 20.0]


def _values(report) -> dict[str, str]:
    return dict(report.values)


def test_no_goal_no_action_and_waiting_for_goal(event):
    assert event.observe(_obs(), now=0.0) is None
    report = event.report(now=0.1)
    assert (report.level, report.message) == (Level.WARN, WAITING_FOR_GOAL)
    assert _values(report)["actions published"] == "0"


def test_action_equals_runtime_bit_for_bit(event, tiny_policy_dir):
    reference = Policy.load(tiny_policy_dir, num_threads=1)
    event.set_goal(GOAL)
    for i in range(5):
        out = event.observe(_obs(i), now=float(i))
        want = reference.act(np.array(_obs(i), np.float32), np.array(GOAL, np.float32))
        assert out.action.dtype == np.float32 and out.action.shape == (2,)
        np.testing.assert_array_equal(out.action, want.action)
        np.testing.assert_array_equal(out.subgoals, want.subgoals)
        assert out.subgoals.shape == (2, 2)
    report = event.report(now=5.0)
    assert (report.level, report.message) == (Level.OK, "acting")
    values = _values(report)
    assert values["actions published"] == "5"
    assert float(values["inference p50 ms"]) > 0
    assert float(values["inference max ms"]) >= float(values["inference p99 ms"]) >= float(values["inference p50 ms"])


def test_bad_observation_is_an_error_until_a_good_one(event):
    event.set_goal(GOAL)
    with pytest.raises(InvalidMessage, match="observation has length 3, expected 2"):
        event.observe([1.0, 2.0, 3.0], now=0.0)
    report = event.report(now=0.5)
    assert report.level == Level.ERROR
    assert report.message.startswith("observation has length 3, expected 2 (1 message(s) rejected")
    assert _values(report)["messages rejected since last report"] == "1"
    # Nothing new, but the newest observation is still the bad one.
    report = event.report(now=1.5)
    assert report.level == Level.ERROR and "newest input rejected" in report.message
    assert event.observe(_obs(), now=2.0) is not None
    report = event.report(now=2.5)
    assert report.level == Level.OK
    assert _values(report)["messages rejected"] == "1"


def test_bad_goal_keeps_the_previous_goal(event):
    event.set_goal(GOAL)
    with pytest.raises(InvalidMessage, match="goal has nan at index 1: expected 2 finite values"):
        event.set_goal([3.0, float("nan")])
    np.testing.assert_array_equal(event.goal, GOAL)
    assert event.observe(_obs(), now=0.0) is not None


def test_disable_and_enable(event):
    event.set_goal(GOAL)
    event.enabled = False
    assert event.observe(_obs(), now=0.0) is None
    report = event.report(now=0.1)
    assert report.level == Level.WARN and "disabled" in report.message
    event.enabled = True
    assert event.observe(_obs(), now=0.2) is not None


def test_reset_forgets_goal_and_observation(event):
    event.set_goal(GOAL)
    event.observe(_obs(), now=0.0)
    event.reset()
    assert event.goal is None and event.observation is None
    assert event.observe(_obs(), now=1.0) is None
    assert event.report(now=1.1).message == WAITING_FOR_GOAL


def test_goal_pose_uses_the_policy_goal_template(event, policy):
    pose = PoseStamped()
    pose.header.frame_id = "map"
    pose.pose.position.x, pose.pose.position.y = 5.5, 9.25
    event.set_goal_pose(pose, "map")
    np.testing.assert_array_equal(event.goal, policy.goal_from_xy(5.5, 9.25))
    pose.header.frame_id = "odom"
    with pytest.raises(InvalidMessage, match="frame 'odom'"):
        event.set_goal_pose(pose, "map")
    np.testing.assert_array_equal(event.goal, [5.5, 9.25])


def test_timer_mode_acts_on_the_newest_and_stops_when_stale(policy):
    timer = Controller(policy, event_mode=False, observation_timeout=0.5)
    timer.set_goal(GOAL)
    assert timer.act_on_latest(now=0.0) is None
    assert timer.report(now=0.0).message == WAITING_FOR_OBSERVATION
    assert timer.observe(_obs(0), now=0.0) is None  # timer mode only stores it
    assert timer.observe(_obs(1), now=0.1) is None
    out = timer.act_on_latest(now=0.4)
    want = policy.act(np.array(_obs(1), np.float32), np.array(GOAL, np.float32)).action
    np.testing.assert_array_equal(out.action, want)
    assert timer.act_on_latest(now=0.7) is None
    report = timer.report(now=0.7)
    assert report.level == Level.WARN and report.message == "observation stale: 0.60 s old, timeout 0.5 s"
    timer.observation_timeout = 0.0  # never stale
    assert timer.act_on_latest(now=100.0) is not None


def test_sampling_with_temperature_stays_in_bounds(policy):
    c = Controller(policy, event_mode=True, temperature=1.0)
    c.set_goal(GOAL)
    actions = np.array([c.observe(_obs(), now=0.0).action for _ in range(50)])
    assert np.isfinite(actions).all() and (np.abs(actions) <= 1.0).all()
    assert len({tuple(a) for a in actions}) > 1  # it really samples


class _Broken:
    """A real policy whose action is then corrupted: the guard before publishing must catch it."""

    def __init__(self, policy: Policy, bad: list[float]):
        self.policy, self.meta, self.bad = policy, policy.meta, np.array(bad, np.float32)

    def act(self, *args, **kwargs):
        return replace(self.policy.act(*args, **kwargs), action=self.bad)


@pytest.mark.parametrize("bad", [[float("nan"), 0.0], [0.0, float("inf")], [1.5, 0.0], [0.0]])
def test_bad_policy_action_is_never_returned(policy, bad):
    c = Controller(_Broken(policy, bad), event_mode=True)
    c.set_goal(GOAL)
    with pytest.raises(RejectedAction, match="policy produced an invalid action"):
        c.observe(_obs(), now=0.0)
    report = c.report(now=0.1)
    assert report.level == Level.ERROR and "policy produced an invalid action" in report.message
    assert _values(report)["actions published"] == "0"
    # No further input: the refused action still stands, so the next period is ERROR too (not OK).
    report = c.report(now=1.1)
    assert report.level == Level.ERROR and "newest action rejected; none published since" in report.message
    # A good action clears it.
    c.policy = policy
    assert c.observe(_obs(), now=1.2) is not None
    assert c.report(now=1.3).level == Level.OK


def test_a_node_that_never_acted_is_not_ok(policy):
    timer = Controller(policy, event_mode=False)
    timer.set_goal(GOAL)
    timer.observe(_obs(), now=0.0)  # goal and a fresh observation, but no action has gone out yet
    assert (timer.report(now=0.1).level, timer.report(now=0.1).message) == (Level.WARN, NO_ACTION_YET)
    timer.act_on_latest(now=0.2)
    assert timer.report(now=0.3).level == Level.OK


def test_a_failing_policy_costs_one_action_not_the_controller(policy):
    class Raising:
        meta = policy.meta

        def act(self, *args, **kwargs):
            raise ValueError("operands could not be broadcast together")

    c = Controller(Raising(), event_mode=True)
    c.set_goal(GOAL)
    with pytest.raises(RejectedAction, match=r"policy failed \(ValueError: operands could not be broadcast"):
        c.observe(_obs(), now=0.0)
    assert c.report(now=0.1).level == c.report(now=1.1).level == Level.ERROR


@pytest.mark.parametrize("xy", [(0, 2), (-1, 0), (1, 1), (0.0, 1.0), (True, 0), (0,)])
def test_bad_xy_indices_are_refused_at_construction(policy, xy):
    class WithIndices:
        meta = replace(policy.meta, xy_indices=xy)

    with pytest.raises(ConfigurationError, match=r"xy_indices .* are not two distinct integers in 0\.\.1"):
        Controller(WithIndices(), event_mode=True)


def test_decode_false_skips_the_subgoals_but_not_the_action(event, policy):
    event.set_goal(GOAL)
    full = event.observe(_obs(), now=0.0)
    bare = event.observe(_obs(), now=0.1, decode=False)
    assert bare.subgoals is None and full.subgoals.shape == (2, 2)
    np.testing.assert_array_equal(bare.action, full.action)


def test_stop_action_is_zero_moved_into_the_bounds(policy):
    assert Controller(policy, event_mode=True).stop_action().tolist() == [0.0, 0.0]

    class Shifted:
        meta = replace(policy.meta, action_low=[0.5, -1.0], action_high=[1.0, -0.25])

    assert Controller(Shifted(), event_mode=True).stop_action().tolist() == [0.5, -0.25]
