"""
A method from another package runs in the controller node like a built-in one.

The example examples/hyst_pd_gravity (its method ``pd_gravity`` added through the entry point
group ``hyst.methods``, docs/extending.md) in lockstep, plant and controller nodes in one
executor: the commands, the diagnostics and the states equal the kernel's offline closed loop
(``hyst_lab.offline.fastsim.simulate_fast``, what ``hyst sim`` runs) bit for bit, as
tests/inprocess/nodes/test_lockstep_inprocess.py checks for the built-in methods.
"""

from __future__ import annotations

from node_helpers import DT_NS, NodeGroup, Recorder, spin_until
import numpy as np
import pytest
from rclpy.context import Context
from rclpy.parameter import Parameter

from adaptive_ctrl import methods
from adaptive_ctrl.controller_node import ControllerNode
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config
from hyst_sim.plant_node import PlantNode

EXAMPLE = 'pd_gravity'
N_STEPS = 400

pytestmark = pytest.mark.skipif(
    EXAMPLE not in methods.BY_NAME,
    reason='the example examples/hyst_pd_gravity is not installed (scripts/bootstrap.sh does)',
)


@pytest.mark.parametrize('name', ['pdg', EXAMPLE])
def test_the_example_method_in_lockstep_matches_hyst_sim(ros_context: Context, name: str) -> None:
    with NodeGroup(ros_context) as group:
        recorder = Recorder(ros_context, controller_state=True, joint_states=True, clock=True)
        plant = PlantNode(
            context=ros_context, parameter_overrides=[Parameter('wait_for_subscribers', value=2)]
        )
        controller = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
                Parameter('method', value=methods.method(name).name),
                Parameter('wait_for_state_subscribers', value=1),
            ],
        )
        assert controller.config.method == EXAMPLE
        assert controller.controller.law.__name__ == 'hyst_pd_gravity.pd_gravity'
        # Its own parameters, declared with the defaults of its record (paper.yaml has none).
        assert controller.get_parameter('pdg_kp').value == 18.0
        assert controller.get_parameter('pdg_gravity_torque_n_m').value == 4.9
        assert controller.describe_parameter('pdg_kp').read_only is False
        group.add(recorder, plant, controller)
        spin_until(
            group.executor,
            lambda: len(recorder.ctrl.rows) >= N_STEPS,
            120.0,
            lambda: f'{N_STEPS} controller_state messages (got {len(recorder.ctrl.rows)})',
        )
        n_rows = len(recorder.ctrl.rows)
        n_states = len(recorder.states)
        assert recorder.ctrl.column('time_s') == [k * DT_NS / 1e9 for k in range(n_rows)]
        assert controller.commands_published == n_rows
        assert controller.rejected_states == 0 and controller.diverged_events == 0
        assert plant.rejected_commands == 0
        assert [s[0] for s in recorder.states] == [k * DT_NS for k in range(n_states)]

        cfg = load_run_config().with_method(EXAMPLE)
        fast = simulate_fast(cfg, n_states * DT_NS / 1e9)
        for field in ('e_1', 'de_1', 'p_term', 'd_term', 'g_term', 'v'):
            got = np.array(recorder.ctrl.column(field))
            assert np.array_equal(got, fast.fields[field][:n_rows]), f'{field} differs'
        assert np.array_equal(np.array(recorder.ctrl.column('v')), fast.v[:n_rows])
        pos = np.array([s[2][0] for s in recorder.states])
        vel = np.array([s[3][0] for s in recorder.states])
        assert np.array_equal(pos, fast.state[:, 0]) and np.array_equal(vel, fast.state[:, 1])
        # It tracks: |e_1| falls from 0.5 rad towards the steady state.
        e1 = np.abs(np.array(recorder.ctrl.column('e_1')))
        assert e1[0] == 0.5 and e1[-1] < 0.1
