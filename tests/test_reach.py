"""reach_goal without ROS: OGBench's success rules, the request tracker, and the controller that runs it."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from coghp_core.runtime import Policy
from coghp_ros.controller import Controller
from coghp_ros.messages import InvalidMessage
from coghp_ros.reach import Feedback, Outcome, ReachTracker, Result, SuccessRule, success_rule
from coghp_ros.world import CUBE_CENTER, CUBE_SCALE, PROPRIO_DIM
from sim_bridge.sim import Simulation


@pytest.mark.parametrize("env, step", [("pointmaze-medium-navigate-v0", (1.0, 0.0)),
                                       ("antmaze-medium-navigate-v0", (0.0, 0.5))])
def test_the_maze_rule_is_ogbench_compute_success(env, step):
    """Put the agent just inside and just outside the goal and ask OGBench's env and the rule alike."""
    sim = Simulation(env)
    obs, goal = sim.reset(1, seed=0)
    rule = success_rule(env, (0, 1))
    u = sim._u
    for scale in (0.99, 1.01, 0.5, 3.0):
        xy = np.asarray(u.cur_goal_xy) + scale * np.asarray(step)
        u.set_xy(xy)
        state = obs.copy()
        state[:2] = u.get_xy()
        assert rule.reached(state, goal) == u.compute_success(), (env, scale)
    assert rule.tolerance == max(step)  # 1.0 for the point mass, 0.5 for the ant


def test_the_cube_rule_is_ogbench_compute_successes():
    """Move the cube about its target and compare with the env's own per-cube judgement."""
    sim = Simulation("cube-single-noisy-v0")
    _, goal = sim.reset(2, seed=0)
    u = sim._u
    target = np.array(u._data.mocap_pos[u._cube_target_mocap_ids[0]])
    rule = success_rule("cube-single-noisy-v0", None)
    joint = u._data.joint("object_joint_0")
    for offset in (0.039, 0.041, 0.0, 0.2):
        joint.qpos[:3] = target + [offset, 0.0, 0.0]
        state = np.asarray(u.compute_observation(), np.float32)
        assert rule.reached(state, goal) == u._compute_successes()[0], offset
        # the goal state's cube settled 0.04 mm from OGBench's target marker
        assert rule.distance(state, goal) == pytest.approx(offset, abs=1e-4)


def test_outcomes_are_the_actions_constants():
    from coghp_interfaces.action import ReachGoal

    assert {o.name: int(o) for o in Outcome} == {o.name: getattr(ReachGoal.Result, o.name) for o in Outcome}


def test_envs_without_a_rule_have_no_reach_goal():
    assert success_rule("scene-play-v0", None) is None
    assert success_rule("pointmaze-medium-navigate-v0", None) is None  # no x, y to judge by


MAZE = SuccessRule(1.0, cubes=False, xy=(0, 1))
GOAL_XY = np.array([10.0, 0.0], np.float32)


def test_tracker_feedback_then_reached():
    t = ReachTracker(MAZE)
    assert t.start(b"a", GOAL_XY, now=5.0, timeout=0.0) is None
    fb = t.observe(np.array([0.0, 0.0], np.float32), now=6.0)
    assert fb == Feedback(b"a", 10.0, 1.0, 1.0)
    done = t.observe(np.array([9.0, 0.0], np.float32), now=7.0)
    assert isinstance(done, Result) and (done.goal_id, done.outcome, done.distance) == (b"a", Outcome.REACHED, 1.0)
    assert not t.active and t.observe(np.zeros(2, np.float32), now=8.0) is None


def test_tracker_times_out_preempts_and_ends_once():
    t = ReachTracker(MAZE)
    t.start(b"a", GOAL_XY, now=0.0, timeout=2.0)
    assert isinstance(t.observe(np.zeros(2, np.float32), now=2.0), Feedback)  # at the limit: still running
    late = t.check_time(2.5)
    assert (late.outcome, late.distance) == (Outcome.TIMED_OUT, 10.0) and "2 s" in late.message
    t.start(b"b", GOAL_XY, now=3.0, timeout=0.0)
    preempted = t.start(b"c", GOAL_XY, now=4.0, timeout=0.0)
    assert (preempted.goal_id, preempted.outcome) == (b"b", Outcome.FAILED) and math.isnan(preempted.distance)
    assert t.check_time(1e9) is None  # timeout 0: never
    assert t.end(Outcome.CANCELED, "canceled").goal_id == b"c" and t.end(Outcome.CANCELED, "again") is None


@pytest.fixture(scope="module")
def policy(tiny_policy_dir) -> Policy:
    return Policy.load(tiny_policy_dir, num_threads=1)


def _pose(x: float, y: float, z: float = 0.0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = "map"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    return msg


FAR = [0.0, 0.0]


def test_controller_acts_with_feedback_then_stops_once_when_reached(policy):
    c = Controller(policy, event_mode=True)
    c.start_reach(b"g", _pose(10.0, 0.0), "map", now=0.0, timeout=0.0)
    np.testing.assert_array_equal(c.goal, policy.goal_from_xy(10.0, 0.0))
    out = c.observe(FAR, now=0.1)
    [fb] = c.take_reach_events()
    assert isinstance(fb, Feedback) and fb.distance == pytest.approx(10.0) and fb.elapsed == pytest.approx(0.1)
    np.testing.assert_array_equal(fb.subgoals, out.subgoals)  # the chain of the action it goes with
    assert c.observe([9.5, 0.5], now=0.2) is None  # reached: no action for that state
    [done] = c.take_reach_events()
    assert done.outcome == Outcome.REACHED and done.distance <= 1.0
    np.testing.assert_array_equal(c.take_stop(), np.zeros(2, np.float32))
    assert c.take_stop() is None and c.goal is None and c.observe(FAR, now=0.3) is None  # stays stopped


def test_cancel_stops_once_and_forgets_the_goal(policy):
    c = Controller(policy, event_mode=True)
    c.start_reach(b"g", _pose(10.0, 0.0), "map", now=0.0, timeout=0.0)
    c.observe(FAR, now=0.1)
    assert not c.cancel_reach(b"other") and c.reach_active
    assert c.cancel_reach(b"g")
    assert [e.outcome for e in c.take_reach_events() if isinstance(e, Result)] == [Outcome.CANCELED]
    assert c.take_stop() is not None and c.take_stop() is None and c.goal is None
    assert not c.cancel_reach(b"g")  # already ended


def test_timeout_on_tick_stops(policy):
    c = Controller(policy, event_mode=True)
    c.start_reach(b"g", _pose(10.0, 0.0), "map", now=0.0, timeout=1.0)
    c.observe(FAR, now=0.5)
    c.take_reach_events()
    c.tick(now=1.5)
    [done] = c.take_reach_events()
    assert done.outcome == Outcome.TIMED_OUT and c.take_stop() is not None and c.goal is None


def test_any_other_stop_fails_the_request_and_topic_goals_preempt_it(policy):
    c = Controller(policy, event_mode=True, command_timeout=0.5)
    c.start_reach(b"stale", _pose(10.0, 0.0), "map", now=0.0, timeout=0.0)
    c.observe(FAR, now=0.0)
    c.tick(now=1.0)  # the stale-input stop
    assert [(e.outcome, e.message[:17]) for e in c.take_reach_events() if isinstance(e, Result)] == [
        (Outcome.FAILED, "observation stale")]
    c.start_reach(b"bad", _pose(10.0, 0.0), "map", now=1.0, timeout=0.0)
    with pytest.raises(InvalidMessage):
        c.observe([math.nan, 0.0], now=1.1)  # a rejected observation stops the robot
    assert c.take_reach_events()[-1].outcome == Outcome.FAILED
    c.start_reach(b"topic", _pose(10.0, 0.0), "map", now=2.0, timeout=0.0)
    c.set_goal([3.0, 4.0])
    assert c.take_reach_events()[-1].message == "preempted by a goal on coghp/goal" and not c.reach_active
    np.testing.assert_array_equal(c.goal, [3.0, 4.0])  # the topic's goal is in force


def test_refused_requests_change_nothing(policy):
    c = Controller(policy, event_mode=True)
    c.set_goal([3.0, 4.0])
    with pytest.raises(InvalidMessage, match="frame 'odom'"):
        bad = _pose(1.0, 1.0)
        bad.header.frame_id = "odom"
        c.start_reach(b"g", bad, "map", now=0.0, timeout=0.0)
    c.enabled = False
    with pytest.raises(InvalidMessage, match="disabled"):
        c.start_reach(b"g", _pose(1.0, 1.0), "map", now=0.0, timeout=0.0)
    assert not c.reach_active and c.take_reach_events() == []
    np.testing.assert_array_equal(c.goal, [3.0, 4.0])


def test_cube_goal_distance_is_the_cube_to_the_asked_position():
    rule = success_rule("cube-double-play-v0", None)
    state = np.zeros(PROPRIO_DIM + 18, np.float32)
    goal = state.copy()
    goal[PROPRIO_DIM:PROPRIO_DIM + 3] = (np.array([0.5, 0.0, 0.02]) - CUBE_CENTER) * CUBE_SCALE
    state[PROPRIO_DIM:PROPRIO_DIM + 3] = (np.array([0.5, 0.03, 0.02]) - CUBE_CENTER) * CUBE_SCALE
    goal[PROPRIO_DIM + 9:PROPRIO_DIM + 12] = state[PROPRIO_DIM + 9:PROPRIO_DIM + 12] + 0.5  # cube 1: 5 cm off
    assert rule.distance(state, goal) == pytest.approx(np.linalg.norm([0.05] * 3), abs=1e-6)  # the farthest
    assert not rule.reached(state, goal)
