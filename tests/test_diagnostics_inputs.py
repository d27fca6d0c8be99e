"""policy_node's status names the input that keeps it from acting (issue 35: after another robot's policy
was swapped in, it blamed an observation refused earlier when the goal was what had been refused)."""
from __future__ import annotations

import pytest

from coghp_core.runtime import Policy
from coghp_ros.controller import Controller
from coghp_ros.diagnostics import Level
from coghp_ros.messages import InvalidMessage


def test_a_refused_goal_is_named_not_an_observation_refused_before_it(tiny_policy_dir):
    c = Controller(Policy.load(tiny_policy_dir, num_threads=1), event_mode=True)
    other_robot = [0.5] * 5  # the previous policy's goal and observation: neither fits this policy (2 values)
    with pytest.raises(InvalidMessage):
        c.set_goal(other_robot)  # the latched goal, delivered again after the swap
    with pytest.raises(InvalidMessage):
        c.observe(other_robot, now=0.0)  # the old robot's last observation
    assert c.observe([1.0, 2.0], now=0.1) is None  # this robot's observations are fine: the goal is missing
    c.report(now=0.2)  # closes the period that rejected both
    report = c.report(now=1.2)
    assert (report.level, report.message) == (
        Level.ERROR, "goal has length 5, expected 2 (newest goal rejected; waiting for a valid one)")
