"""Offline tools without ROS: gpinet-odometry over recorded data, and the figures."""
