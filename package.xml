<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>coghp_ros</name>
  <version>0.1.0</version>
  <description>CoGHP (Chain-of-Goals Hierarchical Policy): offline goal-conditioned RL on OGBench data in PyTorch, served as a ROS 2 controller, with a MuJoCo simulation bridge.</description>
  <maintainer email="coghp-ros@example.com">coghp_ros developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- the reach_goal action: interfaces/coghp_interfaces, built beside this package -->
  <exec_depend>coghp_interfaces</exec_depend>
  <!-- /tf from sim_node; not on PyPI: without it sim_node publishes odometry only and says so -->
  <exec_depend>tf2_msgs</exec_depend>

  <!-- Python dependencies by rosdep key (pinned versions: requirements.txt, which pip installs into a venv;
       docs/install-apt-ros.md). The -pip keys are rosdep's own pip installs. No rosdep key exists for
       ogbench, rerun-sdk and safetensors: pip only. -->
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tensorboard-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
