"""Launch the flap-force suite on the cell computer (apt ROS 2 Jazzy).

    ros2 launch flap_force_control cell.launch.py                       # simulated cell
    ros2 launch flap_force_control cell.launch.py controller_type:=pid  # another law
    ros2 launch flap_force_control cell.launch.py namespace:=cell1 record:=true

Each node reads its defaults from the package's config/<node>.yaml; launch arguments override a few.
The launch-free equivalent on machines without ros2launch is the ``cell_demo`` executable.
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    ctrl = Path(get_package_share_directory('flap_force_control'))
    sim = Path(get_package_share_directory('flap_force_sim'))
    ns = LaunchConfiguration('namespace')
    args = [
        DeclareLaunchArgument('namespace', default_value='', description='namespace of this cell'),
        DeclareLaunchArgument('controller_type', default_value='afsmc',
                              description='afsmc, pid, smc_sgn or smc_sat'),
        DeclareLaunchArgument('mode', default_value='path', description='setpoint mode'),
        DeclareLaunchArgument('path_file', default_value=str(ctrl / 'paths' / 'blade_section.csv'),
                              description='CNC path CSV (path mode)'),
        DeclareLaunchArgument('simulate', default_value='true',
                              description='start plant_sim (false: the real cell drives force)'),
        DeclareLaunchArgument('record', default_value='false', description='start the recorder'),
    ]
    nodes = [
        Node(package='flap_force_sim', executable='plant_sim', namespace=ns, output='screen',
             parameters=[str(sim / 'config' / 'plant_sim.yaml')],
             condition=IfCondition(LaunchConfiguration('simulate'))),
        Node(package='flap_force_control', executable='controller', namespace=ns, output='screen',
             parameters=[str(ctrl / 'config' / 'controller.yaml'),
                         {'controller_type': LaunchConfiguration('controller_type')}]),
        Node(package='flap_force_control', executable='setpoint_generator', namespace=ns,
             output='screen',
             parameters=[str(ctrl / 'config' / 'setpoint_generator.yaml'),
                         {'mode': LaunchConfiguration('mode'),
                          'path_file': LaunchConfiguration('path_file')}]),
        Node(package='flap_force_control', executable='metrics', namespace=ns, output='screen',
             parameters=[str(ctrl / 'config' / 'metrics.yaml')]),
        Node(package='flap_force_control', executable='recorder', namespace=ns, output='screen',
             parameters=[str(ctrl / 'config' / 'recorder.yaml')],
             condition=IfCondition(LaunchConfiguration('record'))),
    ]
    return LaunchDescription(args + nodes)
