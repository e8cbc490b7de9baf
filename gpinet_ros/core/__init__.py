"""ROS-free registration core: readers, FPFH front end, NSM estimator, GPI-Net, pipeline.

Nothing under gpinet_ros.core imports rclpy.
"""
