# Parameters of `ros2 run coghp_ros policy_node` (see docs/ros.md for the topics and services).
#   ros2 run coghp_ros policy_node --ros-args --params-file config/policy_node.yaml \
#     -p policy_path:=/path/to/exported/policy
# Installed copy: $(ros2 pkg prefix coghp_ros)/share/coghp_ros/config/policy_node.yaml
policy_node:
  ros__parameters:
    # Exported policy directory from `coghp export RUN --out DIR` (required; read-only).
    policy_path: ""
    # Configure and activate at start; false leaves the node unconfigured for a lifecycle manager.
    autostart: true
    # event: one action per observation; timer: act at rate_hz on the newest observation.
    control_mode: event
    rate_hz: 50.0
    # Timer mode: no action once the newest observation is older than this (seconds; 0 = never).
    observation_timeout: 0.5
    # 0 = deterministic (Gaussian means); can be changed at run time.
    temperature: 0.0
    num_threads: 1
    # Frame of the subgoal markers and of accepted goal_pose messages (an empty frame is accepted too).
    frame_id: map
    # Rerun logging of position, goal and subgoal chain: off | save | spawn | connect.
    rerun_mode: "off"
    # save: the .rrd file; connect: the viewer's gRPC URL (empty = the viewer's default).
    rerun_path: policy_node.rrd
