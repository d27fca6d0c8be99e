"""MuJoCo (OGBench) simulation behind ROS topics."""
