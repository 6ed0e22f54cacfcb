"""
The parameters that plant and controller share: one spec each, ROS-free.

Both nodes' configs declare a field with each (``paramspec.param_of``:
``hyst_sim.config.PlantConfig``, ``adaptive_ctrl.config.ControllerConfig``); the defaults are
in ``config/paper.yaml``, one per node section. The real-time loop's three parameters carry
the node's own wording (:func:`realtime_loop_params`).
"""

from __future__ import annotations

from typing import Final

from hyst_node_common.paramspec import param_spec, ParamSpec

QOS_DEPTH_PARAM: Final = param_spec(
    'qos_depth', 'int', 'history depth of the reliable state and command topics', '[1, 100000]'
)
# Real time: the history depth of the plant's command and the controller's state subscription.
# Shallow, and drained to the newest sample on every tick of the loop (as ros2_control's
# real-time buffers hand the newest command over): a consumer that fell behind acts on the
# newest sample, never on a backlog; the recorder keeps its own deep, lossless subscription.
REALTIME_INPUT_DEPTH_PARAM: Final = param_spec(
    'realtime_input_depth',
    'int',
    'realtime: history depth of the input subscription (commands for the plant, joint states '
    'for the controller), drained to the newest on every tick',
    '[1, 1000]',
)
DIAGNOSTICS_PERIOD_PARAM: Final = param_spec(
    'diagnostics_period_s',
    'double',
    'period of the health statuses on /diagnostics (diagnostic_msgs/DiagnosticArray, wall '
    'time; 0: none)',
    '[0, 3600]',
)
MAX_FIFO_PRIORITY: Final = 99  # SCHED_FIFO priorities are 1..99 on Linux


def realtime_loop_params(mode: str, job: str) -> tuple[ParamSpec, ParamSpec, ParamSpec]:
    """
    Return the specs of ``realtime_thread``, ``realtime_priority`` and ``realtime_lock_memory``.

    :param mode: how the node's descriptions name its real-time mode (``'realtime'``,
        ``'real time'``), the first words of each description.
    :param job: what the loop thread does (``'integrate'``, ``'run the control loop'``).
    """
    return (
        ParamSpec(
            'realtime_thread',
            'bool',
            f'{mode}: {job} on a dedicated thread that sleeps to absolute monotonic deadlines '
            '(false: an rclpy wall timer)',
        ),
        param_spec(
            'realtime_priority',
            'int',
            f'{mode}: SCHED_FIFO priority of the loop thread (0: do not ask; refused without '
            'the privilege, then logged)',
            f'[0, {MAX_FIFO_PRIORITY}]',
        ),
        ParamSpec(
            'realtime_lock_memory',
            'bool',
            f'{mode}: lock the process memory (mlockall) where permitted',
        ),
    )
