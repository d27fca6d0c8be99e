"""`ros2 run coghp_ros policy_node`: an exported CoGHP policy served as a ROS 2 controller.

A managed (lifecycle) node: `configure` loads the policy, `activate` subscribes and starts acting,
`deactivate` stops. With `autostart` (default) it walks itself to active, so `ros2 run` alone works.
All checking and deciding happens in `Controller`; this file only moves messages.
"""
from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import Float32MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from coghp_core.errors import CoGHPError
from coghp_ros.controller import Controller
from coghp_ros.markers import clear_markers, subgoal_markers
from coghp_ros.messages import InvalidMessage, action_to_msg, subgoals_to_msg
from coghp_ros.node_rerun import MODES as RERUN_MODES
from coghp_ros.node_rerun import NodeRecorder, make_recorder
from coghp_ros.params import descriptor

if TYPE_CHECKING:
    from coghp_core.runtime import PolicyOutput

NODE_NAME = "policy_node"
CONTROL_MODES = ("event", "timer")

# Event mode answers every observation, so none may be dropped on the way in or out: reliable with
# room for a burst. Volatile durability keeps it compatible with any reliable publisher.
STREAM_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Goals: `ros2 topic pub` and RViz's goal tool publish reliable/volatile; only the newest matters.
GOAL_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
DEFAULT_QOS = 10


# name -> (default, descriptor). Read-only where a change would need a reload or new timers.
PARAMETERS: dict[str, tuple[object, ParameterDescriptor]] = {
    "policy_path": ("", descriptor(
        "exported policy directory or file (`coghp export RUN --out DIR`); required",
        ParameterType.PARAMETER_STRING)),
    "autostart": (True, descriptor(
        "configure and activate at start, so `ros2 run` alone serves actions; false: wait for "
        "lifecycle transitions", ParameterType.PARAMETER_BOOL)),
    "control_mode": ("event", descriptor(
        "event: one action per observation; timer: act at rate_hz on the newest observation",
        ParameterType.PARAMETER_STRING, constraints="one of: event, timer")),
    "rate_hz": (50.0, descriptor(
        "timer mode: actions per second", ParameterType.PARAMETER_DOUBLE, float_range=(0.1, 1000.0))),
    "observation_timeout": (0.5, descriptor(
        "timer mode: seconds after which the newest observation is stale and no action is sent; 0 = never",
        ParameterType.PARAMETER_DOUBLE, read_only=False, float_range=(0.0, 3600.0))),
    "temperature": (0.0, descriptor(
        "action sampling temperature; 0 = deterministic (the Gaussian means)",
        ParameterType.PARAMETER_DOUBLE, read_only=False, float_range=(0.0, 10.0))),
    "num_threads": (1, descriptor(
        "CPU threads for inference", ParameterType.PARAMETER_INTEGER, int_range=(1, 256))),
    "frame_id": ("map", descriptor(
        "frame of the subgoal markers and of goal_pose messages", ParameterType.PARAMETER_STRING,
        read_only=False)),
    "rerun_mode": ("off", descriptor(
        "Rerun logging of position, goal and subgoal chain: off; save (to rerun_path); spawn (start "
        "a viewer and stream to it); connect (stream to a viewer running at Rerun's default address)",
        ParameterType.PARAMETER_STRING, constraints="one of: " + ", ".join(RERUN_MODES))),
    "rerun_path": ("policy_node.rrd", descriptor(
        "rerun_mode save: the .rrd file to write", ParameterType.PARAMETER_STRING)),
}


class ConfigurationError(CoGHPError):
    """A parameter value the node cannot start with."""


class PolicyNode(LifecycleNode):
    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, default, desc)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.controller: Controller | None = None
        self.config_error: str | None = None
        self._active = False
        self._frame_id = self._param("frame_id")
        self._inputs: list[Subscription] = []
        self._act_timer: Timer | None = None
        self._action_pub = self._subgoal_pub = self._marker_pub = None
        self._recorder: NodeRecorder | None = None
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DEFAULT_QOS)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/set_enabled", self._on_set_enabled)

    def _param(self, name: str):
        return self.get_parameter(name).value

    # --- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            controller = self._load_controller()
            self._recorder = make_recorder(self._param("rerun_mode"), self._param("rerun_path"),
                                           controller.meta.env_name)
        except CoGHPError as exc:
            return self._configure_failed(str(exc))
        except Exception as exc:  # noqa: BLE001 - rclpy swallows it silently; say what went wrong, in one line
            return self._configure_failed(f"cannot load policy: {type(exc).__name__}: {exc}")
        self.controller, self.config_error = controller, None
        self._action_pub = self.create_lifecycle_publisher(Float32MultiArray, "/coghp/action", STREAM_QOS)
        self._subgoal_pub = self.create_lifecycle_publisher(Float32MultiArray, "/coghp/subgoals", STREAM_QOS)
        self._marker_pub = self.create_lifecycle_publisher(MarkerArray, "/coghp/subgoal_markers", DEFAULT_QOS)
        m = self.controller.meta
        self.get_logger().info(
            f"loaded {m.env_name} policy: observation {m.obs_dim}, goal {m.goal_dim}, action {m.action_dim}, "
            f"{m.num_subgoals} subgoal(s); {self._param('control_mode')} mode")
        return TransitionCallbackReturn.SUCCESS

    def _configure_failed(self, reason: str) -> TransitionCallbackReturn:
        self.config_error = reason
        self.get_logger().error(reason)
        return TransitionCallbackReturn.FAILURE

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._inputs = [
            self.create_subscription(Float32MultiArray, "/coghp/observation", self._on_observation, STREAM_QOS),
            self.create_subscription(Float32MultiArray, "/coghp/goal", self._on_goal, GOAL_QOS),
            self.create_subscription(PoseStamped, "/coghp/goal_pose", self._on_goal_pose, GOAL_QOS),
        ]
        if not self.controller.event_mode:
            self._act_timer = self.create_timer(1.0 / self._param("rate_hz"), self._on_timer)
        self._active = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._drop_inputs()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._drop_inputs()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _load_controller(self) -> Controller:
        mode = self._param("control_mode")
        if mode not in CONTROL_MODES:
            raise ConfigurationError(f"control_mode '{mode}' is not one of: {', '.join(CONTROL_MODES)}")
        path = self._param("policy_path")
        if not path:
            raise ConfigurationError(
                "policy_path is required: --ros-args -p policy_path:=/path/to/exported/policy")
        from coghp_core.runtime import Policy  # imports torch: only once there is a policy to load

        policy = Policy.load(path, num_threads=self._param("num_threads"))
        return Controller(policy, event_mode=mode == "event", temperature=self._param("temperature"),
                          observation_timeout=self._param("observation_timeout"))

    def _drop_inputs(self) -> None:
        for sub in self._inputs:
            self.destroy_subscription(sub)
        self._inputs = []
        if self._act_timer is not None:
            self.destroy_timer(self._act_timer)
            self._act_timer = None

    def _release(self) -> None:
        for pub in (self._action_pub, self._subgoal_pub, self._marker_pub):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self._action_pub = self._subgoal_pub = self._marker_pub = None
        self.controller = None
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None

    # --- callbacks --------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_observation(self, msg: Float32MultiArray) -> None:
        try:
            out = self.controller.observe(msg.data, self._now())
        except InvalidMessage as exc:
            self._log_rejected(exc)
            return
        if out is not None:
            self._publish(out)

    def _on_goal(self, msg: Float32MultiArray) -> None:
        try:
            self.controller.set_goal(msg.data)
        except InvalidMessage as exc:
            self._log_rejected(exc)

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        try:
            self.controller.set_goal_pose(msg, self._frame_id)
        except InvalidMessage as exc:
            self._log_rejected(exc)

    def _on_timer(self) -> None:
        out = self.controller.act_on_latest(self._now())
        if out is not None:
            self._publish(out)

    def _publish(self, out: PolicyOutput) -> None:
        # The action first: it is what a robot waits for; the rest is for people watching.
        self._action_pub.publish(action_to_msg(out.action))
        if self._subgoal_pub.get_subscription_count():
            self._subgoal_pub.publish(subgoals_to_msg(out.subgoals))
        c = self.controller
        if self._marker_pub.get_subscription_count():
            self._marker_pub.publish(subgoal_markers(c.observation, out.subgoals, c.goal, c.meta.xy_indices,
                                                     self._frame_id, self.get_clock().now().to_msg(),
                                                     env_name=c.meta.env_name))
        if self._recorder is not None:
            self._recorder.log(c.observation, c.goal, out.action, out.subgoals)

    def _log_rejected(self, exc: InvalidMessage) -> None:
        self.get_logger().warning(f"rejected: {exc}", throttle_duration_sec=1.0)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.controller is None:
            response.success, response.message = False, "not configured: no policy loaded"
            return response
        self.controller.reset()
        if self._recorder is not None:
            self._recorder.reset()
        self._marker_pub.publish(clear_markers(self._frame_id, self.get_clock().now().to_msg()))
        response.success, response.message = True, "goal and observation cleared; waiting for goal"
        return response

    def _on_set_enabled(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if self.controller is None:
            response.success, response.message = False, "not configured: no policy loaded"
            return response
        self.controller.enabled = request.data
        response.success = True
        response.message = "actions enabled" if request.data else "actions disabled"
        return response

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == "frame_id":
                self._frame_id = p.value
            elif self.controller is not None and p.name in ("temperature", "observation_timeout"):
                setattr(self.controller, p.name, p.value)

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(name=f"{self.get_name()}: policy", hardware_id=self._param("policy_path"))
        if self.controller is None:
            status.level = DiagnosticStatus.ERROR if self.config_error else DiagnosticStatus.WARN
            status.message = self.config_error or "unconfigured: no policy loaded"
        else:
            report = self.controller.report(self._now(), active=self._active)
            status.level = bytes([int(report.level)])
            status.message = report.message
            status.values = [KeyValue(key=k, value=v) for k, v in report.values]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def destroy_node(self) -> None:
        if self._recorder is not None:  # finish the .rrd even when stopped without a lifecycle shutdown
            self._recorder.close()
            self._recorder = None
        super().destroy_node()

    def start(self) -> bool:
        """Autostart: configure then activate; False if either fails (the reason is logged)."""
        return (self.trigger_configure() == TransitionCallbackReturn.SUCCESS
                and self.trigger_activate() == TransitionCallbackReturn.SUCCESS)


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node: PolicyNode | None = None
    try:
        node = PolicyNode()
        if node.get_parameter("autostart").value and not node.start():
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except ParameterException as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
