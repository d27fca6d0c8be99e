"""The controller behind policy_node, driven directly (no ROS), with a real exported policy."""
from __future__ import annotations

import re
import time
from dataclasses import replace

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from coghp_core.runtime import Policy
from coghp_ros.controller import ConfigurationError, Controller, RejectedAction
from coghp_ros.diagnostics import NO_ACTION_YET, OVERLOAD_MIN_PERIOD, WAITING_FOR_GOAL, WAITING_FOR_OBSERVATION, Level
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
    assert report.level == Level.ERROR and "newest observation rejected" in report.message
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
    timer = Controller(policy, event_mode=False, command_timeout=0.5)
    timer.set_goal(GOAL)
    assert timer.tick(now=0.0) is None
    assert timer.report(now=0.0).message == WAITING_FOR_OBSERVATION
    assert timer.observe(_obs(0), now=0.0) is None  # timer mode only stores it
    assert timer.observe(_obs(1), now=0.1) is None
    out = timer.tick(now=0.4)
    want = policy.act(np.array(_obs(1), np.float32), np.array(GOAL, np.float32)).action
    np.testing.assert_array_equal(out.action, want)
    assert timer.take_stop() is None  # acting: nothing to stop
    assert timer.tick(now=0.7) is None
    assert timer.take_stop().tolist() == [0.0, 0.0]  # stale: the stop action, once
    assert timer.tick(now=0.8) is None and timer.take_stop() is None
    report = timer.report(now=0.7)
    assert report.level == Level.WARN and report.message == "observation stale: 0.60 s old, timeout 0.5 s"
    assert _values(report)["stopped because"] == "observation stale: 0.60 s old, command_timeout 0.5 s"
    assert _values(report)["stop actions published"] == "1"
    timer.command_timeout = 0.0  # never stale
    assert timer.tick(now=100.0) is not None
    assert _values(timer.report(now=100.0))["stopped because"] == ""  # acting again


def _acting(controller: Controller, now: float = 0.0) -> Controller:
    controller.set_goal(GOAL)
    assert controller.observe(_obs(), now=now) is not None
    assert controller.take_stop() is None
    return controller


def test_event_mode_stops_once_on_stale_input(policy):
    c = _acting(Controller(policy, event_mode=True, command_timeout=0.5))
    assert c.tick(now=0.5) is None and c.take_stop() is None  # not older than the timeout yet
    assert c.report(now=0.5).level == Level.OK
    c.tick(now=0.51)
    assert c.take_stop().tolist() == [0.0, 0.0]
    for now in (0.6, 1.0, 5.0):  # silent afterwards
        c.tick(now=now)
        assert c.take_stop() is None
    report = c.report(now=5.0)
    assert (report.level, report.message) == (Level.WARN, "observation stale: 5.00 s old, timeout 0.5 s")
    assert c.observe(_obs(1), now=5.1) is not None  # input again: acting again, and a later stall stops again
    c.tick(now=5.7)
    assert c.take_stop().tolist() == [0.0, 0.0] and c.stops == 2


def test_repeat_stop_keeps_publishing_it_at_each_tick_until_acting_again(policy):
    c = _acting(Controller(policy, event_mode=True, command_timeout=0.5, repeat_stop=True))
    stops = []
    for now in (1.0, 1.02, 1.04, 1.06):
        c.tick(now=now)
        stops.append(c.take_stop())
    assert [s.tolist() for s in stops] == [[0.0, 0.0]] * 4
    assert c.observe(_obs(), now=1.1) is not None
    c.tick(now=1.12)
    assert c.take_stop() is None


@pytest.mark.parametrize("bad", [[float("nan"), 1.0], [1.0], [1e30, 0.0]])
def test_a_rejected_observation_stops_once_and_says_why(policy, bad):
    c = _acting(Controller(policy, event_mode=True))
    with pytest.raises(InvalidMessage):
        c.observe(bad, now=0.1)
    assert c.take_stop().tolist() == [0.0, 0.0]
    with pytest.raises(InvalidMessage):
        c.observe(bad, now=0.2)
    assert c.take_stop() is None  # one stop per stop, not per rejection
    report = c.report(now=0.3)
    assert report.level == Level.ERROR and report.message.startswith("observation has")
    assert report.message.endswith("(2 message(s) rejected since last report; stopped)")
    assert c.report(now=1.3).message.endswith("(newest observation rejected; stopped until a valid one)")


def test_timer_mode_does_not_act_on_an_older_observation_after_a_rejected_one(policy):
    timer = Controller(policy, event_mode=False, command_timeout=0.0)
    timer.set_goal(GOAL)
    timer.observe(_obs(), now=0.0)
    assert timer.tick(now=0.02) is not None
    with pytest.raises(InvalidMessage):
        timer.observe([float("inf"), 0.0], now=0.03)
    assert timer.tick(now=0.04) is None and timer.take_stop().tolist() == [0.0, 0.0]
    assert timer.tick(now=0.06) is None and timer.take_stop() is None
    timer.observe(_obs(1), now=0.07)
    assert timer.tick(now=0.08) is not None


def test_an_internal_error_on_the_control_path_stops_and_stays_error(policy):
    c = _acting(Controller(policy, event_mode=True))
    c.record_failure("internal error in _on_goal: KeyError: 'x'; message dropped", stop=False)
    assert c.take_stop() is None  # off the control path (markers, diagnostics): no stop
    c.record_failure("internal error in _on_observation: KeyError: 'x'; message dropped")
    assert c.take_stop().tolist() == [0.0, 0.0]
    c.report(now=0.5)
    report = c.report(now=1.5)  # a period without the failure: still ERROR while stopped by it
    assert (report.level, report.message) == (
        Level.ERROR, "stopped: internal error in _on_observation: KeyError: 'x'; message dropped")


def test_halt_stops_once_and_stop_action_false_publishes_none(policy):
    c = _acting(Controller(policy, event_mode=True))
    c.halt("disabled")
    c.halt("reset")
    assert c.take_stop().tolist() == [0.0, 0.0] and c.take_stop() is None
    assert c.stop_reason == "disabled"  # the reason the stop went out for
    quiet = _acting(Controller(policy, event_mode=True, send_stop=False))
    quiet.halt("disabled")
    assert quiet.take_stop() is None and quiet.stop_reason == "disabled"


def test_a_rejected_goal_reports_acting_on_the_previous_goal(event):
    event.set_goal(GOAL)
    with pytest.raises(InvalidMessage):
        event.set_goal([1.0, float("nan")])
    assert event.observe(_obs(), now=0.0) is not None  # the previous goal acts
    report = event.report(now=0.1)
    assert report.level == Level.ERROR
    assert report.message == ("goal has nan at index 1: expected 2 finite values "
                              "(1 message(s) rejected since last report; acting on the previous goal)")
    report = event.report(now=1.1)
    assert (report.level, report.message) == (Level.WARN, "goal has nan at index 1: expected 2 finite values "
                                              "(newest goal rejected; acting on the previous goal)")
    event.set_goal(GOAL)
    assert event.report(now=2.1).level == Level.OK


def test_a_rejected_first_goal_is_an_error_until_a_valid_one(event):
    with pytest.raises(InvalidMessage):
        event.set_goal([1.0])
    event.report(now=0.1)
    report = event.report(now=1.1)
    assert (report.level, report.message) == (
        Level.ERROR, "goal has length 1, expected 2 (newest goal rejected; waiting for a valid one)")


def test_answering_observations_back_to_back_is_an_overload_warning(policy):
    class Slow:
        meta = policy.meta

        def act(self, *args, **kwargs):
            time.sleep(0.005)
            return policy.act(*args, **kwargs)

    c = Controller(Slow(), event_mode=True)
    c.set_goal(GOAL)
    c.report(now=0.0)  # opens the period
    for i in range(120):  # back to back for over half a second, as a flooded node answers its queue
        c.observe(_obs(), now=0.001 * i)
    report = c.report(now=0.12)
    assert report.level == Level.WARN and report.message.startswith("overloaded: answering observations")
    assert int(_values(report)["busy answering observations"].rstrip("%")) >= 90
    time.sleep(OVERLOAD_MIN_PERIOD)  # a period with nothing to do
    assert c.report(now=0.7).level == Level.OK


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
    assert report.level == Level.ERROR and "newest action rejected; stopped, none published since" in report.message
    # A good action clears it.
    c.policy = policy
    assert c.observe(_obs(), now=1.2) is not None
    assert c.report(now=1.3).level == Level.OK


def test_a_node_that_never_acted_is_not_ok(policy):
    timer = Controller(policy, event_mode=False)
    timer.set_goal(GOAL)
    timer.observe(_obs(), now=0.0)  # goal and a fresh observation, but no action has gone out yet
    assert (timer.report(now=0.1).level, timer.report(now=0.1).message) == (Level.WARN, NO_ACTION_YET)
    timer.tick(now=0.2)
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


def _stamped(x: float, sec: int) -> PoseStamped:
    pose = PoseStamped()
    pose.header.frame_id, pose.header.stamp.sec = "map", sec
    pose.pose.position.x, pose.pose.position.y = x, 1.0
    return pose


def test_an_older_stamped_goal_pose_does_not_replace_a_newer_one(event):
    event.set_goal_pose(_stamped(5.0, sec=20), "map")
    with pytest.raises(InvalidMessage, match=r"goal_pose stamped 10\.000 s is older than the goal in force "
                                             r"\(stamped 20\.000 s\)"):
        event.set_goal_pose(_stamped(7.0, sec=10), "map")
    np.testing.assert_array_equal(event.goal, [5.0, 1.0])
    event.set_goal_pose(_stamped(8.0, sec=20), "map")  # the same stamp (a latched copy, or the same time): taken
    event.set_goal_pose(_stamped(9.0, sec=0), "map")  # unstamped: the newest
    np.testing.assert_array_equal(event.goal, [9.0, 1.0])
    with pytest.raises(InvalidMessage, match="older"):  # the stamp in force stays 20 s
        event.set_goal_pose(_stamped(7.0, sec=19), "map")
    event.set_goal(GOAL)  # a full goal carries no stamp: any pose after it counts
    event.set_goal_pose(_stamped(6.0, sec=1), "map")
    np.testing.assert_array_equal(event.goal, [6.0, 1.0])


def test_non_finite_or_huge_subgoals_are_refused_but_the_action_goes_out(policy):
    class BadDecoder:
        meta = policy.meta

        def __init__(self, value: float):
            self.value = value

        def act(self, *args, **kwargs):
            out = policy.act(*args, **kwargs)
            return replace(out, subgoals=np.full_like(out.subgoals, self.value))

    for value, shown in ((float("nan"), "nan"), (1e30, "1e+30")):
        c = Controller(BadDecoder(value), event_mode=True)
        c.set_goal(GOAL)
        out = c.observe(_obs(), now=0.0)
        want = policy.act(np.array(_obs(), np.float32), np.array(GOAL, np.float32)).action
        np.testing.assert_array_equal(out.action, want)
        assert out.subgoals is None  # nothing downstream (topic, markers, recording) gets them
        report = c.report(now=0.1)
        assert report.level == Level.WARN and report.message == (
            f"policy decoded a subgoal value {shown} (expected finite values within |x| <= 1e+06); "
            "subgoals and markers not published (acting)")
        assert _values(report)["subgoal chains refused"] == "1"
        c.policy = policy
        assert c.observe(_obs(), now=0.2).subgoals is not None and c.report(now=0.3).level == Level.OK


@pytest.mark.parametrize("low, high, named", [
    ([-0.5], None, "action_low has 1 values, expected 2 (one per action channel) or none"),
    ([float("nan"), -1.0], None, "action_low [nan, -1.0] is wider than the policy's action bounds"),
    ([0.5, -1.0], [0.25, 1.0], "action_low [0.5, -1.0] is above action_high [0.25, 1.0] in some channel"),
])
def test_action_limits_that_are_not_a_tightening_are_refused(policy, low, high, named):
    with pytest.raises(ConfigurationError, match=re.escape(named)):
        Controller(policy, event_mode=True, action_low=low, action_high=high)


def test_the_stop_action_lies_within_the_tightened_limits(policy):
    c = _acting(Controller(policy, event_mode=True, action_low=[0.25, -1.0], action_high=[0.5, 0.0]))
    c.halt("test")
    np.testing.assert_array_equal(c.take_stop(), [0.25, 0.0])
