"""The simulated graph for a full ROS 2 install: ``ros2 launch softarm_control sim.launch.py [scene:=NAME]``.

Same nodes and parameters as ``softarm_bringup --mode sim --processes`` (launch is not on PyPI,
so this file is only checked statically here: test/test_launch_files.py).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params = PathJoinSubstitution([FindPackageShare('softarm_control'), 'config', 'launch_params.yaml'])
    common = [params, {'use_sim_time': True}]
    return LaunchDescription([
        DeclareLaunchArgument('scene', default_value='hanging', description='simulator scene'),
        Node(package='softarm_sim', executable='sim_hardware', name='sim_hardware',
             parameters=common + [{'scene': LaunchConfiguration('scene')}]),
        Node(package='softarm_perception', executable='state_estimator', name='state_estimator', parameters=common),
        Node(package='softarm_control', executable='configuration_controller', name='configuration_controller',
             parameters=common),
        Node(package='softarm_control', executable='positioner', name='positioner', parameters=common),
        Node(package='softarm_control', executable='arm_visualizer', name='arm_visualizer', parameters=common),
    ])
