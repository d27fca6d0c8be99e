# Parameters of `ros2 run coghp_ros sim_node` (see docs/ros.md; `sim_node --help` lists them all).
#   ros2 run coghp_ros sim_node --ros-args --params-file config/sim_node.yaml [-r __ns:=/robot1]
# Installed copy: $(ros2 pkg prefix coghp_ros)/share/coghp_ros/config/sim_node.yaml
# `/**` applies under any namespace; give this file to sim_node only.
/**:
  ros__parameters:
    # OGBench dataset name of the environment.
    env: pointmaze-medium-navigate-v0
    # 1..5: an evaluation task; 0: random start and goal; -1: every task in turn.
    task_id: -1
    # lockstep: one step per action (deterministic; the policy must be in event mode);
    # realtime: step at the env's control rate with the newest action.
    mode: lockstep
    seed: 0
    # Episodes (per task with task_id -1), then exit; 0 = until stopped.
    episodes: 0
    # Lockstep: no action within this many seconds -> send the goal and observation again;
    # realtime: apply the zero action once the newest action is older than this.
    action_timeout: 0.5
    # REP-105 frames of sim/pose, sim/odom and /tf.
    frame_id: map
    odom_frame_id: odom
    base_frame_id: base_link
    # The arm's gripper: a frame under base_frame_id on /tf (the arm's pose is sim/pose and joint_states).
    gripper_frame_id: gripper
    # Sim time; two simulations in two namespaces: `clock` (relative), each node remapped -r /clock:=clock.
    clock_topic: /clock
