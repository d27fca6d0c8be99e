# Parameters of `ros2 run coghp_ros policy_node` (see docs/ros.md for the topics and services).
#   ros2 run coghp_ros policy_node --ros-args --params-file config/policy_node.yaml \
#     -p policy_path:=/path/to/exported/policy [-r __ns:=/robot1]
# Installed copy: $(ros2 pkg prefix coghp_ros)/share/coghp_ros/config/policy_node.yaml
# `/**` applies to the node under any name and namespace (a key `policy_node:` would not match
# /robot1/policy_node). Give this file to policy_node only: other nodes would warn about its names.
/**:
  ros__parameters:
    # Exported policy directory from `coghp export RUN --out DIR` (required; read-only).
    policy_path: ""
    # Configure and activate at start; false leaves the node unconfigured for a lifecycle manager.
    autostart: true
    # event: one action per observation; timer: act at rate_hz on the newest observation.
    control_mode: event
    rate_hz: 50.0
    # Both modes: once the newest valid observation is older than this (seconds), stop (one stop
    # action, WARN on /diagnostics); 0 = never.
    command_timeout: 0.5
    # 0 = deterministic (Gaussian means); can be changed at run time.
    temperature: 0.0
    num_threads: 1
    # Frame of the subgoal markers and of accepted goal_pose messages (a goal_pose with an empty
    # frame is taken to be in it); must not be empty.
    frame_id: map
    # Safe stop: one zero action whenever it stops acting after having acted (stale or rejected
    # input, refused action, internal error, deactivate, set_enabled false, reset, shutdown).
    stop_action: true
    # Keep publishing the stop action at rate_hz while stopped (false: once, then silent).
    stop_repeat: false
    # Every published action (all three action topics) is multiplied by action_scale (0..1, settable at
    # run time), then clipped into action_low..action_high: one value per action channel, each within the
    # export's bounds (wider limits refuse configure); empty = the export's bounds. E.g. [-0.5, -0.5].
    action_scale: 1.0
    action_low: []
    action_high: []
    # coghp/reach_goal: seconds a request may run before it ends timed out and the robot stops; 0 = no limit.
    reach_goal_timeout: 120.0
    # Rerun logging of position, goal and subgoal chain: off | save | spawn | connect.
    rerun_mode: "off"
    # save: the .rrd file; connect: the viewer's gRPC URL (empty = the viewer's default).
    rerun_path: policy_node.rrd
