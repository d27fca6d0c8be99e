"""ROS 2 edge of the policy: the policy_node and its message conversion."""
