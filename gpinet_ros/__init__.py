"""gpinet_ros: learned point-cloud registration (GPI-Net) for ROS 2.

Importing the package pulls in neither rclpy nor torch; see gpinet_ros.core and gpinet_ros.ros.
"""

__version__ = '0.1.0'
