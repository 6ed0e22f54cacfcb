"""
SIGINT and SIGTERM stop the node processes cleanly and fast.

The controller (real time, controlling a joint the test publishes) exits with code 0 within a
second of the signal, and the last command it sends is the safe command. The plant exits the
same way, in both modes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
import signal
import time

from node_helpers import NodeProcess, Recorder, spin_for, spin_until, wait_exit
import pytest
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

# A clean exit, not a fast one: the bound only catches a hang (measured 0.1-0.3 s idle, 1.1 s
# with the machine at load 5 on its 2 cores).
EXIT_BOUND_S = 5.0
START_TIMEOUT_S = 30.0
SIGNALS = [pytest.param(signal.SIGINT, id='SIGINT'), pytest.param(signal.SIGTERM, id='SIGTERM')]


def spin_feeding(
    executor: SingleThreadedExecutor,
    peer: Recorder,
    until: Callable[[], bool],
    timeout_s: float,
    what: str,
    proc: NodeProcess,
    exit_expected: bool = False,
) -> None:
    """Spin, publishing a valid joint state every 10 ms, until ``until()``; bounded."""
    deadline = time.monotonic() + timeout_s
    next_send = 0.0
    while not until():
        now = time.monotonic()
        if not exit_expected and proc.poll() is not None:
            raise AssertionError(f'{proc.tag} exited with {proc.poll()}\n{proc.output()}')
        if now > deadline:
            raise AssertionError(
                f'timed out after {timeout_s} s waiting for {what}\n' + proc.output()
            )
        if now >= next_send:
            peer.send_state(None, ['joint1'], [0.3], [0.1])
            next_send = now + 0.01
        executor.spin_once(timeout_sec=0.002)


@pytest.mark.parametrize('signum', SIGNALS)
def test_controller_stops_with_safe_command(
    ros_context: Context, ros_domain_id: int, tmp_path: Path, signum: int
) -> None:
    executor = SingleThreadedExecutor(context=ros_context)
    peer = Recorder(ros_context, commands=True, publish_states=True, name='test_plant')
    executor.add_node(peer)
    proc = None
    try:
        proc = NodeProcess(
            'adaptive_ctrl.controller_node', ['--ros-args'], ros_domain_id, tmp_path, 'controller'
        )
        safe = 0.0

        def controlling() -> bool:
            # 50 control commands so far, and the newest one is a control command too.
            return sum(1 for c in peer.commands if c[0] != safe) >= 50 and peer.commands[-1] != [
                safe
            ]

        spin_feeding(
            executor,
            peer,
            controlling,
            START_TIMEOUT_S,
            '50 control commands from the controller process',
            proc,
        )
        # Fresh state keeps coming until the process is gone, so that the controller never
        # goes stale on its own: the last command must be the one sent on the way out.
        exit_times: list[float] = []

        def exited() -> bool:
            if proc.poll() is None:
                return False
            exit_times.append(time.monotonic())
            return True

        sent = proc.signal(signum)
        spin_feeding(
            executor,
            peer,
            exited,
            10.0,
            'the controller process to exit',
            proc,
            exit_expected=True,
        )
        rc = proc.poll()
        elapsed = exit_times[0] - sent
        spin_for(executor, 0.3)  # take what is still queued
        print(
            f'controller: {signal.Signals(signum).name} -> exit {rc} after {elapsed:.3f} s, '
            f'{len(peer.commands)} commands, last {peer.commands[-1]}'
        )
        assert rc == 0, f'exit code {rc}\n{proc.output()}'
        assert elapsed < EXIT_BOUND_S, f'exit took {elapsed:.3f} s'
        assert peer.commands[-1] == [safe], f'last command {peer.commands[-1]}, not safe'
        assert 'safe command published' in proc.output()
        assert 'Traceback' not in proc.stderr(), proc.output()
    finally:
        if proc is not None:
            proc.kill()
        executor.remove_node(peer)
        peer.destroy_node()
        executor.shutdown()


@pytest.mark.parametrize('signum', SIGNALS)
@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_plant_stops_on_signal(
    ros_context: Context, ros_domain_id: int, tmp_path: Path, mode: str, signum: int
) -> None:
    executor = SingleThreadedExecutor(context=ros_context)
    peer = Recorder(
        ros_context, joint_states=True, clock=True, publish_commands=True, name='test_controller'
    )
    executor.add_node(peer)
    proc = None
    try:
        proc = NodeProcess(
            'hyst_sim.plant_node',
            ['--ros-args', '-p', f'mode:={mode}'],
            ros_domain_id,
            tmp_path,
            'plant',
        )
        # Real time: states flow by themselves. Lockstep: the plant publishes t = 0 once our
        # subscriptions and command publisher are matched, then waits for a command.
        need = 20 if mode == 'realtime' else 1

        def running() -> bool:
            if proc.poll() is not None:
                raise AssertionError(f'plant exited with {proc.poll()}\n{proc.output()}')
            return len(peer.states) >= need

        spin_until(executor, running, START_TIMEOUT_S, f'{need} states from the plant process')
        if mode == 'lockstep':
            peer.send_command([0.1])
            spin_until(executor, lambda: len(peer.states) >= 2, 10.0, 'the lockstep step')
        sent = proc.signal(signum)
        exits = wait_exit([proc], 10.0, executor)
        rc, exited = exits[proc.tag]
        elapsed = exited - sent
        print(f'plant ({mode}): {signal.Signals(signum).name} -> exit {rc} after {elapsed:.3f} s')
        assert rc == 0, f'exit code {rc}\n{proc.output()}'
        assert elapsed < EXIT_BOUND_S, f'exit took {elapsed:.3f} s'
        assert 'Traceback' not in proc.stderr(), proc.output()
    finally:
        if proc is not None:
            proc.kill()
        executor.remove_node(peer)
        peer.destroy_node()
        executor.shutdown()
