"""MCAP recording and reading (rosbag2 layout)."""
