"""
The adaptive controller against ros2_control: controller manager, broadcaster, effort group.

    ros2 launch hyst_lab ros2_control.launch.py [namespace:=arm1] [params_file:=my.yaml]
        [robot_description_file:=my.urdf] [controllers_file:=my_controllers.yaml]

Starts, in one namespace, the robot description (``robot_state_publisher`` with
``config/ros2_control/single_link_arm.urdf``: the arm with its ``<ros2_control>`` block,
mock_components/GenericSystem until a real hardware plugin replaces it), the controller manager
(``ros2_control_node`` with ``config/ros2_control/controllers.yaml``), the spawners of
``joint_state_broadcaster`` (publishes ``joint_states``) and ``effort_controller``
(effort_controllers/JointGroupEffortController, takes ``effort_controller/commands``), and this
project's ``controller`` in real time (``time_source: realtime``), whose topics are those two.

On hardware the forward command controller keeps applying the last effort if this controller
dies: the hardware interface must add its own command timeout (docs/real-arm.md). Needs
the Jazzy packages ros2_control, ros2_controllers and robot_state_publisher.
"""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.action import Action
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _config(*parts: str) -> str:
    return str(Path(get_package_share_directory('hyst_node_common'), 'config', *parts))


def _nodes(context: LaunchContext) -> list[Action]:
    namespace = LaunchConfiguration('namespace').perform(context).strip('/')
    urdf = Path(LaunchConfiguration('robot_description_file').perform(context)).read_text()
    controllers = LaunchConfiguration('controllers_file').perform(context)
    params = LaunchConfiguration('params_file').perform(context)
    return [
        Node(
            package='robot_state_publisher',
            executable='robot_state_publisher',
            namespace=namespace,
            parameters=[{'robot_description': urdf}],
        ),
        Node(
            package='controller_manager',
            executable='ros2_control_node',
            namespace=namespace,
            parameters=[controllers],
        ),
        Node(
            package='controller_manager',
            executable='spawner',
            namespace=namespace,
            arguments=['joint_state_broadcaster', 'effort_controller'],
        ),
        Node(
            package='adaptive_ctrl',
            executable='controller',
            namespace=namespace,
            parameters=[params, {'time_source': 'realtime', 'use_sim_time': False}],
        ),
    ]


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (see the module docstring)."""
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'namespace', default_value='', description='namespace of the arm (default /)'
            ),
            DeclareLaunchArgument(
                'params_file',
                default_value=_config('paper.yaml'),
                description="the controller's ROS 2 parameter file",
            ),
            DeclareLaunchArgument(
                'robot_description_file',
                default_value=_config('ros2_control', 'single_link_arm.urdf'),
                description='URDF with the <ros2_control> block of the arm',
            ),
            DeclareLaunchArgument(
                'controllers_file',
                default_value=_config('ros2_control', 'controllers.yaml'),
                description='controller manager configuration (update rate, controllers)',
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
