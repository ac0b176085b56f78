"""ROS 2 nodes of crane_ros: thin wrappers that convert messages and call the pure core."""
