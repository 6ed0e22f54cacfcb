"""
Node parameters: invalid values at start-up and live changes through the parameter services.

Start-up: an unknown name, a wrong type or a value out of range is a ConfigError naming the
parameter and the value, in-process and as a process (exit code 2, message on stderr).
Live: gains_k set through ``/controller/set_parameters`` is used from the next step on; a
refused change (out of range, NaN, wrong type, read-only) says why and changes nothing.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import subprocess
import sys
import time

from node_helpers import DT_NS, node_env, Recorder, REPO_ROOT, spin_until
from oracle.closed_loop import simulate
import pytest
from rcl_interfaces.msg import SetParametersResult
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller import Controller
from adaptive_ctrl.controller_node import ControllerNode
from hyst_lab.offline.params import load_run_config
from hyst_node_common.paramspec import ConfigError
from hyst_sim.plant_node import PlantNode

NAN = float('nan')

# (node class, overrides, substrings the message must contain)
BAD_START = [
    pytest.param(
        ControllerNode,
        [Parameter('gains_kk', value=[1.0, 1.0])],
        ['unknown parameter', 'gains_kk', '[1.0, 1.0]'],
        id='controller-unknown',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('gains_k', value=[-1.0, 1.0])],
        ['gains_k', '[-1.0, 1.0]', 'allowed'],
        id='controller-gains_k-negative',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('filter_tau', value=2.0)],
        ['filter_tau', '2.0', 'allowed'],
        id='controller-filter_tau-range',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('filter_tau', value=0.0)],
        ['filter_tau', '0.0', 'allowed'],
        id='controller-filter_tau-zero',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('filter_tau', value=NAN)],
        ['filter_tau', 'nan'],
        id='controller-filter_tau-nan',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('filter_tau', value='fast')],
        ['filter_tau', "'fast'", 'DOUBLE'],
        id='controller-filter_tau-type',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('rbf_points_per_dim', value=2.5)],
        ['rbf_points_per_dim', '2.5', 'INTEGER'],
        id='controller-int-type',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('method', value='lqr')],
        ['method', "'lqr'", "'command_filter'"],
        id='controller-method-choice',
    ),
    pytest.param(
        ControllerNode,
        [Parameter('gains_k', value=[10.0, math.inf])],
        ['gains_k', 'inf', 'finite'],
        id='controller-gains_k-inf',
    ),
    pytest.param(
        PlantNode,
        [Parameter('hysteresis_c', value=4.125)],
        ['hysteresis_c', '4.125', 'hysteresis_gamma', 'gamma > c'],
        id='plant-c-equals-gamma',
    ),
    pytest.param(
        PlantNode,
        [Parameter('hysteresis_c', value=5.0)],
        ['hysteresis_c', '5.0', 'gamma > c'],
        id='plant-c-above-gamma',
    ),
    pytest.param(
        PlantNode,
        [Parameter('no_such_param', value=3)],
        ['unknown parameter', '/plant.no_such_param', '3'],
        id='plant-unknown',
    ),
    pytest.param(
        PlantNode,
        [Parameter('physics_substeps', value=0)],
        ['physics_substeps', '0', 'allowed'],
        id='plant-substeps-range',
    ),
    pytest.param(
        PlantNode,
        [Parameter('mode', value='fast')],
        ['mode', "'fast'", "'lockstep'"],
        id='plant-mode-choice',
    ),
    pytest.param(
        PlantNode,
        [Parameter('initial_state', value=[0.5, 0.0, 1.0])],
        ['initial_state', '[0.5, 0.0, 1.0]'],
        id='plant-initial_state-length',
    ),
]


@pytest.mark.parametrize(('cls', 'overrides', 'expected'), BAD_START)
def test_invalid_parameters_in_process(
    ros_context: Context, cls: type[Node], overrides: list[Parameter], expected: list[str]
) -> None:
    with pytest.raises(ConfigError) as info:
        node = cls(context=ros_context, parameter_overrides=overrides)
        node.destroy_node()  # not reached if the test passes
    message = str(info.value)
    for text in expected:
        assert text in message, f'{text!r} missing from the message {message!r}'


def test_valid_overrides_are_used(ros_context: Context) -> None:
    """The counterpart of the above: accepted overrides reach the config."""
    node = ControllerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('gains_k', value=[12.0, 11.0]),
            Parameter('filter_tau', value=1.0),
        ],
    )
    try:
        assert node.config.gains_k == (12.0, 11.0)
        assert node.config.number('filter_tau') == 1.0
    finally:
        node.destroy_node()


# (module, params file text, substrings stderr must contain)
BAD_FILES = [
    pytest.param(
        'adaptive_ctrl.controller_node',
        '/controller:\n  ros__parameters:\n    gains_k: [-1.0, 1.0]\n',
        ['error: parameter /controller.gains_k = [-1.0, 1.0] is invalid'],
        id='controller-gains_k',
    ),
    pytest.param(
        'adaptive_ctrl.controller_node',
        'controller:\n  ros__parameters:\n    filter_tau: 2.0\n',
        ['error: parameter /controller.filter_tau = 2.0 is invalid'],
        id='controller-filter_tau',
    ),
    pytest.param(
        'adaptive_ctrl.controller_node',
        '/**:\n  ros__parameters:\n    gain_k: [1.0, 1.0]\n',
        ['error: unknown parameter /controller.gain_k'],
        id='controller-unknown',
    ),
    pytest.param(
        'hyst_sim.plant_node',
        '/plant:\n  ros__parameters:\n    hysteresis_c: 5.0\n',
        ['error: parameters /plant.hysteresis_gamma = 4.125 and /plant.hysteresis_c = 5.0'],
        id='plant-c-above-gamma',
    ),
    pytest.param(
        'hyst_sim.plant_node',
        '/plant:\n  ros__parameters:\n    control_period_s: fast\n',
        ["error: parameter /plant.control_period_s = 'fast' is invalid"],
        id='plant-type',
    ),
]


@pytest.mark.processes  # starts node processes
@pytest.mark.parametrize(('module', 'text', 'expected'), BAD_FILES)
def test_invalid_params_file_exits_with_message(
    ros_domain_id: int, tmp_path: Path, module: str, text: str, expected: list[str]
) -> None:
    params = tmp_path / 'bad.yaml'
    params.write_text(text)
    start = time.monotonic()
    try:
        proc = subprocess.run(
            [sys.executable, '-m', module, '--ros-args', '--params-file', str(params)],
            env=node_env(ros_domain_id),
            cwd=REPO_ROOT,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=30.0,
        )
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(
            f'{module} with a bad params file still ran after 30 s (stderr: {exc.stderr!r})'
        ) from None
    print(f'{module} exited with {proc.returncode} after {time.monotonic() - start:.2f} s')
    assert proc.returncode == 2, f'exit code {proc.returncode}, stderr:\n{proc.stderr}'
    for line in expected:
        assert line in proc.stderr, f'{line!r} not on stderr:\n{proc.stderr}'
    assert 'Traceback' not in proc.stderr, proc.stderr


# -- live changes ---------------------------------------------------------------------------
class LiveRig:
    """A lockstep controller driven step by step by the test (which plays the plant)."""

    def __init__(self, context: Context) -> None:
        """Create the controller, the stand-in plant and a parameter client."""
        self.executor = SingleThreadedExecutor(context=context)
        self.controller: ControllerNode | None = None
        self.peer = Recorder(
            context, commands=True, publish_states=True, publish_clock=True, name='test_plant'
        )
        self.executor.add_node(self.peer)
        try:
            self.controller = ControllerNode(
                context=context,
                parameter_overrides=[
                    Parameter('use_sim_time', value=True),
                    Parameter('time_source', value='lockstep'),
                ],
            )
            self.executor.add_node(self.controller)
            self.client = AsyncParameterClient(self.peer, 'controller')
            spin_until(
                self.executor,
                self.client.services_are_ready,
                10.0,
                'the controller parameter services',
            )
            spin_until(
                self.executor,
                lambda: self.controller is not None and self.controller.ready,
                10.0,
                'the controller to match the command subscriber',
            )
        except BaseException:
            self.close()
            raise
        cfg = load_run_config()
        self.cfg = cfg
        ref = simulate(cfg, 0.2)
        self.states = ref.state  # realistic, deterministic states to feed
        self.k = 0

    def step(self) -> float:
        """Publish the state of step k (and /clock); return the command the controller sent."""
        n_before = len(self.peer.commands)
        t_ns = self.k * DT_NS
        q, dq = self.states[self.k]
        self.peer.send_state(t_ns, ['joint1'], [q], [dq], clock=True)
        spin_until(
            self.executor,
            lambda: len(self.peer.commands) > n_before,
            10.0,
            f'the command of step {self.k}',
        )
        self.k += 1
        assert len(self.peer.commands) == n_before + 1, 'more than one command per step'
        return self.peer.commands[-1][0]

    def set(self, param: Parameter) -> SetParametersResult:
        """Set one parameter through the parameter service; return its result."""
        future = self.client.set_parameters([param])
        spin_until(self.executor, future.done, 10.0, f'the set_parameters reply for {param.name}')
        response = future.result()
        assert response is not None and len(response.results) == 1
        return response.results[0]

    def get(self, name: str) -> object:
        """Return a parameter's value read through the parameter service."""
        future = self.client.get_parameters([name])
        spin_until(self.executor, future.done, 10.0, f'the get_parameters reply for {name}')
        response = future.result()
        assert response is not None
        return parameter_value_to_python(response.values[0])

    def close(self) -> None:
        """Destroy everything."""
        for node in (self.controller, self.peer):
            if node is not None:
                self.executor.remove_node(node)
                node.destroy_node()
        self.executor.shutdown()


def offline_steps(
    cfg: ControllerConfig, states: object, k0: int, k1: int, changes: dict[int, dict[str, object]]
) -> list[float]:
    """Return v of steps k0..k1-1 of an offline controller reconfigured at the given steps."""
    ctrl = Controller(cfg)
    out: list[float] = []
    for k in range(k1):
        if k in changes:
            ctrl.reconfigure(ctrl.config.replace(changes[k]))
        v = ctrl.step(k * DT_NS / 1e9, states[k], DT_NS / 1e9).v  # type: ignore[index]
        if k >= k0:
            out.append(v)
    return out


def test_live_gains_k_apply_on_next_step(ros_context: Context) -> None:
    rig = LiveRig(ros_context)
    try:
        assert rig.controller is not None
        base = dataclasses.replace(rig.cfg.controller, time_source='lockstep')  # the node's
        new_k = [20.0, 15.0]
        j = 40
        got = [rig.step() for _ in range(j)]
        assert got == offline_steps(base, rig.states, 0, j, {})

        result = rig.set(Parameter('gains_k', value=new_k))
        assert result.successful, result.reason
        assert list(rig.get('gains_k')) == new_k
        # Accepted but not applied yet: the active config changes at the next step.
        assert rig.controller.config.gains_k == (10.0, 10.0)
        after = [rig.step() for _ in range(20)]
        assert rig.controller.config.gains_k == tuple(new_k)
        expected = offline_steps(base, rig.states, j, j + 20, {j: {'gains_k': new_k}})
        unchanged = offline_steps(base, rig.states, j, j + 20, {})
        assert after == expected, 'the command after the change is not the reconfigured one'
        assert after[0] != unchanged[0], 'the change had no effect on the next command'
        # The adaptive state carried over: a controller built with the new gains from the
        # start would give something else.
        fresh = offline_steps(base.replace({'gains_k': new_k}), rig.states, j, j + 1, {})
        assert after[0] != fresh[0]
    finally:
        rig.close()


REFUSED = [
    pytest.param(
        Parameter('gains_k', value=[-1.0, 10.0]), ['gains_k', '-1.0'], id='gains_k-negative'
    ),
    pytest.param(Parameter('gains_k', value=[NAN, 10.0]), ['gains_k', 'nan'], id='gains_k-nan'),
    pytest.param(Parameter('gains_k', value=[10.0, 10.0, 10.0]), ['gains_a'], id='gains_k-length'),
    pytest.param(Parameter('adaptation_rho', value=NAN), ['adaptation_rho'], id='rho-nan'),
    pytest.param(
        Parameter('adaptation_beta', value=-2.0), ['adaptation_beta'], id='beta-negative'
    ),
    pytest.param(Parameter('gains_k', value='high'), ['DOUBLE_ARRAY'], id='gains_k-type'),
    pytest.param(
        Parameter('reference_amplitudes_rad', value=[0.5, 0.2]),
        ['reference_frequencies_rad_s'],
        id='reference-inconsistent',
    ),
    pytest.param(
        Parameter('filter_tau', value=0.5), ['filter_tau', 'read-only'], id='filter_tau-read-only'
    ),
    pytest.param(Parameter('method', value='dsc'), ['method', 'read-only'], id='method-read-only'),
    pytest.param(Parameter('use_sim_time', value=False), ['use_sim_time'], id='use_sim_time'),
]


@pytest.mark.parametrize(('param', 'reason_has'), REFUSED)
def test_refused_live_change_changes_nothing(
    ros_context: Context, param: Parameter, reason_has: list[str]
) -> None:
    rig = LiveRig(ros_context)
    try:
        assert rig.controller is not None
        base = dataclasses.replace(rig.cfg.controller, time_source='lockstep')  # the node's
        j = 10
        got = [rig.step() for _ in range(j)]
        before = rig.get(param.name)
        result = rig.set(param)
        assert not result.successful, f'{param.name} = {param.value!r} was accepted'
        print(f'{param.name} = {param.value!r} refused: {result.reason}')
        for text in reason_has:
            assert text in result.reason, f'{text!r} not in the reason {result.reason!r}'
        after_value = rig.get(param.name)
        assert _same(after_value, before), f'{param.name} changed to {after_value!r}'
        got += [rig.step() for _ in range(10)]
        assert got == offline_steps(base, rig.states, 0, j + 10, {}), (
            'the commands changed after a refused parameter change'
        )
        assert rig.controller.config == base
        assert all(math.isfinite(v) for v in got)
    finally:
        rig.close()


def _same(a: object, b: object) -> bool:
    if isinstance(a, (list, tuple)) or hasattr(a, 'tolist'):
        return list(a) == list(b)  # type: ignore[call-overload]
    return a == b
