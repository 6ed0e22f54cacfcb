"""
The full paper example (20 000 lockstep steps) with plant and controller as separate processes.

The controller's e_1 must equal the offline closed loop at every step (the kernel's
``simulate_fast`` bit for bit, the readable ``simulate`` to 1e-9), and two runs must be
identical. Both processes stop on SIGINT with exit code 0.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import signal
import time

from node_helpers import DT_NS, NodeProcess, Recorder, spin_until, wait_exit
import numpy as np
from oracle.closed_loop import simulate
import pytest
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from hyst_lab.offline.fastsim import simulate_fast
from hyst_lab.offline.params import load_run_config
from hyst_node_common.timeconv import steps_for

TOL = 1e-9
# Two runs of 20 000 lockstep steps across processes: ~1-3 min on 2 cores. pytest-timeout
# (in the project's requirements) enforces the limit; without the plugin the mark would be
# an unknown marker under --strict-markers, so it is applied only when the plugin is there.
TIMEOUT = (
    pytest.mark.timeout(600)
    if importlib.util.find_spec('pytest_timeout') is not None
    else pytest.mark.ros
)
RUN_TIMEOUT_S = 240.0
EXIT_TIMEOUT_S = 10.0


def run_once(
    context: Context, domain_id: int, n_steps: int, log_dir: Path, tag: str
) -> tuple[np.ndarray, np.ndarray, list[int], float]:
    """Run plant + controller processes for ``n_steps``; return e_1, v, state stamps, time."""
    executor = SingleThreadedExecutor(context=context)
    recorder = Recorder(
        context, controller_state=True, joint_states=True, clock=True, name=f'test_recorder_{tag}'
    )
    executor.add_node(recorder)
    plant = controller = None
    try:
        plant = NodeProcess(
            'hyst_sim.plant_node',
            ['--ros-args', '-p', 'wait_for_subscribers:=2'],
            domain_id,
            log_dir,
            f'plant_{tag}',
        )
        controller = NodeProcess(
            'adaptive_ctrl.controller_node',
            [
                '--ros-args',
                '-p',
                'use_sim_time:=true',
                '-p',
                'time_source:=lockstep',
                '-p',
                'wait_for_state_subscribers:=1',
            ],
            domain_id,
            log_dir,
            f'controller_{tag}',
        )
        procs = (plant, controller)

        def done() -> bool:
            for p in procs:
                if p.poll() is not None:
                    raise AssertionError(f'{p.tag} exited early with {p.poll()}\n{p.output()}')
            return len(recorder.ctrl.rows) >= n_steps

        # The clock starts when the first controller_state arrives (process start-up and
        # discovery are not part of the loop time).
        spin_until(
            executor,
            lambda: done() or len(recorder.ctrl.rows) > 0,
            60.0,
            lambda: 'the first controller_state\n' + plant.output() + controller.output(),
        )
        t0 = time.monotonic()
        spin_until(
            executor,
            done,
            RUN_TIMEOUT_S,
            lambda: (
                f'{n_steps} controller_state messages (got '
                f'{len(recorder.ctrl.rows)})\n' + plant.output() + controller.output()
            ),
        )
        loop_s = time.monotonic() - t0

        for p in procs:
            p.signal(signal.SIGINT)
        exits = wait_exit(procs, EXIT_TIMEOUT_S, executor)
        for p in procs:
            assert exits[p.tag][0] == 0, f'{p.tag} exit code {exits[p.tag][0]}\n{p.output()}'
        for p in procs:
            assert 'Traceback' not in p.stderr(), p.output()

        rows = recorder.ctrl.rows[:n_steps]
        e1 = np.array([r[recorder.ctrl.names.index('e_1')] for r in rows])
        v = np.array([r[recorder.ctrl.names.index('v')] for r in rows])
        times = [r[0] for r in recorder.ctrl.rows]
        assert recorder.ctrl.names[0] == 'time_s'
        assert times == [k * DT_NS / 1e9 for k in range(len(times))], (
            'controller_state times skip or repeat a step'
        )
        return e1, v, [s[0] for s in recorder.states], loop_s
    finally:
        for p in (plant, controller):
            if p is not None:
                p.kill()
        executor.remove_node(recorder)
        recorder.destroy_node()
        executor.shutdown()


@TIMEOUT
def test_full_paper_example_across_processes(
    ros_context: Context, ros_domain_id: int, tmp_path: Path
) -> None:
    cfg = load_run_config()
    n_steps = steps_for(cfg.experiment.t_end_s, cfg.plant.control_period_ns)
    assert n_steps == 20000
    ref = simulate(cfg)
    assert ref.completed and len(ref.time_s) == n_steps
    e1_ref = ref.fields['e_1']
    fast = simulate_fast(cfg)

    runs = []
    for tag in ('run1', 'run2'):
        e1, v, stamps, loop_s = run_once(ros_context, ros_domain_id, n_steps, tmp_path, tag)
        max_diff = float(np.max(np.abs(e1 - e1_ref)))
        print(
            f'{tag}: {n_steps} steps in {loop_s:.1f} s '
            f'({1e3 * loop_s / n_steps:.2f} ms/step), max |e_1 - offline| = {max_diff:.3g}'
        )
        assert max_diff <= TOL, f'{tag}: e_1 differs from simulate() by {max_diff}'
        assert np.array_equal(e1, fast.fields['e_1']), f'{tag}: e_1 differs from the kernel'
        assert np.array_equal(v, fast.v), f'{tag}: v differs from the kernel'
        assert float(np.max(np.abs(v - ref.v))) <= TOL
        assert stamps == [k * DT_NS for k in range(len(stamps))], 'joint_states have gaps'
        assert len(stamps) >= n_steps
        runs.append((e1, v))
    (e1_a, v_a), (e1_b, v_b) = runs
    assert np.array_equal(e1_a, e1_b), 'the two runs differ in e_1'
    assert np.array_equal(v_a, v_b), 'the two runs differ in v'
