"""Topic names and QoS profiles of the package's nodes: one source for both nodes, tests and benchmarks.

Names are relative, so `--ros-args -r __ns:=/robot1` moves a whole robot's topics under /robot1;
/diagnostics, /clock and /tf are global by ROS convention and stay absolute.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

OBSERVATION = "coghp/observation"
GOAL = "coghp/goal"
GOAL_POSE = "coghp/goal_pose"
ACTION = "coghp/action"
SUBGOALS = "coghp/subgoals"
MARKERS = "coghp/subgoal_markers"
SIM_POSE = "sim/pose"
SIM_SUCCESS = "sim/success"
SIM_ODOM = "sim/odom"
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
# The goal state is latched: a policy that starts, restarts or re-activates late still gets it.
GOAL_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# goal_pose: what RViz's "2D Goal Pose" tool publishes (reliable, volatile); only the newest matters.
POSE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.VOLATILE)
