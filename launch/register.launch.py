"""Launch register_node with a params file and remappable topics (real ROS 2 installs).

    ros2 launch gpinet_ros register.launch.py                                  # indoor pairs
    ros2 launch gpinet_ros register.launch.py config:=odometry points:=/velodyne_points rviz:=true
    ros2 launch gpinet_ros register.launch.py config:=odometry namespace:=car1 \\
        node_name:=lidar_odom points:=/car1/velodyne_points
    ros2 launch gpinet_ros register.launch.py params_file:=/path/to/my.yaml
    ros2 launch gpinet_ros register.launch.py --show-args

The arguments and their resolution live in gpinet_ros/ros/launch_args.py (plain Python, tested
without launch_ros): an unknown `config` or a missing params file stops here with one line. The
shipped params files are keyed `/**`, so they apply under any node name and namespace. The Fast
DDS profile is exported to every process this launch starts after it; include your LiDAR driver
here too, or give it the same variable. rviz:=true opens config/gpinet.rviz in the node's
namespace with the same remappings.
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from gpinet_ros.ros.launch_args import ARGUMENTS, PROFILE_VAR, resolve, TOPICS


def _actions(context):
    values = {a.name: LaunchConfiguration(a.name).perform(context) for a in ARGUMENTS}
    # a ValueError here ends the launch: "Caught exception in launch ...: <one line>"
    r = resolve(values, f'{get_package_share_directory("gpinet_ros")}/config')
    remaps = [(t, values[t]) for t in TOPICS]
    actions = [
        SetEnvironmentVariable(PROFILE_VAR, r.fastdds_profile),
        Node(package='gpinet_ros', executable='register_node', name=values['node_name'],
             namespace=values['namespace'], output='screen', emulate_tty=True,
             parameters=[r.params_file], remappings=remaps,
             arguments=['--ros-args', '--log-level', r.log_level]),
    ]
    if r.rviz:
        actions.append(Node(package='rviz2', executable='rviz2', name='rviz2',
                            namespace=values['namespace'], output='screen',
                            arguments=list(r.rviz_arguments), remappings=remaps))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description)
         for a in ARGUMENTS] + [OpaqueFunction(function=_actions)])
