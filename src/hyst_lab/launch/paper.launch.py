"""
The paper's experiment as a launch: plant, controller and recorder, lockstep or real time.

    ros2 launch hyst_lab paper.launch.py [t_end:=20] [method:=dsc] [mode:=realtime]
        [namespace:=arm1] [record:=false] [bag_dir:=bags/my_run] [params_file:=my.yaml]

What ``hyst run`` does for one method, as launched nodes: the recorder writes the bag
``bag_dir`` (default ``bags/launch-<time>``, relative to the current folder) with the run
record; lockstep with ``t_end`` > 0, the plant stops after its steps, the controller is
stopped, the launch shuts down and the recorder closes the bag (Ctrl-C does the same at any
time). The arguments and nodes are those of ``arm.launch.py`` (its
:func:`launch_description`, loaded from beside this file) plus ``record`` and ``bag_dir``.
"""

from __future__ import annotations

from pathlib import Path

from launch import LaunchDescription
from launch.launch_description_sources.python_launch_file_utilities import (
    load_python_launch_file_as_module,
)


def generate_launch_description() -> LaunchDescription:
    """Return the launch description of paper.launch.py: plant, controller and recorder."""
    arm = load_python_launch_file_as_module(str(Path(__file__).with_name('arm.launch.py')))
    description: LaunchDescription = arm.launch_description(recorder=True)
    return description
