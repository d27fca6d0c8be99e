"""sim_node as a real process (the installed executable) driven by an in-process rclpy client on loopback."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float32MultiArray
from std_srvs.srv import Trigger

from coghp_ros.messages import subgoals_to_msg
from coghp_core.envs import episode_seed
from recordings import rrd_by_episode, rrd_rows
from sim_bridge.sim import Simulation

SIM_NODE = str(Path(sys.executable).with_name("sim_node"))
ENV = "pointmaze-medium-navigate-v0"
SEED = 5
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEADLINE = 60.0  # a safety net for a hung process, never a measured quantity


def controller(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Head straight for the goal (it reaches task 1's goal in the medium maze, sliding along walls)."""
    return np.clip(goal[:2] - obs[:2], -1.0, 1.0).astype(np.float32)


def bad_action(i: int):
    """Step 2 gets NaN, step 4 the wrong length; the rest come from `controller`."""
    return {2: [float("nan"), 0.0], 4: [0.5, 0.5, 0.5]}.get(i)


def reference_episode(task: int) -> tuple[np.ndarray, list, list[np.ndarray], bool]:
    """The same episode in-process: goal, the actions sent, observations after each step, success."""
    sim = Simulation(ENV)
    obs, goal = sim.reset(task, seed=episode_seed(SEED, task, 0))
    actions, observations = [], [obs]
    while not sim.done:
        a = bad_action(len(actions))
        a = controller(obs, goal).tolist() if a is None else a
        actions.append(a)
        r = sim.step(a)
        obs = r.observation
        observations.append(obs)
    return goal, actions, observations, r.success


class Client:
    """The policy side: publishes actions (and subgoal chains), records what the sim publishes."""

    def __init__(self, actions: list | None = None, subgoals: bool = False, ns: str = "") -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node("test_client", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.actions = actions  # None: do not answer observations
        self.send_subgoals = subgoals
        self.obs: list[np.ndarray] = []
        self.goals: list[np.ndarray] = []
        self.poses: list[PoseStamped] = []
        self.success: list[bool] = []
        self.clock: list[int] = []
        self.diag: list[DiagnosticStatus] = []
        self.odom: list[Odometry] = []
        n = self.node
        self.action_pub = n.create_publisher(Float32MultiArray, f"{ns}/coghp/action", RELIABLE)
        self.subgoal_pub = n.create_publisher(Float32MultiArray, f"{ns}/coghp/subgoals", RELIABLE)
        n.create_subscription(Float32MultiArray, f"{ns}/coghp/observation", self._on_obs, RELIABLE)
        n.create_subscription(Float32MultiArray, f"{ns}/coghp/goal", lambda m: self.goals.append(np.array(m.data)),
                              LATCHED)
        n.create_subscription(PoseStamped, f"{ns}/sim/pose", self.poses.append, RELIABLE)
        n.create_subscription(Odometry, f"{ns}/sim/odom", self.odom.append, RELIABLE)
        n.create_subscription(Bool, f"{ns}/sim/success", lambda m: self.success.append(m.data), RELIABLE)
        n.create_subscription(Clock, "/clock", lambda m: self.clock.append(m.clock.sec * 10**9 + m.clock.nanosec),
                              RELIABLE)
        n.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.diag.extend(m.status), RELIABLE)

    def _on_obs(self, msg: Float32MultiArray) -> None:
        self.obs.append(np.array(msg.data, dtype=np.float32))
        if self.actions is None or len(self.obs) > len(self.actions):
            return
        i = len(self.obs) - 1
        self.action_pub.publish(Float32MultiArray(data=[float(v) for v in self.actions[i]]))
        if self.send_subgoals and i < len(self.actions) - 1:  # the last one could land after the sim exits
            chain = np.stack([self.obs[-1] + 2.0, self.obs[-1] + 1.0])  # far → near
            self.subgoal_pub.publish(subgoals_to_msg(chain))

    def spin_until(self, done, proc: subprocess.Popen | None = None) -> None:
        end = time.monotonic() + DEADLINE
        while not done() and time.monotonic() < end:
            if proc is not None and proc.poll() is not None:
                break
            self.executor.spin_once(timeout_sec=0.05)
        for _ in range(5):  # let messages published just before the exit arrive
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def start_sim(ros_env: dict, *ros_args: str, **params) -> subprocess.Popen:
    args = [SIM_NODE, "--ros-args", *ros_args, "-p", f"env:={ENV}", "-p", f"seed:={SEED}"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return subprocess.Popen(args, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def test_lockstep_episode_matches_the_plain_simulation(ros_env, procs, tmp_path):
    goal, actions, ref_obs, ref_success = reference_episode(task=1)
    steps = len(actions)
    assert ref_success and 20 < steps < 1000  # a real, successful episode of known length
    rrd = tmp_path / "sim.rrd"
    client = Client(actions, subgoals=True)
    try:
        proc = start_sim(ros_env, task_id=1, episodes=1, rrd_path=str(rrd))
        procs.append(proc)
        client.spin_until(lambda: proc.poll() is not None, proc)
        out, err = proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    # The goal and every observation agree bit for bit with the same episode run in-process; the
    # terminal observation is not published (an answer to it would belong to no step).
    np.testing.assert_array_equal(client.goals[-1], goal)
    assert len(client.obs) == steps
    for got, want in zip(client.obs, ref_obs[:-1], strict=True):
        np.testing.assert_array_equal(got, want)
    # One pose, success flag and clock tick at the reset and after every step.
    assert len(client.poses) == len(client.success) == len(client.clock) == steps + 1
    last = client.poses[-1].pose.position
    np.testing.assert_allclose([last.x, last.y], ref_obs[-1][:2], atol=1e-6)
    assert client.poses[-1].header.frame_id == "map"
    assert client.success[-1] and not any(client.success[:-1])
    assert client.clock == [i * 100_000_000 for i in range(steps + 1)]  # sim time: 0.1 s per step
    # Rejected actions are ERROR diagnostics, and the episode went on to its end.
    errors = [d for d in client.diag if d.level == DiagnosticStatus.ERROR]
    assert len(errors) == 2
    assert "step 3" in errors[0].message and "NaN" in errors[0].message
    assert "step 5" in errors[1].message and "3 values, expected 2" in errors[1].message
    (episode,) = [d for d in client.diag if d.name == "/sim_node: episode"]
    assert episode.level == DiagnosticStatus.OK
    assert {kv.key: kv.value for kv in episode.values}["steps"] == str(steps)
    assert f"episode 1/1 task 1: success after {steps} steps" in out
    assert "summary: 1/1 episodes succeeded (100.0%); task 1: 1/1" in out
    # The recording has every step and every chain the client sent.
    rows = rrd_rows(rrd)
    assert rows[("/world/agent", "Points3D")] == rows[("/action", "Scalars")] == steps
    assert rows[("/world/subgoals", "Points3D")] == rows[("/world/chain", "LineStrips3D")] == steps - 1
    assert rows[("/world/success", "Points3D")] == 1
    assert rows[("/world/scene", "Boxes3D")] == 1


def test_reset_service_restarts_the_episode_and_sigint_exits_cleanly(ros_env, procs):
    first, goal = Simulation(ENV).reset(1, seed=episode_seed(SEED, 1, 0))
    client = Client([[1.0, 0.0]] * 2)
    try:
        proc = start_sim(ros_env, task_id=1, episodes=0, action_timeout=3600.0)  # no re-sent observations here
        procs.append(proc)
        client.spin_until(lambda: len(client.obs) >= 3, proc)  # reset obs + two steps; no third action
        np.testing.assert_array_equal(client.obs[0], first)
        reset = client.node.create_client(Trigger, "/sim_node/reset")
        assert reset.wait_for_service(timeout_sec=DEADLINE)
        future = reset.call_async(Trigger.Request())
        client.spin_until(lambda: future.done() and len(client.obs) >= 4, proc)
        assert future.result().success, future.result().message
        assert "episode 1 restarted (task 1)" == future.result().message
        # The episode starts over from its own seed: the same start and goal again.
        np.testing.assert_array_equal(client.obs[3], first)
        assert len(client.goals) == 2
        np.testing.assert_array_equal(client.goals[-1], goal)
        assert not np.array_equal(client.obs[2], first)  # it had moved
        assert client.clock[-1] == 2 * 100_000_000  # sim time keeps running across resets
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0
    assert "Traceback" not in err and "Traceback" not in out
    assert "summary: no episode finished" in out


def test_realtime_steps_on_its_own_and_zeroes_a_stale_action(ros_env, procs, tmp_path):
    rrd = tmp_path / "realtime.rrd"
    client = Client()  # answers nothing: one action is sent by hand below
    try:
        proc = start_sim(ros_env, task_id=2, mode="realtime", action_timeout=1.0, episodes=0, rrd_path=str(rrd))
        procs.append(proc)
        client.spin_until(lambda: len(client.obs) >= 3, proc)
        assert len(client.obs) >= 3  # stepping without any action
        sent_at = len(client.obs)
        client.action_pub.publish(Float32MultiArray(data=[0.0, 0.5]))
        # Timer ticks are never early, so 25 more steps take at least 2.5 s: the action is stale by then.
        client.spin_until(lambda: len(client.obs) >= sent_at + 25, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0 and "Traceback" not in err, err[-1200:]
    from rerun.chunk import RrdReader

    applied = [a for chunk in RrdReader(rrd).stream() if chunk.entity_path == "/action"
               and "Scalars:scalars" in chunk.to_record_batch().schema.names  # not the static series names
               for a in chunk.to_record_batch().column("Scalars:scalars").to_pylist()]
    # The last step or two before SIGINT may not reach the recording; the stale phase is long enough anyway.
    assert len(applied) >= sent_at + 20
    kinds = [tuple(a) for a in applied]
    # Zero actions, then the newest action for as long as it was fresh, then zeros again.
    first = kinds.index((0.0, 0.5))
    last = len(kinds) - 1 - kinds[::-1].index((0.0, 0.5))
    assert first >= 2 and set(kinds[:first]) == {(0.0, 0.0)}
    assert set(kinds[first:last + 1]) == {(0.0, 0.5)}
    assert set(kinds[last + 1:]) == {(0.0, 0.0)} and len(kinds) - last > 5


# --- the closed loop with the real policy node -------------------------------------------------

@pytest.fixture(scope="session")
def tiny_policy(tiny_pointmaze, tmp_path_factory) -> Path:
    """An exported CoGHP policy after 2 updates: untrained, but made by the real train → export path."""
    out = tmp_path_factory.mktemp("policy")
    coghp = str(Path(sys.executable).with_name("coghp"))
    subprocess.run([coghp, "train", "--env", ENV, "--steps", "2", "--dataset-dir", str(tiny_pointmaze),
                    "--out", str(out / "run"), "--threads", "1", "--log-every", "1", "--ckpt-every", "2"],
                   check=True, capture_output=True)
    subprocess.run([coghp, "export", str(out / "run"), "--out", str(out / "policy")], check=True, capture_output=True)
    return out / "policy"


def coghp_eval_traces(policy_dir: Path, seed: int, steps: int) -> dict[int, dict[str, np.ndarray]]:
    """Episode 0 of every task through `coghp eval`'s own episode loop, with the exported policy."""
    import ogbench
    import torch

    from coghp_core.evaluate import run_task
    from coghp_core.runtime import Policy

    threads = torch.get_num_threads()
    policy = Policy.load(policy_dir, num_threads=1)  # as policy_node runs it

    def act(obs: np.ndarray, goals: np.ndarray) -> dict[str, np.ndarray]:
        outs = [policy.act(o, g) for o, g in zip(obs, goals, strict=True)]
        return {"actions": np.stack([o.action for o in outs]), "subgoals": np.stack([o.subgoals for o in outs])}

    traces = {}
    try:
        for task in range(1, 6):
            env = ogbench.make_env_and_datasets(ENV, env_only=True, max_episode_steps=steps)
            traces[task] = run_task([env], act, task, seed=episode_seed(seed, task, 0), record=True)["trace"]
    finally:
        torch.set_num_threads(threads)
    return traces


def test_demo_closed_loop_replays_coghp_eval_step_for_step(ros_env, tiny_policy, tmp_path, capsys):
    import argparse

    from coghp_ros import demo
    from coghp_ros.rerun_log import chain_points

    seed, steps = 3, 20
    rrd = tmp_path / "demo.rrd"
    args = argparse.Namespace(policy=tiny_policy, env_name=None, episodes=1, rrd=rrd, seed=seed, max_steps=steps,
                              domain_id=int(ros_env["ROS_DOMAIN_ID"]), camera_every=0, camera_size=(240, 240))
    assert demo.run(args) == 0
    out = capsys.readouterr().out
    for task in range(1, 6):  # 20 steps are far too few for any evaluation task's goal
        assert f"episode {task}/5 task {task}: failure after {steps} steps" in out
    assert "summary: 0/5 episodes succeeded (0.0%); task 1: 0/1, task 2: 0/1" in out
    assert f"recording: {rrd}" in out

    traces = coghp_eval_traces(tiny_policy, seed, steps)
    actions = rrd_by_episode(rrd, "/action", "Scalars:scalars")
    chains = rrd_by_episode(rrd, "/world/subgoals", "Points3D:positions")
    assert sorted(actions) == [1, 2, 3, 4, 5]
    recorded_chains = 0
    for episode, task in enumerate(range(1, 6), start=1):
        ref = traces[task]
        # The same actions, bit for bit, step for step: policy_node over ROS == coghp eval's loop.
        got = np.array([v for _, v in actions[episode]])
        np.testing.assert_array_equal(got, ref["actions"].astype(np.float64))
        # Each decoded chain was recorded at the step of the state it was generated from.
        first_step = actions[episode][0][0] - 1
        for step, positions in chains.get(episode, []):
            t = step - first_step
            want = chain_points(ENV, ref["subgoals"][t])[::-1]  # stored nearest first
            np.testing.assert_allclose(positions, want, atol=1e-5)
            recorded_chains += 1
    # Every chain but each episode's last (it arrives after the episode ended) is in the recording.
    assert recorded_chains >= 5 * (steps - 1)


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and text in (proc / "cmdline").read_bytes().decode(errors="replace"):
                pids.append(int(proc.name))
        except OSError:  # exited while we looked
            continue
    return pids


def test_demo_ctrl_c_stops_both_nodes_and_keeps_the_recording(ros_env, tiny_policy, tmp_path):
    rrd = tmp_path / "interrupted.rrd"
    code = ("import argparse, sys; from coghp_ros import demo; p = argparse.ArgumentParser(); "
            "demo.add_arguments(p); sys.exit(demo.run(p.parse_args(sys.argv[1:])))")
    # Started with SIGINT ignored, as a non-interactive shell starts a background job (CI runners do):
    # Python then raises no KeyboardInterrupt unless the demo installs its own handler.
    proc = subprocess.Popen(["bash", "-c", 'trap "" INT; exec "$@"', "demo", sys.executable, "-c", code,
                             "--policy", str(tiny_policy), "--rrd", str(rrd), "--domain-id", ros_env["ROS_DOMAIN_ID"]],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Wait until the loop runs (the simulation only records once the policy is connected).
        end = time.monotonic() + DEADLINE
        while time.monotonic() < end and proc.poll() is None and not (rrd.exists() and rrd.stat().st_size > 50_000):
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)  # what Ctrl-C sends
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in err and "demo: interrupted; both nodes stopped" in err
    assert "summary: " in out and f"recording: {rrd}" in out
    assert _processes_mentioning(str(rrd)) == []  # sim_node is gone (its command line names the file)
    assert _processes_mentioning(f"policy_path:={tiny_policy}") == []
    rows = rrd_rows(rrd)
    assert rows[("/world/agent", "Points3D")] > 0 and rows[("/world/scene", "Boxes3D")] == 1


def test_lockstep_sends_goal_and_observation_again_until_answered(ros_env, procs):
    """A policy that missed the observation (restarted, re-activated) gets it again after action_timeout."""
    first, goal = Simulation(ENV).reset(1, seed=episode_seed(SEED, 1, 0))
    client = Client(actions=None)  # answers nothing by itself
    try:
        proc = start_sim(ros_env, task_id=1, episodes=1, max_steps=2, action_timeout=0.2)
        procs.append(proc)
        client.spin_until(lambda: len(client.obs) >= 3 and len(client.goals) >= 3, proc)
        assert len(client.obs) >= 3 and len(client.goals) >= 3
        assert all(np.array_equal(o, first) for o in client.obs) and all(np.array_equal(g, goal) for g in client.goals)
        client.actions = [[1.0, 0.0]] * 2
        client.action_pub.publish(Float32MultiArray(data=[1.0, 0.0]))  # the answer, at last
        client.spin_until(lambda: any(not np.array_equal(o, first) for o in client.obs), proc)
        assert any(not np.array_equal(o, first) for o in client.obs)  # the episode moved on
    finally:
        client.close()


def test_use_sim_time_starts_and_steps(ros_env, procs):
    """Its timers run on a steady clock: with use_sim_time it still starts (it publishes /clock itself)."""
    client = Client([[0.5, 0.5]] * 3)
    try:
        proc = start_sim(ros_env, task_id=1, episodes=1, max_steps=3, use_sim_time="true")
        procs.append(proc)
        client.spin_until(lambda: proc.poll() is not None, proc)
        out, err = proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0, err
    assert "episode 1/1 task 1: failure after 3 steps" in out
    assert len(client.obs) == 3 and client.clock == [i * 100_000_000 for i in range(4)]


def test_namespace_and_odometry(ros_env, procs):
    client = Client([[1.0, -0.5]] * 3, ns="/robot1")
    try:
        proc = start_sim(ros_env, "-r", "__ns:=/robot1", task_id=1, episodes=1, max_steps=3)
        procs.append(proc)
        client.spin_until(lambda: proc.poll() is not None, proc)
        proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0 and len(client.obs) == 3
    assert len(client.odom) == len(client.poses) == 4  # at the reset and after every step
    assert [d.name for d in client.diag] == ["/robot1/sim_node: episode"]
    dt = 0.1
    for k, (odom, pose) in enumerate(zip(client.odom, client.poses)):
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
        assert odom.header.stamp == pose.header.stamp
        assert odom.pose.pose == pose.pose  # the simulation's pose is exact: odom == map here
        p = pose.pose.position
        if k == 0:
            want = (0.0, 0.0)  # an episode starts at rest
        else:
            q = client.poses[k - 1].pose.position
            want = ((p.x - q.x) / dt, (p.y - q.y) / dt)  # m/s; pointmaze never turns, so body = world axes
        v = odom.twist.twist.linear
        np.testing.assert_allclose([v.x, v.y, v.z], [*want, 0.0], atol=1e-9)
    assert client.odom[-1].twist.twist.linear.x > 0 > client.odom[-1].twist.twist.linear.y  # (1, -0.5) pushes


def test_the_arm_publishes_joints_gripper_and_cubes_and_its_clock_under_the_namespace(ros_env, procs):
    """A fixed arm has no odometry: joint_states, the gripper on sim/pose, each cube's pose. clock_topic:=clock
    puts sim time under the namespace, so two simulations side by side do not share /clock."""
    from sensor_msgs.msg import JointState

    arm, actions = "cube-single-play-v0", [[0.5, -0.5, -0.3, 0.2, 1.0]] * 3
    sim = Simulation(arm)
    sim.reset(1, seed=episode_seed(SEED, 1, 0))
    want = [(sim.joint_state(), sim.cube_poses()[0], sim.agent_pose())]
    for a in actions:
        sim.step(a)
        want.append((sim.joint_state(), sim.cube_poses()[0], sim.agent_pose()))
    client = Client(actions, ns="/robot1")
    joints: list[JointState] = []
    cubes: list[PoseStamped] = []
    clock: list[int] = []
    client.node.create_subscription(JointState, "/robot1/joint_states", joints.append, RELIABLE)
    client.node.create_subscription(PoseStamped, "/robot1/sim/cube_0/pose", cubes.append, RELIABLE)
    client.node.create_subscription(Clock, "/robot1/clock", lambda m: clock.append(Time.from_msg(m.clock).nanoseconds),
                                    RELIABLE)
    try:
        proc = start_sim(ros_env, "-r", "__ns:=/robot1", env=arm, task_id=1, episodes=1, max_steps=3,
                         clock_topic="clock")
        procs.append(proc)
        client.spin_until(lambda: proc.poll() is not None, proc)
        _, err = proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0, err
    assert (len(joints), len(cubes), len(client.poses), len(client.obs)) == (4, 4, 4, 3)  # the reset and 3 steps
    assert client.odom == [] and client.clock == []  # no sim/odom for an arm, nothing on the global /clock
    assert clock == [round(i * sim.dt * 1e9) for i in range(4)]
    for (names_pos_vel, cube, gripper), js, cube_msg, pose in zip(want, joints, cubes, client.poses, strict=True):
        names, positions, velocities = names_pos_vel
        assert list(js.name) == names and js.header.stamp == pose.header.stamp == cube_msg.header.stamp
        np.testing.assert_allclose(js.position, positions, atol=1e-9)
        np.testing.assert_allclose(js.velocity, velocities, atol=1e-9)
        for msg, (p, q) in ((cube_msg, cube), (pose, gripper)):
            assert msg.header.frame_id == "map"
            got = msg.pose
            np.testing.assert_allclose([got.position.x, got.position.y, got.position.z], p, atol=1e-9)
            np.testing.assert_allclose([got.orientation.x, got.orientation.y, got.orientation.z, got.orientation.w],
                                       q, atol=1e-9)
    assert not np.allclose(joints[0].position, joints[-1].position)  # the arm moved


def test_help_and_unknown_parameters(ros_env):
    from sim_bridge.sim_node import PARAMETERS

    done = subprocess.run([SIM_NODE, "--help"], env=ros_env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.startswith("usage: ros2 run coghp_ros sim_node")
    assert all(name in done.stdout for name in (*PARAMETERS, "sim/odom", "coghp/observation", "/clock"))
    done = subprocess.run([SIM_NODE, "--ros-args", "-p", "episode:=1", "-p", "mode:=bogus"], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "ignoring unknown parameter(s) episode: sim_node --help lists its parameters" in done.stderr
    assert "sim_node: error: mode 'bogus' is not one of: lockstep, realtime" in done.stderr
