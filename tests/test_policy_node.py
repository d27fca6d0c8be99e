"""policy_node end to end: the installed executable as its own process, real DDS on loopback.

Each test starts `policy_node` with the `ros_env` environment (loopback discovery, a private
domain id) and talks to it from an in-process rclpy client. Nothing here depends on timing: waits
have generous upper bounds, and "no action" is shown by ordering (reliable topics keep order, so
an action for an earlier observation would arrive before the one for a later observation).
"""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from coghp_core.runtime import Policy
from coghp_ros.markers import CHAIN_NS, SUBGOAL_NS, subgoal_color
from coghp_ros.messages import subgoals_from_msg
from coghp_ros.node_rerun import CLOSE_TIMEOUT
from processes import stopped_at_exit
from coghp_ros.interfaces import GOAL_QOS, OBSERVATION_QOS, POSE_QOS, STREAM_QOS

NODE = Path(sys.executable).with_name("policy_node")
ENV = "pointmaze-medium-navigate-v0"
STATUS_NAME = "/policy_node: policy"
WAIT = 30.0  # upper bound for anything to happen; reached only when something is broken
GOAL = np.array([20.0, 20.0], np.float32)
STOP = np.zeros(2, np.float32)  # the safe stop: pointmaze's zero action lies within its bounds


@pytest.fixture(scope="module")
def reference(tiny_policy_dir) -> Policy:
    return Policy.load(tiny_policy_dir, num_threads=1)


@contextmanager
def policy_node(env: dict[str, str], *params: str, ros_args: tuple[str, ...] = ()) -> Iterator[subprocess.Popen]:
    """The node as its own process. The stale-input stop is off unless a test sets `command_timeout`:
    on this loaded machine a pause between a test's messages could otherwise stop the node mid-test."""
    if not any(p.startswith("command_timeout:=") for p in params):
        params = (*params, "command_timeout:=0.0")
    args = [a for p in params for a in ("-p", p)]
    proc = subprocess.Popen([str(NODE), "--ros-args", *ros_args, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    with stopped_at_exit(proc, grace=10) as running:
        yield running


class Client:
    """Publishes the node's inputs, records its outputs, calls its services."""

    def __init__(self, ns: str = "") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("policy_node_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        n = self.node
        self.status_name = f"{ns}{STATUS_NAME}"
        self.obs_pub = n.create_publisher(Float32MultiArray, f"{ns}/coghp/observation", OBSERVATION_QOS)
        self.goal_pub = n.create_publisher(Float32MultiArray, f"{ns}/coghp/goal", GOAL_QOS)
        self.pose_pub = n.create_publisher(PoseStamped, f"{ns}/coghp/goal_pose", POSE_QOS)
        self.actions: list[np.ndarray] = []
        self.subgoals: list[Float32MultiArray] = []
        self.markers: list[MarkerArray] = []
        self.status: list[DiagnosticStatus] = []
        self.subs = [
            n.create_subscription(Float32MultiArray, f"{ns}/coghp/action",
                                  lambda m: self.actions.append(np.asarray(m.data, np.float32)), STREAM_QOS),
            n.create_subscription(Float32MultiArray, f"{ns}/coghp/subgoals", self.subgoals.append, STREAM_QOS),
            n.create_subscription(MarkerArray, f"{ns}/coghp/subgoal_markers", self.markers.append, 10),
            n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10),
        ]
        self.reset_cli = n.create_client(Trigger, f"{ns}/policy_node/reset")
        self.enable_cli = n.create_client(SetBool, f"{ns}/policy_node/set_enabled")
        self.lifecycle_cli = n.create_client(ChangeState, f"{ns}/policy_node/change_state")
        self.params_cli = n.create_client(SetParameters, f"{ns}/policy_node/set_parameters")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.status += [s for s in msg.status if s.name == self.status_name]  # other nodes share the topic

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def spin_until(self, cond: Callable[[], bool], what: str, timeout: float = WAIT) -> None:
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, f"gave up waiting for {what}"
            self.executor.spin_once(timeout_sec=0.05)

    def connected(self) -> None:
        """Both directions of every topic matched and the services up."""
        self.spin_until(lambda: all(p.get_subscription_count() for p in (self.obs_pub, self.goal_pub, self.pose_pub))
                        and all(s.get_publisher_count() for s in self.subs), "discovery")
        for cli in (self.reset_cli, self.enable_cli):
            assert cli.wait_for_service(timeout_sec=WAIT)

    def prime(self, goal: np.ndarray, sentinel: np.ndarray, reference: Policy) -> None:
        """Until the node acts and this client receives every output, then forget what came so far.

        The node publishes subgoals and markers only to subscribers it has matched, and discovery
        can finish on one side before the other, so publish until everything arrives. Then one
        sentinel observation: once its outputs are in, nothing from the priming loop is in flight.
        """
        self.connected()

        def got_all() -> bool:
            self.goal_pub.publish(vec_msg(goal))
            self.obs_pub.publish(vec_msg(sentinel + 1.0))
            self.executor.spin_once(timeout_sec=0.05)
            return bool(self.actions and self.subgoals and self.markers)

        self.spin_until(got_all, "the first action, subgoals and markers")
        want = reference.act(sentinel, goal)

        last_sent = [0.0]

        def sentinel_seen() -> bool:  # sent once; again only if nothing came of it for 5 s
            if time.monotonic() - last_sent[0] > 5.0:
                self.obs_pub.publish(vec_msg(sentinel))
                last_sent[0] = time.monotonic()
            self.executor.spin_once(timeout_sec=0.05)
            return (np.array_equal(self.actions[-1], want.action)
                    and np.array_equal(subgoals_from_msg(self.subgoals[-1]), want.subgoals)
                    and _xy(self.markers[-1].markers[-1].points[0]) == tuple(sentinel.astype(float)))

        self.spin_until(sentinel_seen, "the sentinel's action, subgoals and markers")
        self.actions.clear(), self.subgoals.clear(), self.markers.clear()

    def processed(self, count: int) -> DiagnosticStatus:
        """Wait for a status saying the node has taken `count` valid observations so far."""
        return self.wait_status(lambda s: _values(s)["observations received"] == str(count),
                                f"{count} observations received")

    def ping_obs(self, obs: np.ndarray) -> np.ndarray:
        """Publish one observation and return the action for it (the next one to arrive)."""
        before = len(self.actions)
        self.obs_pub.publish(vec_msg(obs))
        self.spin_until(lambda: len(self.actions) > before, "an action")
        return self.actions[-1]

    def call(self, cli, request):
        future = cli.call_async(request)
        self.spin_until(future.done, f"a response from {cli.srv_name}")
        return future.result()

    def wait_status(self, cond: Callable[[DiagnosticStatus], bool], what: str) -> DiagnosticStatus:
        start = len(self.status)
        self.spin_until(lambda: any(cond(s) for s in self.status[start:]), what)
        return next(s for s in self.status[start:] if cond(s))


@pytest.fixture
def client(ros_env) -> Iterator[Client]:
    c = Client()
    try:
        yield c
    finally:
        c.close()


def vec_msg(values) -> Float32MultiArray:
    return Float32MultiArray(data=[float(v) for v in values])


def pose_msg(x: float, y: float, frame: str = "map") -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y = x, y
    msg.pose.orientation.w = 1.0
    return msg


def observations(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 24.0, (n, 2)).astype(np.float32)


def _xy(p) -> tuple[float, float]:
    return (p.x, p.y)


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_actions_subgoals_and_markers_match_the_runtime(ros_env, client, tiny_policy_dir, reference):
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "frame_id:=world"):
        client.prime(GOAL, observations(1, seed=99)[0], reference)
        for obs in observations(20):
            before_sub, before_mark = len(client.subgoals), len(client.markers)
            action = client.ping_obs(obs)
            client.spin_until(lambda: len(client.subgoals) > before_sub and len(client.markers) > before_mark,
                              "subgoals and markers")
            want = reference.act(obs, GOAL)
            np.testing.assert_array_equal(action, want.action)  # no numerical drift through the node

            sub_msg = client.subgoals[-1]
            assert [d.size for d in sub_msg.layout.dim] == [2, 2]
            assert "far to near" in sub_msg.layout.dim[0].label and sub_msg.layout.dim[1].label == "state"
            subgoals = subgoals_from_msg(sub_msg)
            np.testing.assert_array_equal(subgoals, want.subgoals)

            markers = client.markers[-1].markers
            spheres = sorted((m for m in markers if m.ns == SUBGOAL_NS), key=lambda m: m.id)
            (line,) = [m for m in markers if m.ns == CHAIN_NS]
            near, far = subgoals[1], subgoals[0]
            assert [_xy(m.pose.position) for m in spheres] == [tuple(near.astype(float)), tuple(far.astype(float))]
            rgb = [np.float32([c.r, c.g, c.b]).tolist() for c in (m.color for m in spheres)]  # float32 on the wire
            assert rgb == [np.float32([c.r, c.g, c.b]).tolist() for c in (subgoal_color(0, 2), subgoal_color(1, 2))]
            assert line.type == Marker.LINE_STRIP
            assert [_xy(p) for p in line.points] == [tuple(v.astype(float)) for v in (obs, near, far, GOAL)]
            assert all(m.header.frame_id == "world" for m in markers)
        status = client.wait_status(lambda s: s.level == DiagnosticStatus.OK, "an OK status")
        values = _values(status)
        assert status.message == "acting"
        assert values["expected observation length"] == "2" and values["env"] == ENV
        assert float(values["inference p99 ms"]) >= float(values["inference p50 ms"]) > 0


def test_backend_onnx_acts_as_the_torch_runtime_on_the_wire(ros_env, client, tiny_policy_dir, reference, tmp_path):
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install -r requirements-onnx.txt)")
    import shutil

    from coghp_core.onnx_backend import OnnxPolicy, export_onnx

    policy = Path(shutil.copytree(tiny_policy_dir, tmp_path / "policy"))
    export_onnx(policy)
    with policy_node(ros_env, f"policy_path:={policy}", "backend:=onnx"):
        client.prime(GOAL, observations(1, seed=98)[0], OnnxPolicy.load(policy))  # the node's own numbers
        for obs in observations(5, seed=4):
            before = len(client.subgoals)
            action = client.ping_obs(obs)
            client.spin_until(lambda: len(client.subgoals) > before, "subgoals")
            want = reference.act(obs, GOAL)
            np.testing.assert_allclose(action, want.action, rtol=0, atol=1e-5)
            np.testing.assert_allclose(subgoals_from_msg(client.subgoals[-1]), want.subgoals, rtol=0, atol=1e-4)


def test_backend_onnx_int8_acts_through_the_int8_graph_on_the_wire(ros_env, client, tiny_policy_dir, tmp_path):
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install -r requirements-onnx.txt)")
    import shutil

    from coghp_core.onnx_backend import INT8_NAME, OnnxPolicy, export_onnx

    policy = Path(shutil.copytree(tiny_policy_dir, tmp_path / "policy"))
    export_onnx(policy)
    int8 = OnnxPolicy.load(policy, model=export_onnx(policy, int8=True))
    fp32 = OnnxPolicy.load(policy)
    with policy_node(ros_env, f"policy_path:={policy}", "backend:=onnx-int8"):
        client.prime(GOAL, observations(1, seed=98)[0], int8)
        moved = []
        for obs in observations(5, seed=4):
            action = client.ping_obs(obs)
            np.testing.assert_allclose(action, int8.act(obs, GOAL).action, rtol=0, atol=1e-6)
            moved.append(np.abs(action - fp32.act(obs, GOAL).action).max())
        assert max(moved) > 1e-4  # the int8 graph's own actions, not policy.onnx's beside it
        refused = set_parameter(client, "temperature", 0.5)  # the graph holds no sampler
        assert not refused.successful and "backend onnx-int8 acts at temperature 0 only" in refused.reason
        assert set_parameter(client, "temperature", 0.0).successful
    assert (policy / INT8_NAME).is_file()


def set_parameter(client: Client, name: str, value: float | str):
    """The node's SetParametersResult for one double or string parameter set at run time."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue

    value_msg = (ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value) if isinstance(value, str)
                 else ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value_msg)])
    assert client.params_cli.wait_for_service(timeout_sec=WAIT)
    return client.call(client.params_cli, request).results[0]


def test_unknown_backend_or_a_temperature_it_cannot_sample_exits_with_one_clear_line(ros_env, tiny_policy_dir):
    code, lines = _start_failure(ros_env, f"policy_path:={tiny_policy_dir}", "backend:=tensorrt")
    assert code != 0 and len(lines) == 1, lines
    assert "backend 'tensorrt' is not one of: torch, onnx" in lines[0]
    code, lines = _start_failure(ros_env, f"policy_path:={tiny_policy_dir}", "backend:=onnx", "temperature:=0.5")
    assert code != 0 and len(lines) == 1, lines
    assert "backend onnx acts at temperature 0 only: -p temperature:=0.0 or -p backend:=torch" in lines[0]


def test_goal_pose_sets_the_goal_through_the_template(ros_env, client, tiny_policy_dir, reference):
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}"):
        client.connected()
        waiting = client.wait_status(lambda s: s.level == DiagnosticStatus.WARN, "a WARN status")
        assert waiting.message == "waiting for goal"
        obs = observations(1)[0]
        x, y = 4.5, 17.25
        # Like RViz's "2D Goal Pose": a pose in the fixed frame; publish until the node has it.
        client.spin_until(lambda: (client.pose_pub.publish(pose_msg(x, y)), client.obs_pub.publish(vec_msg(obs)),
                                   client.executor.spin_once(timeout_sec=0.05), bool(client.actions))[-1],
                          "an action after goal_pose")
        np.testing.assert_array_equal(client.ping_obs(obs), reference.act(obs, reference.goal_from_xy(x, y)).action)
        # A pose in another frame is refused; the previous goal stays in force.
        client.pose_pub.publish(pose_msg(1.0, 1.0, frame="odom"))
        error = client.wait_status(lambda s: s.level == DiagnosticStatus.ERROR, "an ERROR status")
        assert "goal_pose is in frame 'odom', expected 'map'" in error.message
        np.testing.assert_array_equal(client.ping_obs(obs), reference.act(obs, reference.goal_from_xy(x, y)).action)


def test_set_enabled_and_reset_with_safe_stops(ros_env, client, tiny_policy_dir, reference):
    obs_a, obs_b, obs_c = observations(3, seed=1)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}"):
        client.prime(GOAL, obs_a, reference)
        before = _values(client.wait_status(lambda s: True, "a status"))
        seen, acted = int(before["observations received"]), before["actions published"]
        off = client.call(client.enable_cli, SetBool.Request(data=False))
        assert (off.success, off.message) == (True, "actions disabled")
        client.spin_until(lambda: len(client.actions) == 1, "the stop action on disable")
        np.testing.assert_array_equal(client.actions.pop(), STOP)
        client.obs_pub.publish(vec_msg(obs_a))
        status = client.processed(seen + 1)
        assert "disabled" in status.message and _values(status)["actions published"] == acted
        on = client.call(client.enable_cli, SetBool.Request(data=True))
        assert (on.success, on.message) == (True, "actions enabled")
        np.testing.assert_array_equal(client.ping_obs(obs_b), reference.act(obs_b, GOAL).action)
        assert len(client.actions) == 1  # obs_a, sent while disabled, got none

        markers_before = len(client.markers)
        done = client.call(client.reset_cli, Trigger.Request())
        assert done.success and "cleared" in done.message
        client.spin_until(lambda: len(client.actions) == 2, "the stop action on reset")
        np.testing.assert_array_equal(client.actions[-1], STOP)
        # subgoal markers of obs_b's action may still be in flight: wait for the reset's own message
        client.spin_until(lambda: any([m.action for m in arr.markers] == [Marker.DELETEALL]
                                      for arr in client.markers[markers_before:]), "the DELETEALL marker")
        client.obs_pub.publish(vec_msg(obs_a))
        status = client.processed(seen + 3)
        assert status.message == "waiting for goal"  # the goal is forgotten: no action for obs_a
        goal = np.array([3.0, 21.0], np.float32)
        client.spin_until(lambda: (client.goal_pub.publish(vec_msg(goal)), client.obs_pub.publish(vec_msg(obs_c)),
                                   client.executor.spin_once(timeout_sec=0.05), len(client.actions) > 2)[-1],
                          "an action for the new goal")
        assert all(np.array_equal(a, reference.act(obs_c, goal).action) for a in client.actions[2:])


def test_hostile_input_never_yields_a_bad_action(ros_env, client, tiny_policy_dir, reference):
    rng = np.random.default_rng(7)
    bad_observations = [
        [], [1.0], [1.0, 2.0, 3.0], [0.0] * 100, [float("nan"), 1.0], [1.0, float("inf")],
        [float("-inf"), 0.0], [1e30, 0.0], [0.0, -3e38], [float("nan")] * 2,
    ]
    bad_goals = [[], [1.0, 2.0, 3.0], [float("nan"), 0.0], [0.0, float("inf")], [1e20, 1e20]]
    bad_poses = [pose_msg(float("nan"), 0.0), pose_msg(0.0, float("inf")), pose_msg(1.0, 2.0, frame="odom")]
    good = observations(250, seed=3)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}") as proc:
        client.prime(GOAL, good[0], reference)
        baseline = _values(client.wait_status(lambda st: True, "a status before the attack"))
        first_status = len(client.status)
        sent_bad = 0
        for i, obs in enumerate(good):
            # Three malformed messages before each good observation (a fourth, huge one every 50): at
            # most five in flight, within the node's observation queue (OBSERVATION_DEPTH), so none
            # is lost to the QoS and every one is judged.
            for j in rng.integers(0, len(bad_observations), 3):
                client.obs_pub.publish(vec_msg(bad_observations[j]))
            sent_bad += 3
            if i % 10 == 0:
                client.goal_pub.publish(vec_msg(bad_goals[i // 10 % len(bad_goals)]))
                client.pose_pub.publish(bad_poses[i // 10 % len(bad_poses)])
            if i % 50 == 0:
                client.obs_pub.publish(vec_msg([1.0] * 200_000))  # huge
                sent_bad += 1
            before = len(client.actions)  # nothing arrives without spinning: the burst's stop is still to come
            client.obs_pub.publish(vec_msg(obs))
            client.spin_until(lambda: len(client.actions) >= before + 2, "the burst's stop and the action")
        assert proc.poll() is None, "policy_node died"
        actions = np.array(client.actions)
        assert np.isfinite(actions).all() and (np.abs(actions) <= 1.0).all()
        # Every good observation answered, and each burst of refused ones after an action stopped the
        # robot with exactly one stop action: stop, a_0, stop, a_1, ...
        want = np.array([reference.act(o, GOAL).action for o in good])
        np.testing.assert_array_equal(actions, np.stack([v for a in want for v in (STOP, a)]))

        # The report covering the attack is an ERROR naming a problem and the expected length.
        client.spin_until(lambda: any(st.level == DiagnosticStatus.ERROR for st in client.status[first_status:]),
                          "an ERROR on /diagnostics for the attack")
        errors = [st for st in client.status[first_status:] if st.level == DiagnosticStatus.ERROR]
        assert all("expected" in st.message for st in errors)
        # Recovery: the refused goals leave the status ERROR until the next good goal; after that and
        # one report period with only good input, it is OK again.
        client.goal_pub.publish(vec_msg(GOAL))
        ok = client.wait_status(lambda st: st.level == DiagnosticStatus.OK, "OK after the attack")
        values = _values(ok)
        rejected = int(values["messages rejected"]) - int(baseline["messages rejected"])
        # Refused goals can be superseded (depth 1) unseen; a latched publisher's goals arrive on both goal
        # subscriptions (volatile and transient-local), so each of its 25 can count twice, the 25 poses once.
        assert sent_bad <= rejected <= sent_bad + 3 * 25
        for key in ("observations received", "actions published"):
            assert int(values[key]) - int(baseline[key]) == len(good)


def _act_once(client: Client, obs: np.ndarray, *also: list) -> None:
    """Publish the goal and `obs` until an action comes back, on each list of `also` too (the first ones
    may go out before discovery)."""
    client.connected()
    client.spin_until(lambda: (client.goal_pub.publish(vec_msg(GOAL)), client.obs_pub.publish(vec_msg(obs)),
                               client.executor.spin_once(timeout_sec=0.05),
                               bool(client.actions) and all(also))[-1], "an action")


class StandardActions:
    """The action topics beside coghp/action, recorded: commands (Float64MultiArray) and JointStates."""

    def __init__(self, client: Client, ns: str = "") -> None:
        self.commands: list[np.ndarray] = []
        self.joints: list[JointState] = []
        client.subs += [  # `connected()` waits for these too
            client.node.create_subscription(Float64MultiArray, f"{ns}/coghp/action_command",
                                            lambda m: self.commands.append(np.asarray(m.data)), STREAM_QOS),
            client.node.create_subscription(JointState, f"{ns}/coghp/action_joint_state", self.joints.append,
                                            STREAM_QOS),
        ]

    def joint_values(self) -> list[np.ndarray]:
        """pointmaze's action is a velocity: what each JointState carries in `velocity`."""
        return [np.asarray(j.velocity) for j in self.joints]


def _stops_since_last_action(actions: list[np.ndarray], want: np.ndarray) -> int:
    """Stop actions after the newest policy action; every action before them must be `want`."""
    last = max(i for i, a in enumerate(actions) if np.array_equal(a, want))
    assert all(np.array_equal(a, want) or np.array_equal(a, STOP) for a in actions[:last])
    assert all(np.array_equal(a, STOP) for a in actions[last + 1:]), actions[last + 1:]
    return len(actions) - last - 1


def _two_reports(client: Client) -> None:
    """Two more status reports (over a second): long enough for a wrongly repeated stop at rate_hz to show."""
    client.wait_status(lambda s: True, "a status")
    client.wait_status(lambda s: True, "a second status")


@pytest.mark.parametrize("mode", ["event", "timer"])
def test_stale_input_stops_once_and_warns(ros_env, client, tiny_policy_dir, reference, mode):
    obs = observations(1, seed=40)[0]
    want = reference.act(obs, GOAL).action
    standard = StandardActions(client)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", f"control_mode:={mode}", "command_timeout:=0.3"):
        _act_once(client, obs, standard.commands, standard.joints)
        status = client.wait_status(lambda s: s.message.startswith("observation stale"), "a stale WARN")
        assert status.level == DiagnosticStatus.WARN and status.message.endswith("timeout 0.3 s")
        def stops() -> list[int]:
            return [_stops_since_last_action(t, want) for t in (client.actions, standard.commands,
                                                                 standard.joint_values())]

        client.spin_until(lambda: min(stops()) >= 1, "the stop actions")
        _two_reports(client)
        assert stops() == [1, 1, 1]  # one zero on each action topic
        later = client.wait_status(lambda s: True, "a status")
        assert _values(later)["stopped because"].startswith("observation stale")


def test_stop_repeat_keeps_sending_the_stop_at_the_rate(ros_env, client, tiny_policy_dir, reference):
    obs = observations(1, seed=41)[0]
    want = reference.act(obs, GOAL).action
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "command_timeout:=0.3", "stop_repeat:=true",
                     "rate_hz:=20.0"):
        _act_once(client, obs)
        client.spin_until(lambda: _stops_since_last_action(client.actions, want) >= 5, "five stop actions")
        status = client.wait_status(lambda s: int(_values(s)["stop actions published"]) >= 5, "the stops counted")
        assert status.level == DiagnosticStatus.WARN and status.message.startswith("observation stale")
        before = len(client.actions)
        client.obs_pub.publish(vec_msg(obs))  # input again: it acts again
        client.spin_until(lambda: any(np.array_equal(a, want) for a in client.actions[before:]), "acting again")


def test_a_rejected_observation_stops_once_with_an_error(ros_env, client, tiny_policy_dir, reference):
    obs = observations(1, seed=42)[0]
    want = reference.act(obs, GOAL).action
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}"):
        _act_once(client, obs)
        for bad, named in (([float("nan"), 1.0], "observation has nan at index 0"),
                           ([1.0, 2.0, 3.0], "observation has length 3, expected 2"),
                           ([1e30, 0.0], "observation has 1e+30 at index 0")):
            before = len(client.actions)
            client.obs_pub.publish(vec_msg(bad))
            client.obs_pub.publish(vec_msg(bad))  # a second refusal: no second stop
            error = client.wait_status(lambda s: named in s.message, f"an ERROR naming {named}")
            assert error.level == DiagnosticStatus.ERROR and "stopped" in error.message
            client.obs_pub.publish(vec_msg(obs))  # a good one acts again, after the stop (reliable: in order)
            client.spin_until(lambda: any(np.array_equal(a, STOP) for a in client.actions[before:])
                              and np.array_equal(client.actions[-1], want), "the stop and the next action")
            # Actions for observations still in flight from before may lead; then one stop, then the action.
            tail = [a.tolist() for a in client.actions[before:]]
            assert tail[-2:] == [STOP.tolist(), want.tolist()] and tail[:-2] == [want.tolist()] * (len(tail) - 2)


def test_every_action_topic_carries_the_action_named_and_stamped(ros_env, client, tiny_policy_dir, reference):
    """coghp/action, action_command and action_joint_state carry the same values; the JointState names the
    channels and is stamped with the node's clock: with use_sim_time the one time /clock has given."""
    standard = StandardActions(client)
    clock_pub = client.node.create_publisher(Clock, "/clock", 10)
    now = Time(sec=1234, nanosec=567_000_000)
    obs_list = observations(5, seed=50)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "use_sim_time:=true"):
        client.connected()
        client.spin_until(lambda: (clock_pub.publish(Clock(clock=now)), client.goal_pub.publish(vec_msg(GOAL)),
                                   client.obs_pub.publish(vec_msg(obs_list[0] + 1.0)),
                                   client.executor.spin_once(timeout_sec=0.05),
                                   any(j.header.stamp == now for j in standard.joints))[-1],
                          "an action stamped on the sim clock")
        for obs in obs_list:
            want = reference.act(obs, GOAL).action
            client.obs_pub.publish(vec_msg(obs))
            client.spin_until(lambda: all(t and np.array_equal(t[-1], want) for t in (
                client.actions, standard.commands, standard.joint_values())), "the action on all three topics")
            joint = standard.joints[-1]
            assert (joint.name, joint.header.stamp) == (["vx", "vy"], now)
            assert (list(joint.position), list(joint.effort)) == ([], [])


def test_action_limits_and_scale_shape_the_published_action(ros_env, client, tiny_policy_dir, reference):
    obs = observations(1, seed=51)[0]
    raw = reference.act(obs, GOAL).action
    scaled = raw * np.float32(0.5)
    assert abs(scaled[0]) > 1e-3 and abs(scaled[1]) > 1e-3, "this observation shows neither scale nor clip"
    # Channel 0 is clipped halfway to zero, from whichever side it lies; channel 1 keeps the export's bounds.
    cut = float(scaled[0]) / 2
    low, high = [cut if cut < 0 else -1.0, -1.0], [cut if cut > 0 else 1.0, 1.0]
    want = np.clip(scaled, np.float32(low), np.float32(high))
    assert want[0] == np.float32(cut) and want[1] == scaled[1] != raw[1]
    standard = StandardActions(client)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "action_scale:=0.5", f"action_low:={low}",
                     f"action_high:={high}"):
        _act_once(client, obs, standard.commands)
        for action in client.actions + standard.commands:
            np.testing.assert_array_equal(action, want)


def test_action_limits_wider_than_the_export_refuse_configure(ros_env, tiny_policy_dir):
    code, lines = _start_failure(ros_env, f"policy_path:={tiny_policy_dir}", "action_high:=[1.5, 1.0]")
    assert code == 1 and len(lines) == 1, lines
    assert lines[0].endswith("action_high [1.5, 1.0] is wider than the policy's action bounds [-1.0, -1.0]..[1.0, "
                             "1.0]: limits may only tighten them; give values within the bounds or leave action_high "
                             "empty")


def test_timer_mode_repeats_the_newest_observation(ros_env, client, tiny_policy_dir, reference):
    obs = observations(1, seed=5)[0]
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "control_mode:=timer", "rate_hz:=50.0"):
        client.connected()
        client.goal_pub.publish(vec_msg(GOAL))
        client.spin_until(lambda: (client.goal_pub.publish(vec_msg(GOAL)), client.obs_pub.publish(vec_msg(obs)),
                                   client.executor.spin_once(timeout_sec=0.05), len(client.actions) >= 1)[-1],
                          "timer actions")
        client.spin_until(lambda: len(client.actions) >= 5, "five timer actions for one observation")
        want = reference.act(obs, GOAL).action
        assert all(np.array_equal(a, want) for a in client.actions)


def test_lifecycle_without_autostart(ros_env, client, tiny_policy_dir, reference):
    obs = observations(1, seed=6)[0]
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "autostart:=false"):
        assert client.lifecycle_cli.wait_for_service(timeout_sec=WAIT)
        status = client.wait_status(lambda s: True, "a status while unconfigured")
        assert (status.level, status.message) == (DiagnosticStatus.WARN, "unconfigured: no policy loaded")
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            result = client.call(client.lifecycle_cli, ChangeState.Request(transition=Transition(id=transition)))
            assert result.success
        client.prime(GOAL, obs, reference)
        want = reference.act(obs, GOAL).action
        np.testing.assert_array_equal(client.ping_obs(obs), want)
        # Deactivate sends one stop action and stops acting (and says so).
        result = client.call(client.lifecycle_cli, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_DEACTIVATE)))
        assert result.success
        client.spin_until(lambda: len(client.actions) == 2, "the stop action on deactivate")
        np.testing.assert_array_equal(client.actions[-1], STOP)
        client.wait_status(lambda s: s.message == "inactive (lifecycle): not acting", "WARN inactive")
        # Activate forgets nothing it should keep: the latched goal (transient-local) comes again.
        result = client.call(client.lifecycle_cli, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
        assert result.success
        client.spin_until(lambda: (client.obs_pub.publish(vec_msg(obs)), client.executor.spin_once(timeout_sec=0.05),
                                   len(client.actions) > 2)[-1], "an action after re-activation")
        assert all(np.array_equal(a, want) for a in client.actions[2:])


def _start_failure(env: dict[str, str], *params: str) -> tuple[int, list[str]]:
    args = [a for p in params for a in ("-p", p)]
    done = subprocess.run([str(NODE), "--ros-args", *args], env=env, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
    return done.returncode, lines


def _missing(tmp: Path) -> Path:
    return tmp / "missing"


def _corrupt_json(tmp: Path) -> Path:
    (tmp / "policy.json").write_text("{not json")
    (tmp / "weights.safetensors").write_bytes(b"junk")
    return tmp


@pytest.mark.parametrize("make, expected", [
    (_missing, "does not exist"),
    (_corrupt_json, "is not valid JSON"),
    (lambda tmp: None, "policy_path is required"),
])
def test_bad_policy_path_exits_with_one_clear_line(ros_env, tmp_path, make, expected):
    path = make(tmp_path)
    params = [f"policy_path:={path}"] if path is not None else []
    code, lines = _start_failure(ros_env, *params)
    assert code != 0
    assert len(lines) == 1, lines
    assert expected in lines[0] and "[ERROR]" in lines[0]
    assert "Traceback" not in lines[0]


def test_truncated_weights_exit_with_one_clear_line(ros_env, tmp_path, tiny_policy_dir):
    broken = tmp_path / "policy"
    broken.mkdir()
    (broken / "policy.json").write_text((tiny_policy_dir / "policy.json").read_text())
    (broken / "weights.safetensors").write_bytes((tiny_policy_dir / "weights.safetensors").read_bytes()[:1000])
    code, lines = _start_failure(ros_env, f"policy_path:={broken}")
    assert code != 0 and len(lines) == 1, lines
    assert "weights.safetensors" in lines[0] and ("corrupt or truncated" in lines[0] or "SHA-256" in lines[0])


def _rrd_values(path: Path, entity: str, column: str) -> list:
    """Values of one component column of `entity`, in `step` order (the SDK's own .rrd reader)."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and column in batch.schema.names:
            rows += zip(batch.column("step").to_pylist(), batch.column(column).to_pylist())
    return [v for _, v in sorted(rows, key=lambda sv: sv[0])]


def test_rerun_save_records_position_goal_and_chain(ros_env, client, tiny_policy_dir, reference, tmp_path):
    rrd = tmp_path / "rec" / "policy.rrd"
    obs_list = observations(4, seed=8)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "rerun_mode:=save", f"rerun_path:={rrd}"):
        client.prime(GOAL, obs_list[0], reference)
        for obs in obs_list:
            client.ping_obs(obs)
        assert client.call(client.reset_cli, Trigger.Request()).success
    # The node stopped on SIGINT and closed the recording; the last 4 steps are obs_list, in order.
    agents = _rrd_values(rrd, "/world/agent", "Points3D:positions")
    chains = _rrd_values(rrd, "/world/subgoals", "Points3D:positions")
    assert len(agents) == len(chains) >= len(obs_list)
    for obs, agent, chain in zip(obs_list, agents[-4:], chains[-4:]):
        np.testing.assert_allclose(agent, [[obs[0], obs[1], 0.0]], rtol=1e-6)
        near_to_far = reference.act(obs, GOAL).subgoals[::-1]
        np.testing.assert_allclose(chain, np.c_[near_to_far, np.zeros(2)], rtol=1e-6)
    np.testing.assert_allclose(_rrd_values(rrd, "/world/goal", "Points3D:positions")[-1], [[20.0, 20.0, 0.0]])
    assert "reset: goal cleared" in _rrd_values(rrd, "/events", "TextLog:text")[-1]


def test_rerun_connect_without_a_viewer_warns_keeps_acting_and_exits_0(ros_env, client, tiny_policy_dir,
                                                                         reference):
    """No viewer on the default port: the node still acts, diagnostics WARN with the recorder's reason, and
    SIGINT ends it with exit 0 and no traceback (the recorder's close is bounded)."""
    with socket.socket() as probe:
        if probe.connect_ex(("127.0.0.1", 9876)) == 0:
            pytest.skip("something listens on 127.0.0.1:9876 (a Rerun viewer?)")
    obs = observations(1, seed=21)[0]
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "rerun_mode:=connect") as proc:
        client.connected()
        client.goal_pub.publish(vec_msg(GOAL))
        client.spin_until(lambda: (client.obs_pub.publish(vec_msg(obs)), client.executor.spin_once(timeout_sec=0.05),
                                   bool(client.actions))[-1], "an action with the recorder failed")
        np.testing.assert_array_equal(client.actions[-1], reference.act(obs, GOAL).action)
        status = client.wait_status(lambda s: "rerun error" in _values(s), "the recorder's failure on /diagnostics")
        assert status.level == DiagnosticStatus.WARN
        assert "no Rerun viewer" in _values(status)["rerun error"]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(WAIT) == 0
        assert "Traceback" not in proc.stdout.read()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_exits_0_within_3_s_of_a_signal_while_its_viewer_takes_nothing(ros_env, client, tiny_policy_dir, sig):
    """A "viewer" that accepts the connection and never reads (a hung Rerun): the recording backs up, yet
    SIGINT or SIGTERM ends the node with exit 0 within 3 s (issue 35): the recorder's close gives up after
    CLOSE_TIMEOUT and the process skips the interpreter's finalisation; the stop action still goes out."""
    listener = socket.socket()
    try:
        listener.bind(("127.0.0.1", 9876))
    except OSError:
        listener.close()
        pytest.skip("127.0.0.1:9876 is taken (a Rerun viewer?)")
    listener.listen(2)
    listener.setblocking(False)
    # The node's probe is accepted (so the recorder is past Rerun's import); its stream's connection
    # then waits in the backlog, never accepted: its handshake and every byte after it stall.
    accepted: list[socket.socket] = []

    def act_once() -> bool:
        client.obs_pub.publish(vec_msg(obs))
        client.executor.spin_once(timeout_sec=0.05)
        if not accepted:
            try:
                accepted.append(listener.accept()[0])
            except BlockingIOError:
                pass
        return bool(client.actions)

    try:
        obs = observations(1, seed=22)[0]
        with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "rerun_mode:=connect") as proc:
            client.connected()
            client.goal_pub.publish(vec_msg(GOAL))
            client.spin_until(lambda: act_once() and bool(accepted), "the node acting and streaming to a viewer")
            for _ in range(30):  # a backlog for the recorder to be busy with
                client.actions.clear()
                client.spin_until(act_once, "an action with a viewer that reads nothing")
            client.actions.clear()
            start = time.monotonic()
            proc.send_signal(sig)
            code = proc.wait(WAIT)
            elapsed = time.monotonic() - start
            out = proc.stdout.read()
        assert code == 0 and "Traceback" not in out, out
        assert f"the recording did not finish within {CLOSE_TIMEOUT:g} s" in out
        assert elapsed < 3.0, f"exit took {elapsed:.2f} s"
        client.spin_until(lambda: (client.executor.spin_once(timeout_sec=0.05),
                                   any(np.array_equal(a, STOP) for a in client.actions))[-1], "the stop action")
    finally:
        for conn in [*accepted, listener]:
            conn.close()


def test_unknown_rerun_mode_exits_with_one_clear_line(ros_env, tiny_policy_dir):
    code, lines = _start_failure(ros_env, f"policy_path:={tiny_policy_dir}", "rerun_mode:=bogus")
    assert code != 0 and len(lines) == 1, lines
    assert "rerun_mode 'bogus' is not one of: off, save, spawn, connect" in lines[0]


def _deleteall_since(client: Client, start: int) -> bool:
    return any([m.action for m in arr.markers] == [Marker.DELETEALL] for arr in client.markers[start:])


def _publish_until_counted(client: Client, obs: np.ndarray, count: int) -> DiagnosticStatus:
    """Publish `obs` until a status counts `count` observations (a fresh subscription may miss the first)."""
    start = len(client.status)

    def counted() -> bool:
        client.obs_pub.publish(vec_msg(obs))
        client.executor.spin_once(timeout_sec=0.05)
        return any(int(_values(s)["observations received"]) >= count for s in client.status[start:])

    client.spin_until(counted, f"{count} observations counted")
    return next(s for s in client.status[start:] if int(_values(s)["observations received"]) >= count)


def test_namespace_and_wildcard_params_file(ros_env, tiny_policy_dir, reference, tmp_path):
    """-r __ns:=/robot1 moves every topic and service under /robot1; a `/**:` params file applies there."""
    params = tmp_path / "params.yaml"
    params.write_text(f"/**:\n  ros__parameters:\n    policy_path: {tiny_policy_dir}\n    frame_id: world\n")
    client = Client(ns="/robot1")
    root_obs = client.node.create_publisher(Float32MultiArray, "/coghp/observation", OBSERVATION_QOS)
    try:
        with policy_node(ros_env, ros_args=("-r", "__ns:=/robot1", "--params-file", str(params))):
            obs = observations(1, seed=21)[0]
            client.prime(GOAL, obs, reference)
            np.testing.assert_array_equal(client.ping_obs(obs), reference.act(obs, GOAL).action)
            client.spin_until(lambda: bool(client.markers), "markers under the namespace")
            assert all(m.header.frame_id == "world" for m in client.markers[-1].markers)
            status = client.wait_status(lambda s: True, "/robot1/policy_node's status")
            assert status.name == "/robot1/policy_node: policy" and status.hardware_id == str(tiny_policy_dir)
            assert root_obs.get_subscription_count() == 0  # nothing listens outside the namespace
            assert client.reset_cli.service_name == "/robot1/policy_node/reset" and client.call(
                client.reset_cli, Trigger.Request()).success
    finally:
        client.close()


def test_invalid_transition_is_refused_and_deactivate_forgets_the_goal(ros_env, client, tiny_policy_dir, reference):
    obs = observations(1, seed=11)[0]
    x, y = 4.5, 17.25
    want = reference.act(obs, reference.goal_from_xy(x, y)).action
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}") as proc:
        client.connected()
        assert client.lifecycle_cli.wait_for_service(timeout_sec=WAIT)
        # The goal only via goal_pose (volatile): nothing can bring it back after a deactivation.
        client.spin_until(lambda: (client.pose_pub.publish(pose_msg(x, y)), client.obs_pub.publish(vec_msg(obs)),
                                   client.executor.spin_once(timeout_sec=0.05), bool(client.actions))[-1],
                          "an action after goal_pose")
        # Active has no transition 3 (activate): rclpy would raise RCLError and end the process.
        refused = client.call(client.lifecycle_cli, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
        assert refused.success is False
        np.testing.assert_array_equal(client.ping_obs(obs), want)
        assert proc.poll() is None

        acted, markers = len(client.actions), len(client.markers)
        for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_ACTIVATE):
            assert client.call(client.lifecycle_cli, ChangeState.Request(transition=Transition(id=transition))).success
        client.spin_until(lambda: len(client.actions) > acted and _deleteall_since(client, markers),
                          "the stop action and cleared markers on deactivate")
        np.testing.assert_array_equal(client.actions[acted], STOP)
        seen = int(_values(client.wait_status(lambda s: True, "a status"))["observations received"])
        status = _publish_until_counted(client, obs, seen + 1)
        assert status.message == "waiting for goal"  # the goal went with the deactivation
        assert len(client.actions) == acted + 1

        done = client.call(client.lifecycle_cli, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_ACTIVE_SHUTDOWN)))
        assert done.success
        final = client.wait_status(lambda s: "finalized" in s.message, "a finalized status")
        assert final.message == "finalized (lifecycle shutdown): not acting"
        again = client.call(client.lifecycle_cli, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
        assert again.success is False and proc.poll() is None


def test_a_late_node_gets_the_latched_goal_and_sigint_stops_safely(ros_env, client, tiny_policy_dir, reference):
    """sim_node latches the goal once per episode: a policy (re)started after that must still act."""
    obs = observations(1, seed=12)[0]
    client.goal_pub.publish(vec_msg(GOAL))  # once, before the node exists
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}") as proc:
        client.spin_until(lambda: (client.obs_pub.publish(vec_msg(obs)), client.executor.spin_once(timeout_sec=0.05),
                                   bool(client.actions))[-1], "an action on the latched goal")
        np.testing.assert_array_equal(client.actions[-1], reference.act(obs, GOAL).action)
        acted = len(client.actions)
        proc.send_signal(signal.SIGINT)
        client.spin_until(lambda: len(client.actions) > acted and np.array_equal(client.actions[-1], STOP),
                          "the stop action on SIGINT")
        assert proc.wait(WAIT) == 0
        client.executor.spin_once(timeout_sec=0.2)
        np.testing.assert_array_equal(client.actions[-1], STOP)  # the stop is the last action
        for action in client.actions[acted:-1]:  # observations still in flight at the signal act as usual
            np.testing.assert_array_equal(action, reference.act(obs, GOAL).action)
        assert "Traceback" not in proc.stdout.read()


def test_plain_and_latched_goal_publishers_both_drive_the_node(ros_env, client, tiny_policy_dir, reference):
    """A latched goal_pose sent before the node exists, then a plain rclpy publisher (default QoS, what
    `ros2 topic pub` also offers): both reach it. A best-effort one cannot, and the status says so."""
    obs = observations(1, seed=43)[0]
    latched_pose = client.node.create_publisher(PoseStamped, "/coghp/goal_pose", GOAL_QOS)
    latched_pose.publish(pose_msg(4.5, 17.25))
    plain_goal = client.node.create_publisher(Float32MultiArray, "/coghp/goal", 10)
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}"):
        client.spin_until(lambda: (client.obs_pub.publish(vec_msg(obs)), client.executor.spin_once(timeout_sec=0.05),
                                   bool(client.actions))[-1], "an action on the latched goal_pose")
        np.testing.assert_array_equal(client.actions[-1], reference.act(obs, reference.goal_from_xy(4.5, 17.25)).action)
        goal = np.array([3.0, 21.0], np.float32)
        want = reference.act(obs, goal).action
        client.spin_until(lambda: (plain_goal.publish(vec_msg(goal)), client.obs_pub.publish(vec_msg(obs)),
                                   client.executor.spin_once(timeout_sec=0.05),
                                   np.array_equal(client.actions[-1], want))[-1], "an action on the plain goal")
        # A valid goal clears the incompatible-publisher note: let the loop's last goals land first.
        client.node.destroy_publisher(plain_goal)
        client.wait_status(lambda s: True, "a status after the last plain goal")
        best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        client.node.create_publisher(Float32MultiArray, "/coghp/goal", best_effort)
        warn = client.wait_status(lambda s: "incompatible QoS" in s.message, "a WARN about the best-effort publisher")
        assert warn.level == DiagnosticStatus.WARN
        assert warn.message == ("a publisher on /coghp/goal has an incompatible QoS (RELIABILITY): publish it reliable")


def test_diagnostics_go_on_with_use_sim_time_and_no_clock(ros_env, client, tiny_policy_dir):
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}", "use_sim_time:=true"):
        first = client.wait_status(lambda s: True, "a status without /clock")
        second = client.wait_status(lambda s: True, "a second status without /clock")
        assert first.message == second.message == "waiting for goal"


def test_empty_frame_id_is_refused_at_run_time(ros_env, client, tiny_policy_dir, reference):
    with policy_node(ros_env, f"policy_path:={tiny_policy_dir}"):
        refused = set_parameter(client, "frame_id", "")
        assert not refused.successful and "frame_id must not be empty" in refused.reason
        assert set_parameter(client, "frame_id", "odom").successful
        client.prime(GOAL, observations(1, seed=13)[0], reference)
        client.ping_obs(observations(1, seed=14)[0])
        client.spin_until(lambda: bool(client.markers), "markers")
        assert {m.header.frame_id for m in client.markers[-1].markers} == {"odom"}
        assert all(m.lifetime.sec == 1 for m in client.markers[-1].markers)  # they expire if not renewed


def _start_failure_args(env: dict[str, str], *args: str) -> tuple[int, list[str]]:
    done = subprocess.run([str(NODE), *args], env=env, capture_output=True, text=True, timeout=120)
    return done.returncode, [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]


def test_malformed_ros_args_and_unknown_parameters_are_one_line_each(ros_env, tmp_path):
    code, lines = _start_failure_args(ros_env, "--ros-args", "-p", "rate_hz")
    assert code == 2 and not any("Traceback" in ln for ln in lines), lines
    assert [ln for ln in lines if ln.startswith("policy_node: error:")] == [
        "policy_node: error: failed to initialize rcl: Couldn't parse parameter override rule: '-p rate_hz'; "
        "arguments are --ros-args -p NAME:=VALUE (see policy_node --help)"]
    code, lines = _start_failure_args(ros_env, "--ros-args", "-p", "polcy_path:=/x")  # misspelt
    assert code == 1 and len(lines) == 2, lines
    assert "ignoring unknown parameter(s) polcy_path: policy_node --help lists its parameters" in lines[0]
    assert "policy_path is required" in lines[1]
    params = tmp_path / "empty_frame.yaml"
    params.write_text('/**:\n  ros__parameters:\n    frame_id: ""\n    policy_path: /x\n')
    code, lines = _start_failure_args(ros_env, "--ros-args", "--params-file", str(params))
    assert code == 1 and len(lines) == 1 and "frame_id is empty" in lines[0], lines


def test_help_prints_usage_and_starts_no_node(ros_env):
    from coghp_ros.policy_node import PARAMETERS

    done = subprocess.run([str(NODE), "--help"], env=ros_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stderr == ""
    assert done.stdout.startswith("usage: ros2 run coghp_ros policy_node")
    for name in (*PARAMETERS, "coghp/observation", "coghp/action", "/diagnostics", "~/set_enabled"):
        assert name in done.stdout


def test_bad_xy_indices_stop_the_node_at_start(ros_env, tmp_path, tiny_policy_dir):
    import json
    import shutil

    bad = tmp_path / "policy"
    shutil.copytree(tiny_policy_dir, bad)
    meta = json.loads((bad / "policy.json").read_text())
    meta["xy_indices"] = [0, 2]  # goal_dim is 2
    (bad / "policy.json").write_text(json.dumps(meta))
    code, lines = _start_failure(ros_env, f"policy_path:={bad}")
    assert code == 1 and len(lines) == 1 and "xy_indices" in lines[0], lines


def test_sigterm_while_loading_the_policy_exits_cleanly(ros_env, tiny_policy_dir):
    """SIGTERM as soon as torch is being mapped in, i.e. while autostart loads the policy."""
    proc = subprocess.Popen([str(NODE), "--ros-args", "-p", f"policy_path:={tiny_policy_dir}"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        maps = Path(f"/proc/{proc.pid}/maps")
        end = time.monotonic() + WAIT
        while "libtorch" not in maps.read_text():
            assert time.monotonic() < end and proc.poll() is None, "the node never started loading torch"
            time.sleep(0.005)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "loaded pointmaze" not in out, "the signal came after loading: this run shows nothing"
    assert proc.returncode == 0 and "Traceback" not in out, out


# --- in-process: callbacks driven directly ------------------------------------------------------

@pytest.fixture
def node(tiny_policy_dir, ros_env):
    from rclpy.parameter import Parameter

    from coghp_ros.policy_node import PolicyNode

    context = Context()
    rclpy.init(context=context)
    n = PolicyNode(context=context, parameter_overrides=[Parameter("policy_path", value=str(tiny_policy_dir))])
    assert n.start()
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.shutdown(context=context)


class _Raising:
    def __init__(self, meta, exc: Exception):
        self.meta, self.exc = meta, exc

    def act(self, *args, **kwargs):
        raise self.exc


def test_an_exception_in_a_callback_is_reported_and_the_message_dropped(node, capfd):
    node._on_goal(Float32MultiArray(data=[20.0, 20.0]))
    # A policy that breaks at inference (e.g. bounds that do not broadcast): no action, ERROR that stays.
    node.controller.policy = _Raising(node.controller.meta, ValueError("operands could not be broadcast"))
    node._on_observation(Float32MultiArray(data=[1.0, 2.0]))
    for _ in range(2):  # the second report covers a period without input: still ERROR
        status = node.diagnostic_status()
        assert status.level == DiagnosticStatus.ERROR
        assert "policy failed (ValueError: operands could not be broadcast)" in status.message
    assert _values(status)["actions published"] == "0"
    # Anything else that goes wrong inside a callback: reported, dropped, the node carries on.
    node.controller.observe = lambda *a, **k: {}["boom"]
    node._on_observation(Float32MultiArray(data=[1.0, 2.0]))
    status = node.diagnostic_status()
    assert status.level == DiagnosticStatus.ERROR
    assert "internal error in _on_observation: KeyError: 'boom'; message dropped" in status.message
    assert _values(status)["callback errors"] == "1"
    err = capfd.readouterr().err
    assert "rejected: policy failed (ValueError" in err and "internal error in _on_observation" in err


def test_a_refused_action_and_an_internal_error_each_stop_once(node):
    """Driven through the node's callbacks, the outputs read on the wire by a listener."""
    listener = rclpy.create_node("action_listener", context=node.context)
    got: list[list[float]] = []
    listener.create_subscription(Float32MultiArray, "/coghp/action", lambda m: got.append(list(m.data)), STREAM_QOS)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(listener)

    def received(count: int) -> list[list[float]]:
        end = time.monotonic() + WAIT
        while len(got) < count:
            assert time.monotonic() < end, f"gave up waiting for {count} actions"
            executor.spin_once(timeout_sec=0.05)
        return got

    try:
        end = time.monotonic() + WAIT
        while not node._action_pub.get_subscription_count():
            assert time.monotonic() < end, "discovery"
            executor.spin_once(timeout_sec=0.05)
        obs, policy = Float32MultiArray(data=[1.0, 2.0]), node.controller.policy
        node._on_goal(Float32MultiArray(data=[20.0, 20.0]))
        node._on_observation(obs)
        (action,) = received(1)
        node.controller.policy = _Raising(policy.meta, ValueError("broken"))
        node._on_observation(obs)
        node._on_observation(obs)  # refused again: no second stop
        status = node.diagnostic_status()
        assert status.level == DiagnosticStatus.ERROR and "policy failed (ValueError: broken)" in status.message
        node.controller.policy = policy
        node._on_observation(obs)
        assert received(3) == [action, STOP.tolist(), action]  # in order: one stop between the actions
        node.controller.observe = lambda *a, **k: {}["boom"]  # an internal error on the control path
        node._on_observation(obs)
        status = node.diagnostic_status()
        assert status.level == DiagnosticStatus.ERROR and "internal error in _on_observation" in status.message
        assert received(4)[3] == STOP.tolist()
        assert _values(node.diagnostic_status())["stopped because"].startswith("internal error in _on_observation")
    finally:
        executor.shutdown()
        listener.destroy_node()


def test_observation_queue_is_small(node):
    """A backlog the node could not take is not answered: only the newest few are kept, which also
    bounds the memory a flood of huge messages can pin (depth x message size)."""
    from rclpy.executors import SingleThreadedExecutor as Executor

    from coghp_ros.interfaces import OBSERVATION_DEPTH

    sender = rclpy.create_node("backlog_sender", context=node.context)
    try:
        pub = sender.create_publisher(Float32MultiArray, "/coghp/observation", OBSERVATION_QOS)
        end = time.monotonic() + WAIT
        while not pub.get_subscription_count():
            assert time.monotonic() < end, "discovery"
            time.sleep(0.05)
        backlog = observations(30, seed=31)
        for obs in backlog:  # while the node is not spinning: a stalled controller
            pub.publish(vec_msg(obs))
        executor = Executor(context=node.context)
        executor.add_node(node)
        end = time.monotonic() + 2.0  # a bound on the wait, not a measurement: stops once the queue is drained
        while time.monotonic() < end and not np.array_equal(node.controller.observation, backlog[-1]):
            executor.spin_once(timeout_sec=0.05)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.01)
        executor.remove_node(node)
        assert 1 <= node.controller.observations <= OBSERVATION_DEPTH <= 5  # of 30 sent
        np.testing.assert_array_equal(node.controller.observation, backlog[-1])
    finally:
        sender.destroy_node()
