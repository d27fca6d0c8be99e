"""Goals a person gives, in the closed loop: sim_node and policy_node (the shipped policies) as their own
processes in lockstep, as `coghp demo` runs them, and an rclpy client that sends the goal.

- The arm: a `goal_pose` (an OGBench evaluation task's target position, from that task's start) moves
  the cube there, within OGBench's cube success threshold.
- The maze: `coghp/reach_goal` runs to each of its ends: feedback with a falling distance and the decoded
  subgoals, then reached; a second goal canceled, with one stop action on the wire; a third timed out.

sim_node publishes no goal of its own (`publish_goal:=false`): the client's is the only one.
"""
from __future__ import annotations

import subprocess
import sys
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from coghp_interfaces.action import ReachGoal
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from coghp_core.envs import episode_seed
from coghp_core.runtime import Policy
from coghp_ros.interfaces import GOAL_QOS, STREAM_QOS
from coghp_ros.messages import subgoals_from_msg
from coghp_ros.reach import CUBE_TOLERANCE, MAZE_TOLERANCE
from coghp_ros.world import cube_goal, cube_positions
from sim_bridge.sim import Simulation
from processes import stopped_at_exit

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
WAIT = 120.0  # a safety net for a hung process on a loaded machine, never a measured quantity
SEED = 0


@contextmanager
def node(exe: str, ros_env: dict[str, str], log: Path, **params) -> Iterator[subprocess.Popen]:
    args = [str(BIN / exe), "--ros-args", *(a for k, v in params.items() for a in ("-p", f"{k}:={v}"))]
    with open(log, "w") as out:
        proc = subprocess.Popen(args, env=ros_env, stdout=out, stderr=subprocess.STDOUT, text=True)
    with stopped_at_exit(proc, grace=15) as running:
        yield running


class Client:
    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("closed_loop_goal_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.actions: list[np.ndarray] = []
        self.observations: list[np.ndarray] = []
        self.streams = [
            self.node.create_subscription(Float32MultiArray, "/coghp/action",
                                          lambda m: self.actions.append(np.array(m.data, np.float32)), STREAM_QOS),
            self.node.create_subscription(Float32MultiArray, "/coghp/observation",
                                          lambda m: self.observations.append(np.array(m.data, np.float32)),
                                          STREAM_QOS)]

    def streams_matched(self) -> bool:
        return all(s.get_publisher_count() > 0 for s in self.streams)

    def spin_until(self, cond: Callable[[], bool], what: str, procs: tuple[subprocess.Popen, ...] = (),
                   timeout: float = WAIT) -> None:
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, f"gave up waiting for {what}"
            assert all(p.poll() is None for p in procs), f"a node exited while waiting for {what}"
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def client(ros_env) -> Iterator[Client]:
    c = Client()
    yield c
    c.close()


def pose(x: float, y: float, z: float = 0.0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = "map"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    msg.pose.orientation.w = 1.0  # yaw 0
    return msg


def test_goal_pose_moves_the_arms_cube_to_the_asked_position(ros_env, client, tmp_path):
    env, task = "cube-single-noisy-v0", 2
    policy_dir = REPO / "policies" / "cube-single-noisy"
    info = Simulation(env)._u.task_infos[task - 1]  # OGBench's task 2: the cube from (0.35, 0) to (0.5, 0)
    target = np.asarray(info["goal_xyzs"][0], np.float64)
    reference = Policy.load(policy_dir, num_threads=1)
    template_cube = cube_positions(reference.meta.goal_template)[0, 0]
    assert np.linalg.norm(target - template_cube) > 0.1  # not where the export's template (task 1) puts it
    cubes: list[np.ndarray] = []
    client.node.create_subscription(PoseStamped, "/sim/cube_0/pose", lambda m: cubes.append(
        np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])), STREAM_QOS)
    # Latched, so it reaches the node whenever discovery matches it (a plain publisher works too: tested
    # in test_policy_node).
    goal_pub = client.node.create_publisher(PoseStamped, "/coghp/goal_pose", GOAL_QOS)
    goal_pub.publish(pose(*target))
    with ExitStack() as stack:
        policy = stack.enter_context(node("policy_node", ros_env, tmp_path / "policy.log", policy_path=policy_dir,
                                          command_timeout=0.0))
        sim = stack.enter_context(node("sim_node", ros_env, tmp_path / "sim.log", env=env, task_id=task,
                                       episodes=1, seed=SEED, publish_goal="false"))
        client.spin_until(lambda: sim.poll() is not None, "the episode's end", (policy,))
        client.spin_for(0.3)  # the last cube pose, published just before the exit
    sim_log = (tmp_path / "sim.log").read_text()
    assert sim.returncode == 0, sim_log
    assert "episode 1/1 task 2: success" in sim_log  # OGBench's own judgement of its task
    distance = np.linalg.norm(cubes[-1] - target)
    assert distance <= CUBE_TOLERANCE, f"cube ended {distance:.3f} m from the asked {target}"
    assert np.linalg.norm(cubes[0] - target) > 0.1  # it moved it there

    # The same episode in-process: the node acted on exactly that goal (the pose completed by the template).
    obs, _ = Simulation(env).reset(task, seed=episode_seed(SEED, task, 0))
    goal = cube_goal(reference.meta.goal_template, target, 0.0)
    np.testing.assert_array_equal(client.actions[0], reference.act(obs, goal).action)


MAZE = "pointmaze-medium-navigate-v0"
REACHED_AT = (8.0, 8.0)  # cell (3, 3): ~70 steps from task 1's start, far from task 1's own goal
FAR = (20.0, 12.0)  # cell (4, 6): well over 20 steps away from there


def set_timeout(client: Client, seconds: float) -> None:
    cli = client.node.create_client(SetParameters, "/policy_node/set_parameters")
    assert cli.wait_for_service(timeout_sec=WAIT)
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=seconds)
    future = cli.call_async(SetParameters.Request(parameters=[ParameterMsg(name="reach_goal_timeout", value=value)]))
    client.spin_until(future.done, "set_parameters")
    assert future.result().results[0].successful


def test_reach_goal_action_reaches_cancels_and_times_out(ros_env, client, tmp_path):
    policy_dir = REPO / "policies" / "pointmaze-medium-navigate"
    reference = Policy.load(policy_dir, num_threads=1)
    action = ActionClient(client.node, ReachGoal, "/coghp/reach_goal")
    feedback: list[ReachGoal.Feedback] = []

    def send(xy: tuple[float, float]):
        feedback.clear()
        sent = action.send_goal_async(ReachGoal.Goal(pose=pose(*xy)),
                                      feedback_callback=lambda m: feedback.append(m.feedback))
        client.spin_until(sent.done, "the goal's acceptance")
        handle = sent.result()
        assert handle.accepted
        return handle, handle.get_result_async()

    def stops_since(start: int) -> int:
        return sum(not a.any() for a in client.actions[start:])

    with ExitStack() as stack:
        # Sim time: the timeout and the feedback's elapsed count simulated seconds (0.1 s a step).
        policy = stack.enter_context(node("policy_node", ros_env, tmp_path / "policy.log", policy_path=policy_dir,
                                          command_timeout=0.0, use_sim_time="true"))
        sim = stack.enter_context(node("sim_node", ros_env, tmp_path / "sim.log", env=MAZE, task_id=1,
                                       episodes=1, seed=SEED, publish_goal="false"))
        procs = (policy, sim)
        assert action.wait_for_server(timeout_sec=WAIT)
        # The streams are discovered apart from the action server: a goal sent before they match runs its whole
        # first leg (~1 s in lockstep) unseen by the client ("0 of 14 feedback distances match" once in CI).
        client.spin_until(client.streams_matched, "the action and observation streams", procs)

        # 1. Reached: feedback with each action, the distance falling to within OGBench's 1 m, one stop.
        handle, result = send(REACHED_AT)
        client.spin_until(result.done, "the first result", procs)
        done = result.result()
        assert done.status == GoalStatus.STATUS_SUCCEEDED
        assert done.result.outcome == ReachGoal.Result.REACHED
        assert done.result.distance <= done.result.tolerance == MAZE_TOLERANCE["pointmaze"]
        client.spin_for(1.0)  # the sim asks again (no goal now): no action answers it
        distances = [f.distance for f in feedback]
        assert len(distances) > 20 and distances[0] > 10.0 and distances[-1] < 2.0
        assert all(later < earlier + 0.5 for earlier, later in zip(distances, distances[1:]))  # falling
        moving = [a for a in client.actions if a.any()]
        assert len(moving) == len(feedback) and stops_since(0) == 1 and not client.actions[-1].any()
        elapsed = np.array([f.elapsed for f in feedback])  # sim time, 0.1 s per simulated step (the clock and
        assert (np.diff(elapsed) >= 0).all()  # the observation travel apart: one may overtake the other)
        # At most one feedback per step; a loaded CPU may leave steps unanswered (1.8 s of sim time seen once).
        assert elapsed[-1] - elapsed[0] >= 0.1 * (len(elapsed) - 1) - 0.2 - 1e-6
        goal = reference.goal_from_xy(*REACHED_AT)
        seen = np.array([np.linalg.norm(o[:2] - goal[:2]) for o in client.observations])
        checked = feedback[::5]
        matched = 0
        for f in checked:  # each chain is what the policy decodes for the state it answered
            k = int(np.argmin(np.abs(seen - f.distance)))
            if abs(seen[k] - f.distance) >= 1e-4:
                continue  # the client missed that observation (a best-effort stream on a loaded CPU drops some)
            matched += 1
            want = reference.act(client.observations[k], goal).subgoals
            np.testing.assert_allclose(subgoals_from_msg(f.subgoals), want, atol=1e-5)
        assert matched >= len(checked) / 2, f"{matched} of {len(checked)} feedback distances match an observation"

        # 2. Canceled: the robot stops (one stop action) and stays stopped.
        start = len(client.actions)
        handle, result = send(FAR)
        client.spin_until(lambda: len(feedback) >= 5, "feedback on the second goal", procs)
        canceling = handle.cancel_goal_async()
        client.spin_until(lambda: canceling.done() and result.done(), "the cancel and its result", procs)
        assert len(canceling.result().goals_canceling) == 1
        assert (result.result().status, result.result().result.outcome) == (GoalStatus.STATUS_CANCELED,
                                                                            ReachGoal.Result.CANCELED)
        client.spin_for(1.5)
        assert stops_since(start) == 1 and not client.actions[-1].any()

        # 3. Timed out after reach_goal_timeout simulated seconds, with one stop.
        set_timeout(client, 1.0)
        start = len(client.actions)
        handle, result = send(FAR)
        client.spin_until(result.done, "the third result", procs)
        done = result.result()
        assert (done.status, done.result.outcome) == (GoalStatus.STATUS_ABORTED, ReachGoal.Result.TIMED_OUT)
        assert "timed out after 1 s" in done.result.message and done.result.distance > 1.0
        assert 9 <= len(feedback) <= 12 and feedback[-1].elapsed <= 1.0 + 1e-6
        client.spin_for(1.0)
        assert stops_since(start) == 1 and not client.actions[-1].any()
    assert "Traceback" not in (tmp_path / "policy.log").read_text()
