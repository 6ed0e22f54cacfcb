"""
One arm: the plant and the controller, lockstep (default) or real time, in a namespace.

    ros2 launch hyst_lab arm.launch.py [namespace:=arm1] [method:=dsc] [mode:=realtime]
        [t_end:=20] [params_file:=my.yaml]

The logic is in ``hyst_lab.ros.launch_args`` (ROS-free, unit-tested): the params file is read as
``hyst run`` reads it, method, mode and run length come from the arguments, and every node
gets the one parameter file written for the arm (in the launch's log folder). In a namespace,
``/clock`` is the arm's own ``/<namespace>/clock``. When the plant stops (``t_end`` > 0) the
controller is stopped, then the launch shuts down; a node that exits on its own shuts the
launch down too. A node that fails (exits non-zero by itself, or the recorder at any time) makes
``ros2 launch`` exit 1, naming it, where launch would exit 0. ``paper.launch.py`` adds the
recorder with this file's :func:`launch_description`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
import signal

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.action import Action
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    TimerAction,
)
from launch.event_handlers import OnProcessExit
from launch.events import matches_action, Shutdown
from launch.events.process import ProcessExited, SignalProcess
from launch.logging import launch_config
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hyst_lab.ros import launch_args

# After the plant's exit: how long the controller has to stop before the launch shuts down.
CONTROLLER_STOP_TIMEOUT_S = 10.0


class ArmNodeFailed(RuntimeError):
    """A node of the arm failed: raised in its exit handler, so that ros2 launch exits 1."""


def default_params_file() -> str:
    """Return the installed paper.yaml: share/hyst_node_common/config/paper.yaml."""
    share = Path(get_package_share_directory('hyst_node_common'))
    return str(share / 'config' / 'paper.yaml')


def launch_description(recorder: bool) -> LaunchDescription:
    """Return the description of one arm, with the recorder (paper.launch.py) or without."""
    declared = [
        DeclareLaunchArgument(
            arg.name,
            default_value=default_params_file() if arg.default is None else arg.default,
            description=arg.description,
            choices=list(arg.choices) if arg.choices else None,
        )
        for arg in launch_args.arguments(recorder)
    ]
    return LaunchDescription(
        [*declared, OpaqueFunction(function=arm_actions, kwargs={'recorder': recorder})]
    )


def arm_actions(context: LaunchContext, recorder: bool) -> list[Action]:
    """Return the nodes of the arm and the handlers that end the launch with them."""
    values = {
        arg.name: LaunchConfiguration(arg.name).perform(context)
        for arg in launch_args.arguments(recorder)
    }
    settings = launch_args.parse_settings(
        values, base_namespace=context.launch_configurations.get('ros_namespace')
    )
    plan = launch_args.plan(settings, Path(launch_config.log_dir))
    nodes = {
        spec.name: Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            namespace=settings.namespace,  # absolute: any pushed namespace is in it
            parameters=[str(plan.params_file)],
            remappings=list(plan.remappings),
            output='screen',
        )
        for spec in plan.nodes
    }
    plant = nodes[launch_args.PLANT.name]
    controller = nodes[launch_args.CONTROLLER.name]
    actions: list[Action] = [LogInfo(msg=plan.summary())]
    actions += [LogInfo(msg=f'hyst_lab: note: {note}') for note in plan.notes]
    actions += list(nodes.values())

    def check_exit(name: str, event: ProcessExited, context: LaunchContext) -> None:
        failure = launch_args.exit_failure(
            settings.namespace, name, event.returncode, context.is_shutdown
        )
        if failure is not None:  # launch logs it, shuts down and returns 1
            raise ArmNodeFailed(failure)

    # The plant exits by itself after stop_after_steps (or on an error): stop the controller
    # first (its last command, the safe one, still reaches the recorder), then shut down.
    def on_plant_exit(event: ProcessExited, context: LaunchContext) -> list[Action]:
        check_exit(launch_args.PLANT.name, event, context)
        if context.is_shutdown:  # Ctrl-C or another node's exit: the launch stops them all
            return []
        return [
            LogInfo(
                msg=f'hyst_lab: arm {settings.namespace}: the plant exited '
                f'(code {event.returncode}); stopping the controller'
            ),
            EmitEvent(
                event=SignalProcess(
                    signal_number=signal.SIGINT, process_matcher=matches_action(controller)
                )
            ),
            TimerAction(
                period=CONTROLLER_STOP_TIMEOUT_S,
                actions=[EmitEvent(event=Shutdown(reason='the controller did not stop'))],
            ),
        ]

    actions.append(RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=on_plant_exit)))

    def on_other_exit(name: str) -> Callable[[ProcessExited, LaunchContext], list[Action]]:
        def on_exit(event: ProcessExited, context: LaunchContext) -> list[Action]:
            check_exit(name, event, context)
            return [EmitEvent(event=Shutdown(reason=f'arm {settings.namespace}: {name} exited'))]

        return on_exit

    for name, node in nodes.items():
        if node is not plant:
            handler = OnProcessExit(target_action=node, on_exit=on_other_exit(name))
            actions.append(RegisterEventHandler(handler))
    return actions


def generate_launch_description() -> LaunchDescription:
    """Return the launch description of arm.launch.py: plant and controller."""
    return launch_description(recorder=False)
