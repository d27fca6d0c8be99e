"""`ros2 run coghp_ros policy_node`: an exported CoGHP policy served as a ROS 2 controller.

A managed (lifecycle) node: `configure` loads the policy, `activate` subscribes and starts acting,
`deactivate` stops. With `autostart` (default) it walks itself to active, so `ros2 run` alone works.
All checking and deciding happens in `Controller`; this file only moves messages.

The control path (observation in, action out) does nothing else: the subgoal chain is decoded only
while someone listens (the subgoals topic, the markers, a Rerun recording), markers go out from a
10 Hz timer on the newest output, Rerun logs from a background thread. No callback can end the
process: whatever one raises is reported on /diagnostics and its message is dropped.

`coghp/reach_goal` (coghp_interfaces/action/ReachGoal) gives a goal an end, as Nav2's NavigateToPose
does: feedback per action, a result (reached, failed, timed out, canceled), a cancel that stops the
robot. The judgement and the stop are `Controller`'s; the action server here only carries them.
"""
from __future__ import annotations

import ctypes
import functools
import math
import os
import sys
from typing import TYPE_CHECKING, Callable

import rclpy
from coghp_interfaces.action import ReachGoal
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, QoSProfile
from rclpy.subscription import Subscription
from rclpy.task import Future
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from coghp_core.backends import BACKENDS, acts_at
from coghp_core.errors import CoGHPError
from coghp_ros import interfaces as io
from coghp_ros.controller import ConfigurationError, Controller
from coghp_ros.markers import clear_markers, subgoal_markers
from coghp_ros.messages import (InvalidMessage, action_to_command, action_to_joint_state, action_to_msg,
                                subgoals_to_msg)
from coghp_ros.node_rerun import MODES as RERUN_MODES
from coghp_ros.node_rerun import NodeRecorder, make_recorder
from coghp_ros.params import StopSignals, descriptor, start_rclpy, unknown_overrides
from coghp_ros.reach import Feedback, Outcome, Result
from coghp_ros.world import action_channels

if TYPE_CHECKING:
    import numpy as np

    from coghp_core.runtime import PolicyOutput

NODE_NAME = "policy_node"
CONTROL_MODES = ("event", "timer")
DIAGNOSTICS_PERIOD = 1.0  # seconds, on a steady clock: reports go on while a simulation's clock is paused
VISUALIZATION_PERIOD = 0.1  # markers at 10 Hz from the newest output, off the control path
DEFAULT_QOS = 10
_QOS_FIX = {QoSPolicyKind.RELIABILITY: "reliable", QoSPolicyKind.DURABILITY: "volatile or transient-local"}
# Parameters settable at run time that the controller holds: parameter name -> Controller attribute.
RUNTIME_SETTINGS = {"temperature": "temperature", "command_timeout": "command_timeout",
                    "stop_action": "send_stop", "stop_repeat": "repeat_stop", "action_scale": "action_scale"}

TOPICS = (
    ("sub", io.OBSERVATION, "std_msgs/Float32MultiArray"),
    ("sub", io.GOAL, "std_msgs/Float32MultiArray (volatile and transient-local)"),
    ("sub", io.GOAL_POSE, "geometry_msgs/PoseStamped (volatile and transient-local)"),
    ("pub", io.ACTION, "std_msgs/Float32MultiArray"),
    ("pub", io.ACTION_JOINT_STATE, "sensor_msgs/JointState (the action, named and stamped)"),
    ("pub", io.ACTION_COMMAND, "std_msgs/Float64MultiArray (the action, for forward_command_controller)"),
    ("pub", io.SUBGOALS, "std_msgs/Float32MultiArray"),
    ("pub", io.MARKERS, "visualization_msgs/MarkerArray"),
    ("pub", io.DIAGNOSTICS, "diagnostic_msgs/DiagnosticArray"),
    ("srv", "~/reset", "std_srvs/Trigger"),
    ("srv", "~/set_enabled", "std_srvs/SetBool"),
    ("act", io.REACH_GOAL, "coghp_interfaces/action/ReachGoal"),
)

# name -> (default, descriptor). Read-only where a change would need a reload or new timers.
PARAMETERS: dict[str, tuple[object, ParameterDescriptor]] = {
    "policy_path": ("", descriptor(
        "exported policy directory or file (`coghp export RUN --out DIR`; shipped ones are installed under "
        "share/coghp_ros/policies/); required", ParameterType.PARAMETER_STRING)),
    "autostart": (True, descriptor(
        "configure and activate at start, so `ros2 run` alone serves actions; false: wait for "
        "lifecycle transitions", ParameterType.PARAMETER_BOOL)),
    "control_mode": ("event", descriptor(
        "event: one action per observation; timer: act at rate_hz on the newest observation",
        ParameterType.PARAMETER_STRING, constraints="one of: event, timer")),
    "rate_hz": (50.0, descriptor(
        "timer mode: actions per second; both modes: how often command_timeout is checked and a repeated "
        "stop action sent", ParameterType.PARAMETER_DOUBLE, float_range=(0.1, 1000.0))),
    "command_timeout": (0.5, descriptor(
        "both modes: seconds without a valid observation after which the node stops (one stop action); "
        "0 = never", ParameterType.PARAMETER_DOUBLE, read_only=False, float_range=(0.0, 3600.0))),
    "temperature": (0.0, descriptor(
        "action sampling temperature; 0 = deterministic (the Gaussian means)",
        ParameterType.PARAMETER_DOUBLE, read_only=False, float_range=(0.0, 10.0))),
    "num_threads": (1, descriptor(
        "CPU threads for inference", ParameterType.PARAMETER_INTEGER, int_range=(1, 256))),
    "backend": ("torch", descriptor(
        "inference backend: torch (the reference), onnx (onnxruntime on POLICY_DIR/policy.onnx, made by "
        "coghp export RUN --out DIR --onnx) or onnx-int8 (its int8 twin policy.int8.onnx, --onnx-int8: the "
        "fastest when paced, actions within a few hundredths; evaluate it first); onnx ones at temperature 0 only",
        ParameterType.PARAMETER_STRING)),
    "frame_id": ("map", descriptor(
        "frame of the subgoal markers and of goal_pose messages; not empty", ParameterType.PARAMETER_STRING,
        read_only=False)),
    "stop_action": (True, descriptor(
        "safe stop: whenever it stops acting after having acted (stale or rejected input, refused action, "
        "internal error, deactivate, set_enabled false, reset, shutdown), publish one zero action (clipped "
        "into action_low..action_high)", ParameterType.PARAMETER_BOOL, read_only=False)),
    "stop_repeat": (False, descriptor(
        "with stop_action: keep publishing the stop action at rate_hz while stopped (for drivers that need "
        "a steady command stream); false: once, then silent", ParameterType.PARAMETER_BOOL, read_only=False)),
    "action_scale": (1.0, descriptor(
        "every action is multiplied by this, then clipped into action_low..action_high",
        ParameterType.PARAMETER_DOUBLE, read_only=False, float_range=(0.0, 1.0))),
    "action_low": ([], descriptor(
        "per-channel lower limit of the published action, at or above the export's bounds (wider refuses "
        "configure); empty = the export's", ParameterType.PARAMETER_DOUBLE_ARRAY)),
    "action_high": ([], descriptor(
        "per-channel upper limit of the published action, at or below the export's bounds (wider refuses "
        "configure); empty = the export's", ParameterType.PARAMETER_DOUBLE_ARRAY)),
    "reach_goal_timeout": (120.0, descriptor(
        "reach_goal: seconds (node clock) a request may run before it ends timed out, the robot stopped; read "
        "when a request starts; 0 = no limit", ParameterType.PARAMETER_DOUBLE, read_only=False,
        float_range=(0.0, 86400.0))),
    "rerun_mode": ("off", descriptor(
        "Rerun logging of position, goal and subgoal chain: off; save (to rerun_path); spawn (start "
        "a viewer and stream to it); connect (stream to a viewer running at Rerun's default address)",
        ParameterType.PARAMETER_STRING, constraints="one of: " + ", ".join(RERUN_MODES))),
    "rerun_path": ("policy_node.rrd", descriptor(
        "rerun_mode save: the .rrd file to write", ParameterType.PARAMETER_STRING)),
}


def _callback(method: Callable | None = None, *, control: bool = True) -> Callable:
    """A subscription or timer callback that cannot end the process: a refused message is logged
    (throttled); anything else is reported on /diagnostics as an error, the message dropped and, on
    the `control` path, the robot stopped. Afterwards any stop action that became due is published."""
    if method is None:
        return functools.partial(_callback, control=control)

    @functools.wraps(method)
    def run(self: PolicyNode, *args) -> None:
        try:
            method(self, *args)
        except InvalidMessage as exc:
            self.get_logger().warning(f"rejected: {exc}", throttle_duration_sec=1.0)
        except Exception as exc:  # noqa: BLE001 - see the docstring
            self._callback_failed(method.__name__, exc, control)
        finally:
            self._settle()

    return run


def _service(method: Callable) -> Callable:
    """A service callback that answers `success=False` with the reason instead of raising."""

    @functools.wraps(method)
    def run(self: PolicyNode, request, response):
        try:
            return method(self, request, response)
        except Exception as exc:  # noqa: BLE001 - a service call must not end the process
            self._callback_failed(method.__name__, exc)
            response.success, response.message = False, f"failed: {type(exc).__name__}: {exc}"
            return response

    return run


class PolicyNode(LifecycleNode):
    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            # An empty list gives rclpy no element type to infer: declare it typed and unset instead.
            self.declare_parameter(name, default if default != [] else Parameter.Type(desc.type), desc)
        unknown = unknown_overrides(self, PARAMETERS)
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameter(s) {', '.join(unknown)}: "
                                      f"{NODE_NAME} --help lists its parameters")
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.controller: Controller | None = None
        self.config_error: str | None = None
        self._active = False
        self._finalized = False
        self._frame_id = self._param("frame_id")
        self._inputs: list[Subscription] = []
        self._tick_timer: Timer | None = None
        self._action_pub = self._command_pub = self._joint_pub = self._subgoal_pub = self._marker_pub = None
        self._channels: tuple[str, tuple[str, ...]] = ("effort", ())  # JointState field and names of the action
        self._recorder: NodeRecorder | None = None
        self._shown: tuple | None = None  # (observation, goal, output) for the markers, until published
        self._callback_errors = 0
        self._last_callback_error: str | None = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_pub = self.create_publisher(DiagnosticArray, io.DIAGNOSTICS, DEFAULT_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
        self.create_timer(VISUALIZATION_PERIOD, self._publish_markers, clock=steady)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/set_enabled", self._on_set_enabled)
        self._reach_goals: dict[bytes, tuple[ServerGoalHandle, Future]] = {}  # running: handle, its result
        self._reach_server = ActionServer(self, ReachGoal, io.REACH_GOAL, execute_callback=self._execute_reach,
                                          goal_callback=self._accept_reach, cancel_callback=self._cancel_reach)
        self._guard_change_state()

    def _param(self, name: str):
        return self.get_parameter_or(name).value  # None for an unset array (declared typed, without a value)

    def _guard_change_state(self) -> None:
        """Refuse a ChangeState request for a transition that the current state does not have.

        rclpy 7.1.6 raises RCLError inside the service callback for an invalid transition id and the
        process ends (ros2/rclpy#1209); here the request is answered `success=False` instead."""
        service = getattr(self, "_service_change_state", None)  # rclpy keeps no public handle on it
        if service is None:
            return
        original = service.callback

        def change_state(request: ChangeState.Request, response: ChangeState.Response) -> ChangeState.Response:
            state = self._state_machine.current_state[1]
            available = {t[0]: t[1] for t in self._state_machine.available_transitions}
            if not request.transition.label and request.transition.id not in available:
                self.get_logger().warning(
                    f"refused lifecycle transition id {request.transition.id} in state '{state}': available "
                    + (", ".join(f"{i} ({label})" for i, label in sorted(available.items())) or "none"))
                response.success = False
                return response
            try:
                return original(request, response)
            except Exception as exc:  # noqa: BLE001 - e.g. RCLError: the state is unchanged; say so, stay up
                self.get_logger().warning(f"refused lifecycle transition in state '{state}': {exc}")
                response.success = False
                return response

        service.callback = change_state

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
        self._action_pub = self.create_lifecycle_publisher(Float32MultiArray, io.ACTION, io.STREAM_QOS)
        self._command_pub = self.create_lifecycle_publisher(Float64MultiArray, io.ACTION_COMMAND, io.STREAM_QOS)
        self._joint_pub = self.create_lifecycle_publisher(JointState, io.ACTION_JOINT_STATE, io.STREAM_QOS)
        self._channels = action_channels(controller.meta.env_name, controller.meta.action_dim)
        self._subgoal_pub = self.create_lifecycle_publisher(Float32MultiArray, io.SUBGOALS, io.STREAM_QOS)
        self._marker_pub = self.create_lifecycle_publisher(MarkerArray, io.MARKERS, DEFAULT_QOS)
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
        self._inputs = [self._subscribe(Float32MultiArray, io.OBSERVATION, self._on_observation, io.OBSERVATION_QOS)]
        # Goals from plain (volatile) and latched (transient-local) publishers alike.
        for msg_type, topic, callback, qos in ((Float32MultiArray, io.GOAL, self._on_goal, io.GOAL_QOS),
                                               (PoseStamped, io.GOAL_POSE, self._on_goal_pose, io.POSE_QOS)):
            self._inputs += [self._subscribe(msg_type, topic, callback, q) for q in io.both_durabilities(qos)]
        # Both modes: the stale-input watchdog (and in timer mode the action) runs at rate_hz.
        self._tick_timer = self.create_timer(1.0 / self._param("rate_hz"), self._on_tick)
        self._active = True
        return super().on_activate(state)

    def _subscribe(self, msg_type, topic: str, callback: Callable, qos: QoSProfile) -> Subscription:
        """A subscription that reports a publisher it cannot match (e.g. best effort) on /diagnostics."""
        def incompatible(event: QoSRequestedIncompatibleQoSInfo) -> None:
            kind = QoSPolicyKind(event.last_policy_kind)
            if kind == QoSPolicyKind.DURABILITY and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                return  # a volatile publisher: its volatile twin subscription takes it
            note = (f"a publisher on {self.resolve_topic_name(topic)} has an incompatible QoS ({kind.name}): "
                    f"publish it {_QOS_FIX.get(kind, 'with a compatible profile')}")
            self.get_logger().warning(note, throttle_duration_sec=1.0)
            if self.controller is not None:
                self.controller.note_incompatible("observation" if topic == io.OBSERVATION else "goal", note)

        events = SubscriptionEventCallbacks(incompatible_qos=incompatible)
        return self.create_subscription(msg_type, topic, callback, qos, event_callbacks=events)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # The goal goes with the activation: a re-activated node acts only on a goal sent (or latched)
        # after it, never on one a robot may have been driven away from meanwhile.
        self._stop("deactivated", forget=True)
        self._active = False
        self._drop_inputs()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop("shutting down", forget=True)
        self._active = False
        self._finalized = True
        self._drop_inputs()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _load_controller(self) -> Controller:
        mode = self._param("control_mode")
        if mode not in CONTROL_MODES:
            raise ConfigurationError(f"control_mode '{mode}' is not one of: {', '.join(CONTROL_MODES)}")
        if not self._param("frame_id"):
            raise ConfigurationError("frame_id is empty: give the markers' frame, e.g. -p frame_id:=map")
        path = self._param("policy_path")
        if not path:
            raise ConfigurationError(
                "policy_path is required: --ros-args -p policy_path:=/path/to/exported/policy")
        from coghp_core.runtime import Policy  # imports torch: only once there is a policy to load

        backend = self._param("backend")
        if backend not in BACKENDS:
            raise ConfigurationError(f"backend '{backend}' is not one of: {', '.join(BACKENDS)}")
        if not acts_at(backend, self._param("temperature")):
            raise ConfigurationError(
                f"backend {backend} acts at temperature 0 only: -p temperature:=0.0 or -p backend:=torch")
        policy = Policy.load(path, num_threads=self._param("num_threads"), backend=backend)
        return Controller(policy, event_mode=mode == "event", temperature=self._param("temperature"),
                          command_timeout=self._param("command_timeout"), send_stop=self._param("stop_action"),
                          repeat_stop=self._param("stop_repeat"), action_scale=self._param("action_scale"),
                          action_low=self._param("action_low"), action_high=self._param("action_high"))

    def _drop_inputs(self) -> None:
        for sub in self._inputs:
            self.destroy_subscription(sub)
        self._inputs = []
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None

    def _release(self) -> None:
        for pub in (self._action_pub, self._command_pub, self._joint_pub, self._subgoal_pub, self._marker_pub):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self._action_pub = self._command_pub = self._joint_pub = self._subgoal_pub = self._marker_pub = None
        self.controller = None
        self._shown = None
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None

    def _stop(self, why: str, forget: bool) -> None:
        """A stop that a service or transition asks for, while active: through the controller's one stop
        path (one zero action if any action went out since the last stop); markers cleared when the
        goal is forgotten."""
        if not self._active or self.controller is None:
            return
        self.controller.halt(why)
        self._settle()
        if forget:
            self.controller.reset()
            self._shown = None
            self._marker_pub.publish(clear_markers(self._frame_id, self.get_clock().now().to_msg()))

    def _settle(self) -> None:
        """After anything the controller was told: the stop action if one is due, then reach_goal's news."""
        self._send_stop()
        self._publish_reach()

    def _send_stop(self) -> None:
        """Publish the stop action if one is due (the controller decides); log the first of a series."""
        c = self.controller
        if c is None or self._action_pub is None or not self._active:
            return
        first = not c.stopped
        stop = c.take_stop()
        if stop is None:
            return
        self._publish_action(stop)
        if first:
            self.get_logger().info(f"stopped ({c.stop_reason}): published the stop action")

    def stop_for_exit(self) -> None:
        """Stopped by a signal rather than a lifecycle shutdown: the same safe stop, once."""
        try:
            self._stop("stopping", forget=True)
        except Exception as exc:  # noqa: BLE001 - the process is exiting; a failed stop is worth a line only
            self.get_logger().error(f"could not publish the stop action: {exc}")

    # --- callbacks --------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _watched(self) -> bool:
        """Whether anyone looks at the subgoal chain (decoding it costs part of a forward pass)."""
        return (self._recorder is not None or self.controller.reach_active
                or self._subgoal_pub.get_subscription_count() > 0
                or self._marker_pub.get_subscription_count() > 0)

    @_callback
    def _on_observation(self, msg: Float32MultiArray) -> None:
        out = self.controller.observe(msg.data, self._now(), decode=self._watched())
        if out is not None:
            self._publish(out)

    @_callback
    def _on_goal(self, msg: Float32MultiArray) -> None:
        self.controller.set_goal(msg.data)

    @_callback
    def _on_goal_pose(self, msg: PoseStamped) -> None:
        self.controller.set_goal_pose(msg, self._frame_id)

    @_callback
    def _on_tick(self) -> None:
        out = self.controller.tick(self._now(), decode=self._watched())
        if out is not None:
            self._publish(out)

    def _publish_action(self, action: np.ndarray) -> None:
        """One action (or the stop) on every action topic. The observation (a Float32MultiArray) carries no
        stamp, so the JointState is stamped with the node's clock now (sim time with use_sim_time)."""
        self._action_pub.publish(action_to_msg(action))
        if self._command_pub.get_subscription_count():  # the extra messages cost nothing while nobody listens
            self._command_pub.publish(action_to_command(action))
        if self._joint_pub.get_subscription_count():
            field, names = self._channels
            self._joint_pub.publish(action_to_joint_state(action, names, field, self.get_clock().now().to_msg()))

    def _publish(self, out: PolicyOutput) -> None:
        # The action first: it is what a robot waits for; the rest is for people watching.
        self._publish_action(out.action)
        if out.subgoals is None:
            return
        c = self.controller
        if self._subgoal_pub.get_subscription_count():  # each chain right after its action (recorders match them)
            self._subgoal_pub.publish(subgoals_to_msg(out.subgoals))
        self._shown = (c.observation, c.goal, out)
        if self._recorder is not None:
            self._recorder.log(c.observation, c.goal, out.action, out.subgoals)

    @_callback(control=False)
    def _publish_markers(self) -> None:
        if self._shown is None or self._marker_pub is None or not self._marker_pub.get_subscription_count():
            return
        observation, goal, out = self._shown
        self._shown = None
        meta = self.controller.meta
        self._marker_pub.publish(subgoal_markers(observation, out.subgoals, goal, meta.xy_indices, self._frame_id,
                                                 self.get_clock().now().to_msg(), env_name=meta.env_name))

    # --- reach_goal -------------------------------------------------------------------------
    def _accept_reach(self, request: ReachGoal.Goal) -> GoalResponse:
        c = self.controller
        why = ("not active (lifecycle): activate it first" if c is None or not self._active
               else None if c.reach is not None else f"{c.meta.env_name} has no success rule for reach_goal")
        if why:
            self.get_logger().warning(f"reach_goal refused: {why}")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _execute_reach(self, handle: ServerGoalHandle) -> ReachGoal.Result:
        goal_id, done = bytes(handle.goal_id.uuid), Future()
        self._reach_goals[goal_id] = (handle, done)
        try:
            if self.controller is None or not self._active:
                raise InvalidMessage("not active (lifecycle)")
            self.controller.start_reach(goal_id, handle.request.pose, self._frame_id, self._now(),
                                        self._param("reach_goal_timeout"))
        except InvalidMessage as exc:  # refused before it ran: nothing moved
            done.set_result(Result(goal_id, Outcome.FAILED, f"refused: {exc}", math.nan, math.nan))
        except Exception as exc:  # noqa: BLE001 - see _callback
            self._callback_failed("reach_goal", exc, control=True)
            done.set_result(Result(goal_id, Outcome.FAILED, f"internal error: {type(exc).__name__}: {exc}",
                                   math.nan, math.nan))
        finally:
            self._settle()
        result: Result = await done
        del self._reach_goals[goal_id]
        if result.outcome == Outcome.REACHED:
            handle.succeed()
        elif result.outcome == Outcome.CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        self.get_logger().info(f"reach_goal {goal_id.hex()[:8]}: {result.outcome.name.lower()} ({result.message})")
        return ReachGoal.Result(outcome=int(result.outcome), message=result.message, distance=result.distance,
                                tolerance=result.tolerance)

    def _cancel_reach(self, handle: ServerGoalHandle) -> CancelResponse:
        try:
            canceled = self.controller is not None and self.controller.cancel_reach(bytes(handle.goal_id.uuid))
        except Exception as exc:  # noqa: BLE001 - see _callback
            self._callback_failed("reach_goal cancel", exc, control=True)
            canceled = False
        finally:
            self._settle()
        return CancelResponse.ACCEPT if canceled else CancelResponse.REJECT

    def _publish_reach(self) -> None:
        """Feedback to its goal's client; a result completes the waiting execute callback."""
        if self.controller is None:
            return
        for event in self.controller.take_reach_events():
            handle, done = self._reach_goals[event.goal_id]
            if isinstance(event, Feedback):
                msg = ReachGoal.Feedback(distance=event.distance, tolerance=event.tolerance, elapsed=event.elapsed)
                if event.subgoals is not None:
                    msg.subgoals = subgoals_to_msg(event.subgoals)
                handle.publish_feedback(msg)
            elif not done.done():
                done.set_result(event)

    def _callback_failed(self, where: str, exc: Exception, control: bool = False) -> None:
        reason = f"internal error in {where}: {type(exc).__name__}: {exc}; message dropped"
        self._callback_errors += 1
        self._last_callback_error = reason
        if self.controller is not None:
            self.controller.record_failure(reason, stop=control)
        self.get_logger().error(reason, throttle_duration_sec=1.0)

    @_service
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.controller is None:
            response.success, response.message = False, "not configured: no policy loaded"
            return response
        self._stop("reset", forget=False)
        self.controller.reset()
        self._shown = None
        if self._recorder is not None:
            self._recorder.reset()
        self._marker_pub.publish(clear_markers(self._frame_id, self.get_clock().now().to_msg()))
        response.success, response.message = True, "goal and observation cleared; waiting for goal"
        return response

    @_service
    def _on_set_enabled(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if self.controller is None:
            response.success, response.message = False, "not configured: no policy loaded"
            return response
        if not request.data:
            self._stop("disabled", forget=False)
        self.controller.enabled = request.data
        response.success = True
        response.message = "actions enabled" if request.data else "actions disabled"
        return response

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "frame_id" and not p.value:
                return SetParametersResult(successful=False, reason="frame_id must not be empty")
            if p.name == "temperature" and not acts_at(self._param("backend"), p.value):
                return SetParametersResult(successful=False,
                                           reason=f"backend {self._param('backend')} acts at temperature 0 only")
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == "frame_id":
                self._frame_id = p.value
            elif self.controller is not None and p.name in RUNTIME_SETTINGS:
                setattr(self.controller, RUNTIME_SETTINGS[p.name], p.value)

    def diagnostic_status(self) -> DiagnosticStatus:
        """The node's health now; closes the controller's report period."""
        status = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: policy",
                                  hardware_id=self._param("policy_path"))
        if self.controller is None:
            status.level = DiagnosticStatus.ERROR if self.config_error else DiagnosticStatus.WARN
            status.message = self.config_error or (
                "finalized (lifecycle shutdown): not acting" if self._finalized else "unconfigured: no policy loaded")
            return status
        report = self.controller.report(self._now(), active=self._active)
        status.level = bytes([int(report.level)])
        status.message = report.message
        values = report.values + [("callback errors", str(self._callback_errors))]
        if self._recorder is not None and self._recorder.error:
            values.append(("rerun error", self._recorder.error))
            status.level = max(status.level, DiagnosticStatus.WARN)  # still acting; the recording stopped
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        return status

    @_callback(control=False)
    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostic_status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def destroy_node(self) -> None:
        self._reach_server.destroy()
        if self._recorder is not None:  # finish the .rrd even when stopped without a lifecycle shutdown
            recorder, self._recorder = self._recorder, None
            recorder.close()
            if recorder.error:
                self.get_logger().warning(recorder.error)
        super().destroy_node()

    def start(self) -> bool:
        """Autostart: configure then activate; False if either fails (the reason is logged)."""
        return (self.trigger_configure() == TransitionCallbackReturn.SUCCESS
                and self.trigger_activate() == TransitionCallbackReturn.SUCCESS)


def main(args: list[str] | None = None) -> int:
    """The `policy_node` executable. Once the node has run, it ends the process itself (`os._exit`)."""
    code = start_rclpy(NODE_NAME, __doc__, TOPICS, PARAMETERS, args)
    if code is not None:
        return code
    code = _run()
    # The node is stopped and destroyed and rclpy shut down: end the process here rather than through the
    # interpreter's finalisation, which tears torch, Rerun and rclpy down for a second or more (issue 35:
    # exit within 3 s of a signal, the recorder's bounded close included).
    sys.stdout.flush()
    sys.stderr.flush()
    ctypes.CDLL(None).fflush(None)  # rcutils logs through C stdio
    os._exit(code)


def _run() -> int:
    """Make the node, spin it until a signal or shutdown, then stop and destroy it; the exit code."""
    signals = StopSignals()
    node: PolicyNode | None = None
    try:
        node = PolicyNode()
        if node.get_parameter("autostart").value and not node.start():
            return 1
        # rclpy's EventsExecutor, driven by spin_once: ~0.4 ms less per round trip than the
        # SingleThreadedExecutor; its spin() starves timers in the pinned wheel.
        executor = EventsExecutor()
        executor.add_node(node)
        signals.spinning()
        while rclpy.ok() and not signals.requested:
            executor.spin_once(timeout_sec=0.1)
    except ParameterException as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop_for_exit()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
