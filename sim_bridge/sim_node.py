"""`ros2 run coghp_ros sim_node`: an OGBench (MuJoCo) simulation behind ROS topics.

Publishes `coghp/observation`, `coghp/goal` (latched, at each reset), `sim/pose`, `sim/odom`
(mazes), `joint_states` and `sim/cube_<i>/pose` (the arm), `sim/success`, `/tf` (map -> odom ->
base_link, and base_link -> gripper for the arm, where tf2_msgs is installed), `/clock` (sim time;
`clock_topic`) and episode results on `/diagnostics`; applies actions from `coghp/action`; records `coghp/subgoals` to
Rerun; `~/reset` restarts the current episode. Relative names follow the node's namespace.
Its own timers run on a steady clock, so it starts and watches with `use_sim_time` too.

lockstep mode: one step per received action, one observation per step, so a run is deterministic
given the seed and a deterministic policy. The episode's goal is published `goal_delay` seconds
before its first observation so the policy holds the new goal before it acts, and the terminal
observation is not published (an answer to it would land in the next episode).
If no action comes within `action_timeout`, the goal and the pending observation are sent again
(a restarted or re-activated policy missed them). A policy in timer mode with `use_sim_time` never
acts here: the clock only moves when the simulation steps, so lockstep needs event mode.
realtime mode: a wall-clock timer steps at the env's control rate with the newest action, or the
zero action once the newest is older than `action_timeout`.

The first episode starts once a policy is connected (an action publisher and an observation
subscriber). Subgoal chains are recorded against the state their action answered, matched by the
policy's source timestamps (a chain is published right after its action). Episode lines and a
summary go to stdout; the simulation itself is `Simulation`.
"""
from __future__ import annotations

import sys
import time
import warnings

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float32MultiArray
from std_srvs.srv import Trigger

from coghp_core.errors import CoGHPError
from coghp_ros import interfaces as io
from coghp_ros.interfaces import GOAL_QOS, STREAM_QOS
from coghp_ros.messages import STATE_DIM_LABEL, InvalidMessage, subgoals_from_msg, vector_to_msg
from coghp_ros.params import StopSignals, descriptor, start_rclpy, unknown_overrides
from sim_bridge.chains import ChainMatcher, Match
from sim_bridge.episodes import EpisodeResult, EpisodeSchedule, summary_line
from sim_bridge.odometry import arm_transforms, body_twist, odometry_msg, transforms
from sim_bridge.sim import Simulation, StepResult

try:  # on a ROS install; not on PyPI, so the pip-only venv has odometry but no /tf
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None

NODE_NAME = "sim_node"
MODES = ("lockstep", "realtime")
CHAIN_GRACE_S = 0.1  # recording in lockstep: wait between episodes for the last subgoal chains

TOPICS = (
    ("pub", io.OBSERVATION, "std_msgs/Float32MultiArray"),
    ("pub", io.GOAL, "std_msgs/Float32MultiArray (transient-local)"),
    ("pub", io.SIM_POSE, "geometry_msgs/PoseStamped"),
    ("pub", io.SIM_ODOM, "nav_msgs/Odometry (mazes)"),
    ("pub", io.JOINT_STATES, "sensor_msgs/JointState (the arm)"),
    ("pub", io.SIM_CUBE_POSE.format(index="<i>"), "geometry_msgs/PoseStamped (the arm: each cube)"),
    ("pub", io.SIM_SUCCESS, "std_msgs/Bool"),
    ("pub", io.TF, "tf2_msgs/TFMessage (where tf2_msgs is installed)"),
    ("pub", io.CLOCK, "rosgraph_msgs/Clock (on clock_topic)"),
    ("pub", io.DIAGNOSTICS, "diagnostic_msgs/DiagnosticArray"),
    ("sub", io.ACTION, "std_msgs/Float32MultiArray"),
    ("sub", io.SUBGOALS, "std_msgs/Float32MultiArray (with rrd_path)"),
    ("srv", "~/reset", "std_srvs/Trigger"),
)


PARAMETERS: dict[str, tuple[object, ParameterDescriptor]] = {
    "env": ("pointmaze-medium-navigate-v0", descriptor(
        "OGBench dataset name of the environment: pointmaze-{medium,large,giant}-*, antmaze-*, cube-*",
        ParameterType.PARAMETER_STRING)),
    "task_id": (1, descriptor(
        "1..5: OGBench evaluation task; 0: a random start and goal; -1: every evaluation task in turn "
        "(`episodes` each, task by task, as OGBench evaluates)", ParameterType.PARAMETER_INTEGER,
        int_range=(-1, 5))),
    "mode": ("lockstep", descriptor(
        "lockstep: one step per received action (deterministic); realtime: step at the env's control "
        "rate with the newest action", ParameterType.PARAMETER_STRING, constraints="one of: lockstep, realtime")),
    "seed": (0, descriptor(
        "base seed: episode k (from 0) of task t is seeded with seed + 1000·t + k, as `coghp eval` seeds "
        "its episodes; ~/reset replays the current episode's seed", ParameterType.PARAMETER_INTEGER)),
    "episodes": (0, descriptor(
        "episodes to run (per task when task_id is -1), then exit; 0 = run until stopped",
        ParameterType.PARAMETER_INTEGER, int_range=(0, 1_000_000))),
    "max_steps": (0, descriptor(
        "end each episode after at most this many steps, up to the env's registered limit (quick smoke "
        "runs); 0 = that limit", ParameterType.PARAMETER_INTEGER, int_range=(0, 1_000_000))),
    "publish_goal": (True, descriptor(
        "publish the episode's goal state on /coghp/goal at each reset", ParameterType.PARAMETER_BOOL)),
    "rrd_path": ("", descriptor(
        "Rerun recording (.rrd) of the run: scene, path, goal, subgoal chains, actions; empty = off",
        ParameterType.PARAMETER_STRING)),
    "camera_every": (0, descriptor(
        "with rrd_path: record MuJoCo's offscreen camera image every this many steps (and at each episode "
        "start); 0 = off. A 240 x 240 frame costs 0.3-0.6 s of software rendering on a 2-core CPU",
        ParameterType.PARAMETER_INTEGER, int_range=(0, 1_000_000))),
    "camera_width": (240, descriptor("camera image width in pixels", ParameterType.PARAMETER_INTEGER,
                                     int_range=(1, 2048))),
    "camera_height": (240, descriptor("camera image height in pixels", ParameterType.PARAMETER_INTEGER,
                                      int_range=(1, 2048))),
    "action_timeout": (0.5, descriptor(
        "realtime: seconds after which the newest action is stale and the zero action is applied; "
        "lockstep: seconds of waiting for an action before the goal and observation are sent again "
        "(keep it above the policy's slowest answer)", ParameterType.PARAMETER_DOUBLE,
        float_range=(0.001, 3600.0))),
    "goal_delay": (0.05, descriptor(
        "lockstep with publish_goal: seconds between an episode's goal and its first observation",
        ParameterType.PARAMETER_DOUBLE, float_range=(0.0, 10.0))),
    "frame_id": ("map", descriptor("fixed frame: of sim/pose, and the parent of odom on /tf",
                                   ParameterType.PARAMETER_STRING)),
    "odom_frame_id": ("odom", descriptor("odometry frame (REP-105): sim/odom's frame; identical to frame_id "
                                         "in simulation", ParameterType.PARAMETER_STRING)),
    "base_frame_id": ("base_link", descriptor("the agent's body frame: sim/odom's child frame (the arm's "
                                              "mount)", ParameterType.PARAMETER_STRING)),
    "gripper_frame_id": ("gripper", descriptor("the arm: its gripper's frame, a child of base_frame_id on /tf",
                                               ParameterType.PARAMETER_STRING)),
    "clock_topic": (io.CLOCK, descriptor(
        "where sim time goes; two simulations side by side: a relative `clock`, so each namespace has its own "
        "(then remap each of its nodes' /clock onto it: -r /clock:=clock)", ParameterType.PARAMETER_STRING)),
}


class SimNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, default, desc)
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        unknown = unknown_overrides(self, PARAMETERS)
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameter(s) {', '.join(unknown)}: "
                                      f"{NODE_NAME} --help lists its parameters")
        if not all(p[k] for k in ("frame_id", "odom_frame_id", "base_frame_id", "gripper_frame_id", "clock_topic")):
            raise CoGHPError("frame_id, odom_frame_id, base_frame_id, gripper_frame_id and clock_topic must not be "
                             "empty")
        if p["mode"] not in MODES:
            raise CoGHPError(f"mode '{p['mode']}' is not one of: {', '.join(MODES)}")
        self.mode: str = p["mode"]
        self.publish_goal: bool = p["publish_goal"]
        self.action_timeout: float = p["action_timeout"]
        self.goal_delay: float = p["goal_delay"]
        self.frame_id: str = p["frame_id"]
        self.odom_frame_id: str = p["odom_frame_id"]
        self.base_frame_id: str = p["base_frame_id"]
        self.gripper_frame_id: str = p["gripper_frame_id"]
        self._last_pose: tuple[np.ndarray, np.ndarray] | None = None  # for odometry's finite differences
        self.camera_every: int = p["camera_every"] if p["rrd_path"] else 0
        camera = (p["camera_width"], p["camera_height"]) if self.camera_every else (0, 0)
        self.sim = Simulation(p["env"], max_steps=p["max_steps"], camera=camera)
        self.schedule = EpisodeSchedule(p["task_id"], p["episodes"], self.sim.num_tasks, seed=p["seed"])
        self.recorder = None
        if p["rrd_path"]:
            from coghp_ros.rerun_log import RunRecorder  # rerun-sdk only when recording

            self.recorder = RunRecorder(p["rrd_path"], env_name=p["env"], scene=self.sim.scene(),
                                        action_names=self.sim.action_names(), camera=bool(self.camera_every))
        self.total_episodes = self.schedule.total  # 0 = unbounded
        self._dt_ns = round(self.sim.dt * 1e9)

        self.results: list[EpisodeResult] = []
        self.episode = 0
        self.total_steps = 0
        self.finished = False
        self._started = False
        self._awaiting_action = False  # lockstep: an observation is out and its action is due
        self._chains = ChainMatcher()  # subgoal chains to the states their actions answered
        self._latest_action: tuple[np.ndarray, float] | None = None  # realtime: (data, wall time)
        self._obs_timer = None
        self._obs_sent_at = 0.0

        self.obs_pub = self.create_publisher(Float32MultiArray, io.OBSERVATION, STREAM_QOS)
        self.goal_pub = self.create_publisher(Float32MultiArray, io.GOAL, GOAL_QOS)
        self.success_pub = self.create_publisher(Bool, io.SIM_SUCCESS, STREAM_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, io.SIM_POSE, STREAM_QOS)
        self.arm = not self.sim.is_maze
        if self.arm:  # a fixed arm has no odometry: its joints, its gripper on /tf, the cubes it moves
            self.odom_pub = None
            self.joint_pub = self.create_publisher(JointState, io.JOINT_STATES, STREAM_QOS)
            self.cube_pubs = [self.create_publisher(PoseStamped, io.SIM_CUBE_POSE.format(index=i), STREAM_QOS)
                              for i in range(len(self.sim.cube_poses()))]
        else:
            self.odom_pub = self.create_publisher(Odometry, io.SIM_ODOM, STREAM_QOS)
        self.tf_pub = self.create_publisher(TFMessage, io.TF, STREAM_QOS) if TFMessage else None
        self.clock_pub = self.create_publisher(Clock, p["clock_topic"], STREAM_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, io.DIAGNOSTICS, STREAM_QOS)
        self.action_sub = self.create_subscription(Float32MultiArray, io.ACTION, self._on_action, STREAM_QOS)
        if self.recorder:  # the policy publishes its chains only while someone listens
            self.create_subscription(Float32MultiArray, io.SUBGOALS, self._on_subgoals, STREAM_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        # Wall-clock timers on a steady clock: with use_sim_time the node clock follows /clock, which
        # this node publishes only once it steps, so sim-time timers would never fire.
        self._steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._wait_timer = self.create_timer(0.05, self._on_wait_for_policy, clock=self._steady)
        if self.mode == "realtime":
            self.create_timer(self.sim.dt, self._on_realtime_tick, clock=self._steady)
        else:
            self.create_timer(max(self.action_timeout / 2, 0.01), self._on_lockstep_watch, clock=self._steady)
        if self.tf_pub is None:
            self.get_logger().info("tf2_msgs is not installed: no /tf (sim/odom carries the same pose)")
        self.get_logger().info(
            f"{p['env']}: {self.mode} mode, dt {self.sim.dt:g} s, step limit {self.sim.max_episode_steps}, "
            f"action {self.sim.action_dim}, observation {self.sim.obs_dim}; waiting for a policy")

    # --- episode flow -----------------------------------------------------------------------
    def _policy_connected(self) -> bool:
        return (self.obs_pub.get_subscription_count() > 0 and self.action_sub.get_publisher_count() > 0
                and (not self.publish_goal or self.goal_pub.get_subscription_count() > 0))

    def _start_episode(self) -> None:
        self._cancel_obs_timer()
        self._awaiting_action = False
        self._latest_action = None
        self._record(self._chains.end_episode())  # the closing episode's chains, before its goal is replaced
        planned = self.schedule.episode(self.episode)
        _, goal = self.sim.reset(planned.task_id, seed=planned.seed)
        if self.recorder:
            self.recorder.start_episode(self.episode + 1, planned.task_id, goal)
            if self.camera_every:
                self.recorder.log_image(self.sim.render())
        if self.publish_goal:
            self.goal_pub.publish(vector_to_msg(goal, "goal"))
        self._publish_state(success=False)
        if self.mode == "lockstep" and self.publish_goal and self.goal_delay > 0:
            self._obs_timer = self.create_timer(self.goal_delay, self._send_first_observation, clock=self._steady)
        else:
            self._send_observation()

    def _send_first_observation(self) -> None:
        self._cancel_obs_timer()
        self._send_observation()

    def _send_observation(self) -> None:
        self.obs_pub.publish(vector_to_msg(self.sim.observation, STATE_DIM_LABEL))
        self._awaiting_action = self.mode == "lockstep"
        self._obs_sent_at = time.monotonic()

    def _advance(self, data) -> None:
        """One simulation step with `data` as the action; then publish, or close the episode."""
        r = self.sim.step(data)
        self.total_steps += 1
        if r.rejected:
            self._report_rejected(r.rejected)
        self._publish_state(success=r.success)
        if self.recorder:
            self.recorder.log_step(self.total_steps, self.sim.agent_pose()[0], r.action, r.observation)
            if self.camera_every and self.total_steps % self.camera_every == 0:
                self.recorder.log_image(self.sim.render())
        if r.done:
            self._finish_episode(r)
        else:
            self._send_observation()

    def _record(self, matches: list[Match]) -> None:
        for m in matches:
            self.recorder.log_subgoals(m.chain, m.state, step=m.step)

    def _finish_episode(self, r: StepResult) -> None:
        self._awaiting_action = False
        result = EpisodeResult(self.episode, self.sim.task_id, r.success, r.step)
        self.results.append(result)
        of = f"/{self.total_episodes}" if self.total_episodes else ""
        print(f"episode {self.episode + 1}{of} task {result.task_id}: "
              f"{'success' if r.success else 'failure'} after {r.step} steps", flush=True)
        self._publish_diagnostic(
            DiagnosticStatus.OK if r.success else DiagnosticStatus.WARN, "episode",
            f"episode {self.episode + 1} {'succeeded' if r.success else 'failed'} after {r.step} steps",
            episode=self.episode + 1, task_id=result.task_id, success=str(r.success).lower(), steps=r.step,
            succeeded=sum(x.success for x in self.results), finished=len(self.results))
        if self.recorder:
            self.recorder.end_episode(r.success, r.step)
        self.episode += 1
        if self.schedule.finished(self.episode):
            self.finished = True
        elif self.recorder and self.mode == "lockstep":
            # The policy publishes a chain just after its action, on another topic: give the closing
            # episode's last chains time to arrive before _start_episode settles them (later ones drop).
            self._obs_timer = self.create_timer(CHAIN_GRACE_S, self._start_episode, clock=self._steady)
        else:
            self._start_episode()

    # --- publishing -------------------------------------------------------------------------
    def _publish_state(self, success: bool) -> None:
        stamp_ns = self.total_steps * self._dt_ns
        stamp = Time(nanoseconds=stamp_ns).to_msg()
        self.clock_pub.publish(Clock(clock=stamp))
        now = self.sim.agent_pose()
        self.pose_pub.publish(self._pose_msg(stamp, now))
        if self.arm:
            self._publish_arm(stamp, now)
        else:
            self._publish_odometry(stamp, now)
        self.success_pub.publish(Bool(data=bool(success)))

    def _pose_msg(self, stamp, pose: tuple[np.ndarray, np.ndarray]) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = stamp, self.frame_id
        (position, quat), p, o = pose, msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(v) for v in position)
        o.x, o.y, o.z, o.w = (float(v) for v in quat)
        return msg

    def _publish_odometry(self, stamp, now: tuple[np.ndarray, np.ndarray]) -> None:
        fresh = self.sim.episode_step == 0 or self._last_pose is None  # an episode starts at rest
        twist = (np.zeros(3), np.zeros(3)) if fresh else body_twist(self._last_pose, now, self.sim.dt)
        self._last_pose = now
        self.odom_pub.publish(odometry_msg(stamp, now, twist, self.odom_frame_id, self.base_frame_id))
        if self.tf_pub is not None:
            self.tf_pub.publish(TFMessage(transforms=transforms(stamp, now, self.frame_id, self.odom_frame_id,
                                                                self.base_frame_id)))

    def _publish_arm(self, stamp, gripper: tuple[np.ndarray, np.ndarray]) -> None:
        names, positions, velocities = self.sim.joint_state()
        joints = JointState(name=names, position=positions.tolist(), velocity=velocities.tolist())
        joints.header.stamp = stamp
        self.joint_pub.publish(joints)
        for pub, cube in zip(self.cube_pubs, self.sim.cube_poses(), strict=True):
            pub.publish(self._pose_msg(stamp, cube))
        if self.tf_pub is not None:
            self.tf_pub.publish(TFMessage(transforms=arm_transforms(
                stamp, self.sim.base_pose(), gripper, self.frame_id, self.odom_frame_id, self.base_frame_id,
                self.gripper_frame_id)))

    def _publish_diagnostic(self, level: bytes, what: str, message: str, **values) -> None:
        status = DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name()}: {what}", message=message,
                                  hardware_id=self.sim.env_name,
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _report_rejected(self, reason: str) -> None:
        text = f"action rejected at episode step {self.sim.episode_step}: {reason}; zero action applied"
        self.get_logger().error(text, throttle_duration_sec=1.0)
        self._publish_diagnostic(DiagnosticStatus.ERROR, "action", text, episode=self.episode + 1,
                                 step=self.sim.episode_step)
        if self.recorder:
            self.recorder.log_event(text, level="ERROR")

    def _cancel_obs_timer(self) -> None:
        if self._obs_timer is not None:
            self.destroy_timer(self._obs_timer)
            self._obs_timer = None

    # --- callbacks --------------------------------------------------------------------------
    def _on_wait_for_policy(self) -> None:
        if self._policy_connected():
            self.destroy_timer(self._wait_timer)
            self._started = True
            self.get_logger().info("policy connected; starting")
            self._start_episode()

    def _on_action(self, msg: Float32MultiArray, info: dict) -> None:
        if self.finished or not self._started:
            return
        if self.recorder and (self.mode == "realtime" or self._awaiting_action):
            self._record(self._chains.action(info["source_timestamp"], self.sim.observation, self.total_steps))
        if self.mode == "realtime":
            self._latest_action = (np.asarray(msg.data, dtype=np.float64), time.monotonic())
        elif self._awaiting_action:
            self._awaiting_action = False
            self._advance(msg.data)
        else:
            self.get_logger().warning("lockstep: action without a pending observation ignored",
                                      throttle_duration_sec=1.0)

    def _on_realtime_tick(self) -> None:
        if self.finished or not self._started:
            return
        fresh = self._latest_action is not None and time.monotonic() - self._latest_action[1] <= self.action_timeout
        self._advance(self._latest_action[0] if fresh else np.zeros(self.sim.action_dim))

    def _on_lockstep_watch(self) -> None:
        if self._awaiting_action and time.monotonic() - self._obs_sent_at > self.action_timeout:
            self.get_logger().warning(
                f"lockstep: no action for step {self.sim.episode_step + 1} within {self.action_timeout:g} s; "
                "sending the goal and the observation again", throttle_duration_sec=5.0)
            if self.publish_goal:
                self.goal_pub.publish(vector_to_msg(self.sim.goal, "goal"))
            self._send_observation()

    def _on_subgoals(self, msg: Float32MultiArray, info: dict) -> None:
        if not self._started:
            return
        try:
            chain = subgoals_from_msg(msg)
        except InvalidMessage as exc:
            self.get_logger().warning(f"subgoals rejected: {exc}", throttle_duration_sec=1.0)
            return
        if chain.shape[1] != self.sim.obs_dim or not np.all(np.isfinite(chain)):
            self.get_logger().warning(f"subgoals rejected: rows of {chain.shape[1]} values, expected "
                                      f"{self.sim.obs_dim} finite", throttle_duration_sec=1.0)
            return
        self._record(self._chains.chain(info["source_timestamp"], chain))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._started or self.finished:
            response.success = False
            response.message = "finished" if self.finished else "not started: waiting for a policy"
            return response
        if self.recorder:
            self.recorder.log_event(f"episode {self.episode + 1} reset by ~/reset at step {self.sim.episode_step}",
                                    level="INFO")
        self._start_episode()
        response.success = True
        response.message = f"episode {self.episode + 1} restarted (task {self.sim.task_id})"
        return response

    def close(self) -> None:
        if self.recorder:
            self._record(self._chains.end_episode())
            self.recorder.close()
            self.recorder = None


def main(args: list[str] | None = None) -> int:
    # Headless: MuJoCo's GLFW probe and gymnasium's float32 casts warn on every start; neither matters here.
    warnings.filterwarnings("ignore", module=r"glfw|gymnasium(\..*)?")
    code = start_rclpy(NODE_NAME, __doc__, TOPICS, PARAMETERS, args)
    if code is not None:
        return code
    signals = StopSignals()
    node: SimNode | None = None
    code = 0
    try:
        node = SimNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        signals.spinning()
        while not node.finished and not signals.requested:
            executor.spin_once(timeout_sec=0.1)
        for _ in range(4):  # take what is already queued (the last subgoal chains) before closing
            executor.spin_once(timeout_sec=0.05)
    except (CoGHPError, ParameterException, OSError) as exc:  # OSError: e.g. an unwritable rrd_path
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            print(summary_line(node.results), flush=True)
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
