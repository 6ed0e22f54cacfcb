"""
/diagnostics: plant and controller report their health as diagnostic_updater does.

Levels follow what happened in the last period: the real-time plant holding x(0) before the
first command (WARN), rejected and foreign commands (WARN), a controller without state (WARN)
and one that controls (OK).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from node_helpers import NodeGroup, Recorder, spin_sending, spin_until
from rclpy.context import Context
from rclpy.parameter import Parameter

from adaptive_ctrl.controller_node import ControllerNode
from hyst_node_common.topics import DIAGNOSTICS_TOPIC
from hyst_sim.plant_node import PlantNode

WAIT_S = 60.0
# 100 Hz: a loaded machine integrates no period late in a report (a late one is a WARN).
RATE = Parameter('control_period_s', value=0.01)
PERIOD = Parameter('diagnostics_period_s', value=0.1)
OK, WARN = DiagnosticStatus.OK, DiagnosticStatus.WARN


class Monitor:
    """Keeps the newest status of each name seen on /diagnostics."""

    def __init__(self, node: Recorder) -> None:
        """Subscribe ``node`` to /diagnostics."""
        self.latest: dict[str, DiagnosticStatus] = {}
        self.arrays = 0
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on, 50)

    def _on(self, msg: DiagnosticArray) -> None:
        self.arrays += 1
        for s in msg.status:
            self.latest[s.name] = s

    def level(self, name: str) -> bytes | None:
        """Return the newest level of ``name`` (None: not seen)."""
        s = self.latest.get(name)
        return None if s is None else s.level


def test_plant_and_controller_report_on_diagnostics(ros_context: Context) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        peer = Recorder(ros_context, publish_commands=True, name='other_controller')
        mon = Monitor(peer)
        plant = PlantNode(
            context=ros_context,
            parameter_overrides=[Parameter('mode', value='realtime'), PERIOD, RATE],
        )
        group.add(peer, plant)
        sim, cmd = '/plant: simulation loop', '/plant: command input'
        spin_until(executor, lambda: mon.level(sim) == WARN, WAIT_S, 'the holding plant')
        assert 'holding x(0)' in mon.latest[sim].message
        assert mon.latest[sim].hardware_id == 'joint1'
        peer.send_command([float('nan')])
        spin_until(
            executor,
            lambda: mon.level(cmd) == WARN and 'rejected' in mon.latest[cmd].message,
            WAIT_S,
            'the rejection on /diagnostics',
        )
        # Commands start the plant; the report recovers by itself (no new rejection).
        spin_sending(
            executor,
            lambda: peer.send_command([0.1]),
            lambda: mon.level(cmd) == OK and mon.level(sim) == OK,
            WAIT_S,
            'OK again while commanded',
        )
        values = {kv.key: kv.value for kv in mon.latest[cmd].values}
        assert values['commander'] == '/other_controller'
        assert int(values['rejected_commands']) == 1

        ctrl = ControllerNode(context=ros_context, parameter_overrides=[PERIOD, RATE])
        group.add(ctrl)
        loop = '/controller: control loop'
        spin_until(executor, lambda: loop in mon.latest, WAIT_S, "the controller's report")
        # A second commander (the controller) beside the first: ignored, reported.
        spin_sending(
            executor,
            lambda: peer.send_command([0.1]),
            lambda: 'another publisher ignored' in mon.latest[cmd].message,
            WAIT_S,
            'the foreign commander on /diagnostics',
        )
        state = '/controller: joint state input'
        assert mon.level(state) in (OK, WARN)
        assert {kv.key for kv in mon.latest[loop].values} >= {
            'time_source',
            'saturated_steps',
            'controller_resets',
            'deadlines_missed',
        }
