"""The throw_cell suite for a full ROS 2 install: ros2 launch throw_cell throw_cell.launch.py

The same four nodes and parameter file as `throw-cell up` (which this machine's
PyPI-only ROS uses instead, having no launch).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory("throw_cell"), "config",
                                  "throw_cell.yaml")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = LaunchConfiguration("use_sim_time")
    common = [params_file, {"use_sim_time": use_sim_time}]
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 parameter file of the suite"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="follow /clock (set simulator publish_clock too)"),
        Node(package="throw_cell", executable="planner_node", parameters=common,
             output="screen"),
        Node(package="throw_cell", executable="simulator_node", parameters=common,
             output="screen"),
        Node(package="throw_cell", executable="monte_carlo_node", parameters=common,
             output="screen"),
        Node(package="throw_cell", executable="recorder_node", parameters=common,
             output="screen"),
    ])
