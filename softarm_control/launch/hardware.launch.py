"""The hardware graph for a full ROS 2 install: ``ros2 launch softarm_control hardware.launch.py``.

Same nodes and parameters as ``softarm_bringup --mode hardware --processes``; override the serial
ports and mocap addresses in your own parameters file (``params:=FILE``).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    default_params = PathJoinSubstitution([FindPackageShare('softarm_control'), 'config', 'launch_params.yaml'])
    params = [LaunchConfiguration('params')]
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=default_params, description='ROS 2 parameters file'),
        Node(package='softarm_perception', executable='mocap_endpoints', name='mocap_endpoints', parameters=params),
        Node(package='softarm_perception', executable='state_estimator', name='state_estimator', parameters=params),
        Node(package='softarm_drivers', executable='jrk_driver', name='jrk_driver', parameters=params),
        Node(package='softarm_drivers', executable='rotary_stage', name='rotary_stage', parameters=params),
        Node(package='softarm_control', executable='configuration_controller', name='configuration_controller',
             parameters=params),
        Node(package='softarm_control', executable='positioner', name='positioner', parameters=params),
        Node(package='softarm_control', executable='arm_visualizer', name='arm_visualizer', parameters=params),
    ])
