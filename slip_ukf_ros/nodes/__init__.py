"""rclpy nodes: thin adapters between ROS 2 messages and slip_ukf_ros.core."""
