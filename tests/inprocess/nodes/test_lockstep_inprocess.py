"""
Lockstep plant + controller in one executor reproduce the offline closed loop exactly.

The nodes run the compiled kernel: their numbers equal the kernel's offline closed loop
(``hyst_lab.offline.fastsim.simulate_fast``) bit for bit, and the readable numpy reference
(``hyst_lab.offline.simulate.simulate``) to 1e-9.
"""

from __future__ import annotations

from node_helpers import DT_NS, NodeGroup, Recorder, spin_until
import numpy as np
from oracle.closed_loop import simulate
import pytest
from rclpy.context import Context
from rclpy.parameter import Parameter

from adaptive_ctrl.controller_node import ControllerNode
from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config
from hyst_sim.plant_node import PlantNode

N_STEPS = 1500
TOL = 1e-9


@pytest.mark.parametrize('method', ['command_filter', 'dsc', 'pid'])
def test_lockstep_matches_offline_simulation(ros_context: Context, method: str) -> None:
    with NodeGroup(ros_context) as group:
        executor = group.executor
        # The recorder subscribes /joint_states and /clock as well, so that the plant's
        # wait_for_subscribers = 2 (controller + recorder) holds t = 0 until it is matched.
        recorder = Recorder(ros_context, controller_state=True, joint_states=True, clock=True)
        plant = PlantNode(
            context=ros_context, parameter_overrides=[Parameter('wait_for_subscribers', value=2)]
        )
        controller = ControllerNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('time_source', value='lockstep'),
                Parameter('method', value=method),
                Parameter('wait_for_state_subscribers', value=1),
            ],
        )
        assert plant.config.mode == 'lockstep'
        assert controller.lockstep
        group.add(recorder, plant, controller)
        spin_until(
            executor,
            lambda: len(recorder.ctrl.rows) >= N_STEPS,
            120.0,
            lambda: (
                f'{N_STEPS} controller_state messages (got '
                f'{len(recorder.ctrl.rows)}, plant step {plant.timeline.steps})'
            ),
        )
        rows = recorder.ctrl.rows
        n_rows = len(rows)
        n_states = len(recorder.states)

        # Each step's controller_state exactly once, in order: time_s = k dt, k = 0..M-1.
        times = recorder.ctrl.column('time_s')
        expected_times = [k * DT_NS / 1e9 for k in range(n_rows)]
        assert times == expected_times, 'controller_state times skip or repeat a step'
        assert max(abs(t - k * 0.001) for k, t in enumerate(times)) < 1e-12
        assert controller.commands_published == n_rows
        assert controller.rejected_states == 0
        assert controller.freshness.events == 0
        assert controller.diverged_events == 0

        # /joint_states and /clock: 0, dt, 2 dt, ... without gaps.
        stamps = [s[0] for s in recorder.states]
        assert stamps == [k * DT_NS for k in range(n_states)], 'joint_states stamps have gaps'
        assert recorder.clock_ns[:n_states] == stamps
        assert n_states >= n_rows  # the state at t_k comes before the step at t_k
        assert plant.rejected_commands == 0

        # The offline closed loop: the same numbers.
        cfg = load_run_config().with_method(method)
        ref = simulate(cfg, n_states * DT_NS / 1e9)
        assert ref.completed and len(ref.time_s) == n_states
        e1 = np.array(recorder.ctrl.column('e_1'))
        e1_ref = ref.fields['e_1'][:n_rows]
        max_e1_diff = float(np.max(np.abs(e1 - e1_ref)))
        print(f'{method}: {n_rows} steps, max |e_1 - offline| = {max_e1_diff:.3g}')
        assert max_e1_diff <= TOL
        v = np.array(recorder.ctrl.column('v'))
        assert float(np.max(np.abs(v - ref.v[:n_rows]))) <= TOL
        pos = np.array([s[2][0] for s in recorder.states])
        vel = np.array([s[3][0] for s in recorder.states])
        assert float(np.max(np.abs(pos - ref.state[:, 0]))) <= TOL
        assert float(np.max(np.abs(vel - ref.state[:, 1]))) <= TOL
        # Bit for bit: the kernel's offline closed loop.
        fast = simulate_fast(cfg, n_states * DT_NS / 1e9)
        assert np.array_equal(e1, fast.fields['e_1'][:n_rows]), 'e_1 differs from the kernel'
        assert np.array_equal(v, fast.v[:n_rows])
        assert np.array_equal(pos, fast.state[:, 0]) and np.array_equal(vel, fast.state[:, 1])
        # u published with the state at t_k is the hysteresis output applied over [t_{k-1}, t_k].
        effort = np.array([s[4][0] for s in recorder.states])
        assert effort[0] == cfg.plant.hysteresis_u0
        assert float(np.max(np.abs(effort[1:] - ref.u[: n_states - 1]))) <= TOL
