"""Topic names and QoS profiles of the package's nodes: one source for both nodes, tests and benchmarks.

Names are relative, so `--ros-args -r __ns:=/robot1` moves a whole robot's topics under /robot1;
/diagnostics, /clock and /tf are global by ROS convention and stay absolute (sim_node's clock_topic
parameter moves its /clock, for two simulations side by side).
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

OBSERVATION = "coghp/observation"
GOAL = "coghp/goal"
GOAL_POSE = "coghp/goal_pose"
ACTION = "coghp/action"
ACTION_JOINT_STATE = "coghp/action_joint_state"  # the same action, named and stamped (sensor_msgs/JointState)
ACTION_COMMAND = "coghp/action_command"  # the same action for a ros2_control forward_command_controller
SUBGOALS = "coghp/subgoals"
MARKERS = "coghp/subgoal_markers"
REACH_GOAL = "coghp/reach_goal"  # the action (coghp_interfaces/action/ReachGoal)
SIM_POSE = "sim/pose"
SIM_SUCCESS = "sim/success"
SIM_ODOM = "sim/odom"  # the mazes' robots; the arm is fixed and has none
SIM_CUBE_POSE = "sim/cube_{index}/pose"  # the arm's scene: one geometry_msgs/PoseStamped per cube (0, 1, ...)
JOINT_STATES = "joint_states"  # the arm's joints (sensor_msgs/JointState), robot_state_publisher's input
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
TF = "/tf"

# Observations: reliable, but only the newest few are kept. A controller must not answer a stale
# backlog, and the queue bounds the memory a flood of huge messages can pin (depth x message size).
OBSERVATION_DEPTH = 5
OBSERVATION_QOS = QoSProfile(depth=OBSERVATION_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Actions, subgoals and the simulation's outputs: reliable with room for a burst; volatile, so any
# reliable subscriber connects.
STREAM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy.VOLATILE)
# The goal state is latched when sim_node publishes it: a policy that starts, restarts or re-activates
# late still gets it.
GOAL_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# goal_pose: what RViz's "2D Goal Pose" tool publishes (reliable, volatile); only the newest matters.
POSE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.VOLATILE)


def both_durabilities(qos: QoSProfile) -> tuple[QoSProfile, QoSProfile]:
    """`qos` as a volatile and as a transient-local profile. A transient-local subscription does not
    match a volatile publisher (rclpy's default, `ros2 topic pub`) and a volatile one misses what a
    latched publisher sent before it existed, so goals are subscribed once with each."""
    def with_durability(d: DurabilityPolicy) -> QoSProfile:
        return QoSProfile(depth=qos.depth, reliability=qos.reliability, history=qos.history, durability=d)

    return with_durability(DurabilityPolicy.VOLATILE), with_durability(DurabilityPolicy.TRANSIENT_LOCAL)
