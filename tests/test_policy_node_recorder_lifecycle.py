"""policy_node's lifecycle with a failed Rerun recorder (issue 35 major 3: `rerun_mode:=connect` with no
viewer made `cleanup` answer success=False and the next `configure` block the executor for 10 s)."""
from __future__ import annotations

import socket
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

ANSWER_S = 3.0  # what a transition may take: the recorder's close is bounded by CLOSE_TIMEOUT (1.5 s)


def test_cleanup_and_a_new_configure_answer_at_once_with_no_viewer(ros_env, tiny_policy_dir):
    from coghp_ros.policy_node import PolicyNode

    with socket.socket() as probe:
        if probe.connect_ex(("127.0.0.1", 9876)) == 0:
            pytest.skip("something listens on 127.0.0.1:9876 (a Rerun viewer?)")
    context = Context()
    rclpy.init(context=context)
    node = PolicyNode(context=context, parameter_overrides=[Parameter("policy_path", value=str(tiny_policy_dir)),
                                                            Parameter("rerun_mode", value="connect")])
    try:
        assert node.start()
        end = time.monotonic() + 60  # the probe runs on the recorder's thread, after importing rerun
        while "rerun error" not in dict((v.key, v.value) for v in node.diagnostic_status().values):
            assert time.monotonic() < end, "the missing viewer never reached the diagnostics"
            time.sleep(0.1)
        for name, trigger in (("deactivate", node.trigger_deactivate), ("cleanup", node.trigger_cleanup),
                              ("configure", node.trigger_configure)):
            start = time.monotonic()
            assert trigger() == TransitionCallbackReturn.SUCCESS, name
            assert time.monotonic() - start < ANSWER_S, name
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
