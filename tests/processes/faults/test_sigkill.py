"""
Crashes: each node process killed with SIGKILL mid-run, in lockstep and in real time.

Real processes (``python -m <node module> --ros-args ...``, the test's own ROS domain, DDS on
loopback), killed with ``Popen.kill()``. An observer node in the test process subscribes like
any peer and keeps what it received with the (monotonic) time it arrived.

- plant killed, lockstep: the controller says that no state came (wall time; its sim clock has
  stopped) and commands nothing; a restarted plant publishes t = 0 again, the controller resets
  on the stamp going back and the restarted run is the same run as the first, command for
  command;
- plant killed, real time: the controller's state timeout fires, it says so and publishes only
  the safe command; a restarted plant is picked up and control resumes;
- controller killed, real time: the plant's watchdog commands zero drive (torque constant), says
  so; a restarted controller is picked up, the watchdog released, control resumes;
- recorder killed, both modes (a ``hyst run`` parameter file): plant and controller run on
  unharmed, with writer histories that fill with samples the dead recorder never acknowledges;
  ``hyst bag repair`` (the CLI) makes the bag readable by rosbags' AnyReader, mcap's reader
  (with summary) and ``hyst analyze`` (``completed: false``, the t_end the bag reached); the
  bag lost at most one flush interval: everything the recorder had written (its progress lines)
  ``FLUSH_DUE_S`` before the kill is in it, and the last state in it was received by the
  observer at most ``FLUSH_INTERVAL_S + FLUSH_SLACK_S`` before the kill.

Real time runs at 200 Hz (``RT_PERIOD_S``) so that four processes keep their rate on a loaded
2-core machine; lockstep at the paper's 1 kHz (its speed is not the point). Reaction bounds are
the timeouts plus ``SLACK_S``; the measured figures are printed (``pytest -s``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any

from hyst_cli import hyst
import pytest
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
import yaml

from hyst_lab.offline.params import load_run_config
from hyst_lab.ros.run import run_params
from hyst_node_common.dds_env import dds_env
from hyst_node_common.lean_executor import LeanExecutor
from hyst_node_common.topics import COMMAND_TOPIC, CONTROLLER_STATE_TOPIC, STATE_TOPIC

CTRL_TOPIC = CONTROLLER_STATE_TOPIC
REPO_ROOT = Path(__file__).resolve().parents[3]
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
SRC_DIRS = [REPO_ROOT / 'src' / p for p in PACKAGES]
PLANT = 'hyst_sim.plant_node'
CONTROLLER = 'adaptive_ctrl.controller_node'
RECORDER = 'hyst_lab.ros.recorder_node'

LOCKSTEP_DT_NS = 1_000_000  # config/paper.yaml
RT_PERIOD_S = 0.005  # 200 Hz in real time
RT_DT_NS = 5_000_000
COMMAND_TIMEOUT_S = 0.05  # plant watchdog (config/paper.yaml)
STATE_TIMEOUT_S = 0.1  # controller state timeout (config/paper.yaml)
LOCKSTEP_STATE_TIMEOUT_S = 1.0  # controller, lockstep: no state for this long (paper.yaml)
SLACK_S = 0.5  # on top of a timeout: scheduling on a loaded 2-core machine
START_S = 60.0  # bound on a process start (imports, kernel load, discovery)
WAIT_S = 30.0  # bound on anything else awaited
FLUSH_INTERVAL_S = 0.5  # the recorder's flush_interval_s in these tests
# What the observer received but the bag lacks may exceed one flush interval by how far the
# recorder is behind the observer (a few hundred ms on a loaded 2-core machine):
FLUSH_SLACK_S = 1.0
# The recorder's own promise, from its progress lines: what it had written this long before
# the kill is on disk (the flush interval, its take loop's 0.1 s wake-up, log and fsync time).
FLUSH_DUE_S = FLUSH_INTERVAL_S + 0.1 + 0.1
PROGRESS_RE = re.compile(r'\[(\d+\.\d+)\] \[recorder\]: recorder progress: (\d+) messages')
WRITER_DEPTH = 200  # plant and controller history in the recorder tests
AFTER_KILL_S = 1.5  # real time: the run goes on this long after the recorder's kill
SAFE = 0.0  # safe_command (config/paper.yaml)


# -- processes -----------------------------------------------------------------------------
def node_env(domain_id: int) -> dict[str, str]:
    """Return the environment of a node process: the test's domain, DDS on loopback."""
    env = dds_env(LOOPBACK_PROFILE, domain_id)
    env.update(PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
    old = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = os.pathsep.join([str(p) for p in SRC_DIRS] + ([old] if old else []))
    return env


class Proc:
    """A node process (``python -m module --ros-args ...``), its output in ``log_dir/tag.log``."""

    def __init__(self, module: str, args: Sequence[str], domain_id: int, log_dir: Path, tag: str):
        """Start the process."""
        self.tag = tag
        self.log_path = log_dir / f'{tag}.log'
        self._log = self.log_path.open('wb')
        self.ended = False  # killed or interrupted by the test
        self.killed_wall_s = self.reaped_wall_s = float('nan')
        self.popen = subprocess.Popen(
            [sys.executable, '-m', module, '--ros-args', *args],
            env=node_env(domain_id),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=REPO_ROOT,
        )

    def text(self) -> str:
        """Return everything the process wrote so far."""
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def tail(self) -> str:
        """Return the end of the output, for failure messages."""
        return f'--- {self.tag} ---\n{self.text()[-3000:]}'

    def sigkill(self) -> float:
        """SIGKILL the process (Popen.kill), reap it; return the monotonic time of the kill."""
        assert self.popen.poll() is None, f'{self.tag} was not running\n{self.tail()}'
        t = time.monotonic()
        self.ended = True
        self.killed_wall_s = time.time()
        self.popen.kill()
        self.popen.wait(timeout=10.0)
        self.reaped_wall_s = time.time()
        assert self.popen.returncode == -signal.SIGKILL
        return t

    def interrupt(self, timeout_s: float = 10.0) -> int | None:
        """Send SIGINT and wait for the exit; return the exit code (None: killed after all)."""
        self.ended = True
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                return self.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.stop()
                return None
        return self.popen.returncode

    def stop(self) -> None:
        """Kill the process if it still runs (teardown), close its log."""
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(timeout=10.0)
        self._log.close()


def params_args(overrides: dict[str, object]) -> list[str]:
    """Return ``-p name:=value`` arguments (YAML values)."""
    out: list[str] = []
    for name, value in overrides.items():
        text = yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()
        out += ['-p', f'{name}:={text}']
    return out


# -- the observer ----------------------------------------------------------------------------
@dataclass
class Observed:
    """What the observer received: (monotonic receive time, ...) per message."""

    states: list[tuple[float, int, float, float]] = field(default_factory=list)  # t, stamp, q, u
    commands: list[tuple[float, float]] = field(default_factory=list)  # t, v
    # Per command, the publisher's source timestamp (wall clock, ns; the same host's clock).
    command_sources_ns: list[int] = field(default_factory=list)

    def stamps(self, since: float = 0.0) -> list[int]:
        """Return the state stamps received at or after ``since``."""
        return [s for t, s, _, _ in self.states if t >= since]

    def command_values(self, since: float = 0.0, until: float = float('inf')) -> list[float]:
        """Return the commands received in [since, until)."""
        return [v for t, v in self.commands if since <= t < until]

    def published_after(self, wall_s: float) -> list[float]:
        """Return the commands whose publisher stamped them after ``wall_s`` (time.time())."""
        return [
            v
            for (_, v), source_ns in zip(self.commands, self.command_sources_ns)
            if source_ns > wall_s * 1e9
        ]


class Observer(Node):
    """Subscribes /joint_states and the commands (reliable, deep history), keeps everything."""

    def __init__(self, context: Context) -> None:
        """Create the subscriptions."""
        super().__init__('sigkill_observer', context=context)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=30000, reliability=ReliabilityPolicy.RELIABLE
        )
        self.seen = Observed()
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, qos)
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, qos)

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        u = msg.effort[0] if len(msg.effort) else float('nan')
        self.seen.states.append((time.monotonic(), stamp, msg.position[0], u))

    def _on_command(self, msg: Float64MultiArray, info: dict[str, Any]) -> None:
        self.seen.commands.append((time.monotonic(), msg.data[0]))
        self.seen.command_sources_ns.append(int(info['source_timestamp']))


class Rig:
    """The observer on its executor, and the processes started, all stopped on exit."""

    def __init__(self, context: Context, domain_id: int, log_dir: Path) -> None:
        """Create the observer."""
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.executor = LeanExecutor(context=context)
        self.observer = Observer(context)
        self.executor.add_node(self.observer)
        self.procs: list[Proc] = []

    @property
    def seen(self) -> Observed:
        """Return what the observer received."""
        return self.observer.seen

    def start(self, module: str, args: Sequence[str], tag: str) -> Proc:
        """Start a node process."""
        proc = Proc(module, args, self.domain_id, self.log_dir, tag)
        self.procs.append(proc)
        return proc

    def outputs(self) -> str:
        """Return the tails of every process's output."""
        return '\n'.join(p.tail() for p in self.procs)

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> float:
        """Spin until ``predicate()``; return the monotonic time it held. Bounded, named."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            for p in self.procs:
                if not p.ended and p.popen.poll() is not None:
                    raise AssertionError(
                        f'{p.tag} exited with {p.popen.returncode} while waiting for {what}\n'
                        + self.outputs()
                    )
            if time.monotonic() > deadline:
                raise AssertionError(
                    f'timed out after {timeout_s} s waiting for {what}\n{self.outputs()}'
                )
            self.executor.spin_once(timeout_sec=0.005)
        return time.monotonic()

    def spin_for(self, duration_s: float) -> None:
        """Spin for ``duration_s`` of wall time."""
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def alive(self, *procs: Proc) -> None:
        """Assert that these processes still run."""
        for p in procs:
            assert p.popen.poll() is None, f'{p.tag} exited with {p.popen.poll()}\n{p.tail()}'

    def wait_log(self, proc: Proc, text: str, timeout_s: float, after: int = 0) -> float:
        """Spin until ``text`` appears in ``proc``'s output after offset ``after``."""
        return self.spin_until(lambda: text in proc.text()[after:], timeout_s, repr(text))

    def close(self) -> None:
        """Kill what still runs, destroy the observer."""
        for p in self.procs:
            p.stop()
        self.executor.remove_node(self.observer)
        self.observer.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def rig(ros_context: Context, ros_domain_id: int, tmp_path: Path) -> Any:
    r = Rig(ros_context, ros_domain_id, tmp_path)
    try:
        yield r
    finally:
        r.close()


def no_traceback(*procs: Proc) -> None:
    for p in procs:
        assert 'Traceback' not in p.text(), p.tail()


# -- plant killed ------------------------------------------------------------------------------
def test_plant_killed_in_lockstep_controller_says_so_and_a_restarted_plant_runs_again(
    rig: Rig,
) -> None:
    """Lockstep: the controller notices the silence in wall time; a stamp going back resets it."""
    # Command subscribers: the plant and the observer (which sees every command from t = 0).
    ctrl_args = params_args(
        {'use_sim_time': True, 'time_source': 'lockstep', 'wait_for_subscribers': 2}
    )
    ctrl = rig.start(CONTROLLER, ctrl_args, 'controller')
    # Subscribers of /joint_states: the controller and the observer.
    plant_args = params_args({'wait_for_subscribers': 2})
    plant = rig.start(PLANT, plant_args, 'plant1')
    n = 500
    rig.spin_until(lambda: len(rig.seen.states) >= n, START_S, f'{n} lockstep steps')
    first_commands = rig.seen.command_values()
    t_kill = plant.sigkill()
    mark = len(ctrl.text())
    t_said = rig.wait_log(ctrl, 'no new state', LOCKSTEP_STATE_TIMEOUT_S + WAIT_S, mark)
    said_after = t_said - t_kill
    silent = t_said - rig.seen.states[-1][0]  # since the last state (the plant's last step)
    rig.spin_for(0.3)
    commands_after_kill = rig.seen.command_values(since=t_kill + 0.2)
    rig.alive(ctrl)
    # Restart: t = 0 again, the controller resets and runs the same run again.
    states_before = len(rig.seen.states)
    t_restart = time.monotonic()
    plant2 = rig.start(PLANT, plant_args, 'plant2')
    rig.spin_until(
        lambda: len(rig.seen.states) - states_before >= n, START_S, f'{n} steps after restart'
    )
    again = rig.wait_log(ctrl, 'state again', WAIT_S, mark)
    rig.alive(ctrl, plant2)
    second = rig.seen.stamps(since=t_restart)
    second_commands = rig.seen.command_values(since=t_restart)
    print(
        f'lockstep plant killed after {len(first_commands)} steps: controller said so '
        f'{said_after:.3f} s later (timeout {LOCKSTEP_STATE_TIMEOUT_S} s); '
        f'{len(second)} steps after the restart, resumed {again - t_restart:.3f} s after it'
    )
    assert silent >= 0.8 * LOCKSTEP_STATE_TIMEOUT_S, f'said {silent:.3f} s after the last state'
    assert said_after <= LOCKSTEP_STATE_TIMEOUT_S + SLACK_S
    assert commands_after_kill == [], 'commands without a plant state to answer'
    assert 'time went back' in ctrl.text()[mark:] and 'controller reset' in ctrl.text()[mark:]
    assert second == [i * LOCKSTEP_DT_NS for i in range(len(second))], 'a step skipped or doubled'
    m = min(len(first_commands), len(second_commands))
    assert m >= n - 5, f'{len(first_commands)} and {len(second_commands)} commands observed'
    diff = next((i for i in range(m) if first_commands[i] != second_commands[i]), -1)
    assert diff == -1, (
        f'not the same run again: command {diff} of {m}: {first_commands[diff : diff + 3]} '
        f'then {second_commands[diff : diff + 3]}\n{rig.outputs()}'
    )
    no_traceback(ctrl, plant2)


def test_plant_killed_in_real_time_controller_commands_safe_and_resumes(rig: Rig) -> None:
    rate = {'control_period_s': RT_PERIOD_S}
    ctrl = rig.start(CONTROLLER, params_args(rate), 'controller')
    plant_args = params_args({**rate, 'mode': 'realtime'})
    plant = rig.start(PLANT, plant_args, 'plant1')

    def controlling(since: float) -> Callable[[], bool]:
        return lambda: (
            sum(1 for v in rig.seen.command_values(since) if v != SAFE) >= 100
            and rig.seen.commands[-1][1] != SAFE
            and len(rig.seen.stamps(since)) >= 100
        )

    rig.spin_until(controlling(0.0), START_S, '100 control commands and states observed')
    # The mark before the kill: on a loaded machine this process may get the CPU back only
    # after the controller has already said 'stale', and a mark taken then would miss it.
    mark = len(ctrl.text())
    t_kill = plant.sigkill()
    t_last_state = rig.seen.states[-1][0]
    t_said = rig.wait_log(ctrl, 'stale', WAIT_S, mark)
    rig.spin_for(1.0)
    t_end_dead = time.monotonic()
    safe_from = t_kill + STATE_TIMEOUT_S + SLACK_S
    dead = rig.seen.command_values(since=safe_from, until=t_end_dead)
    first_safe = next(t for t, v in rig.seen.commands if t > t_kill and v == SAFE)
    rig.alive(ctrl)
    t_restart = time.monotonic()
    plant2 = rig.start(PLANT, plant_args, 'plant2')
    t_resumed = rig.spin_until(controlling(t_restart), START_S, 'control after the restart')
    rig.wait_log(ctrl, 'control resumed', WAIT_S, mark)
    rig.alive(ctrl, plant2)
    print(
        f'real time, plant killed: safe command {first_safe - t_kill:.3f} s after the kill, '
        f'said {t_said - t_kill:.3f} s after (timeout {STATE_TIMEOUT_S} s); {len(dead)} '
        f'commands while dead, all safe: {set(dead) == {SAFE}}; control again '
        f'{t_resumed - t_restart:.3f} s after the restart'
    )
    # Not before the timeout (measured from the last state seen: a stalled plant's last
    # state may predate the kill), not long after it.
    assert first_safe - t_last_state >= 0.5 * STATE_TIMEOUT_S
    assert first_safe - t_kill <= STATE_TIMEOUT_S + SLACK_S
    assert t_said - t_kill <= STATE_TIMEOUT_S + SLACK_S
    # The safe command at the control rate while no state comes (at least half of it).
    assert len(dead) >= 0.5 * (t_end_dead - safe_from) / RT_PERIOD_S and set(dead) == {SAFE}
    no_traceback(ctrl, plant2)


# -- controller killed -----------------------------------------------------------------------
def test_controller_killed_in_real_time_plant_watchdog_and_restart(rig: Rig) -> None:
    rate = {'control_period_s': RT_PERIOD_S}
    plant = rig.start(PLANT, params_args({**rate, 'mode': 'realtime'}), 'plant')
    ctrl = rig.start(CONTROLLER, params_args(rate), 'controller1')
    rig.spin_until(
        lambda: (
            sum(1 for v in rig.seen.command_values() if v != SAFE) >= 100
            and len(rig.seen.states) >= 100
        ),
        START_S,
        '100 control commands and states observed',
    )
    mark = len(plant.text())
    t_kill = ctrl.sigkill()
    t_said = rig.wait_log(plant, 'watchdog', WAIT_S, mark)
    rig.spin_for(1.0)
    t_end_dead = time.monotonic()
    # Zero drive: v held at 0, so the hysteresis output (the torque, effort) stays constant.
    held = [u for t, _, _, u in rig.seen.states if t_kill + COMMAND_TIMEOUT_S + SLACK_S <= t]
    # Judged on the publisher's stamps: a command sent before the kill may reach a starved
    # observer late, but a reaped process sends nothing.
    commands_dead = rig.seen.published_after(ctrl.reaped_wall_s)
    assert rig.seen.published_after(ctrl.killed_wall_s - 1.0), 'no wall-clock source stamps'
    rig.alive(plant)
    t_restart = time.monotonic()
    ctrl2 = rig.start(CONTROLLER, params_args(rate), 'controller2')
    rig.spin_until(
        lambda: sum(1 for v in rig.seen.command_values(t_restart) if v != SAFE) >= 100,
        START_S,
        '100 control commands after the restart',
    )
    t_released = rig.wait_log(plant, 'watchdog released', WAIT_S, mark)
    rig.spin_for(0.3)
    torque_after = {u for t, _, _, u in rig.seen.states if t > t_released + 0.1}
    rig.alive(plant, ctrl2)
    print(
        f'real time, controller killed: plant watchdog {t_said - t_kill:.3f} s after the kill '
        f'(timeout {COMMAND_TIMEOUT_S} s), torque held at {held[-1]:.4f} over {len(held)} '
        f'states ({t_end_dead - t_kill:.1f} s); released {t_released - t_restart:.3f} s after '
        'the restart'
    )
    assert t_said - t_kill <= COMMAND_TIMEOUT_S + SLACK_S
    assert 'commanding zero' in plant.text()[mark:]
    assert commands_dead == []
    assert len(held) >= 50 and len(set(held)) == 1, 'torque not held constant on zero drive'
    assert len(torque_after) > 10, 'torque not driven again after the restart'
    no_traceback(plant, ctrl2)


# -- recorder killed -------------------------------------------------------------------------
def recorder_run_params(tmp_path: Path, realtime: bool) -> tuple[Path, Path]:
    """Write a ``hyst run`` parameter file for this rig (the observer as a third subscriber)."""
    bag_dir = tmp_path / 'bag'
    params_file = tmp_path / 'run_params.yaml'
    params = run_params(load_run_config(), bag_dir, params_file, realtime)
    plant = params['/plant']['ros__parameters']
    ctrl = params['/controller']['ros__parameters']
    recorder = params['/recorder']['ros__parameters']
    # /joint_states: controller, recorder, observer; /clock (lockstep): the recorder's time
    # source and its recording subscription (no hyst monitor here).
    plant.update(wait_for_subscribers=3, wait_for_clock_subscribers=0 if realtime else 2)
    if realtime:
        plant['control_period_s'] = ctrl['control_period_s'] = RT_PERIOD_S
    # A shallow writer history: it fills with samples the killed recorder never acknowledges
    # within the test's 1.5 s after the kill (a 20 s run fills hyst run's 10000), and the
    # writers must carry on past that.
    plant['qos_depth'] = ctrl['qos_depth'] = WRITER_DEPTH
    recorder['flush_interval_s'] = FLUSH_INTERVAL_S
    recorder['progress_period'] = 0.05  # 'recorder progress: N messages' lines
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    return bag_dir, params_file


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_recorder_killed_run_goes_on_and_bag_repair_loses_at_most_one_flush(
    rig: Rig, tmp_path: Path, mode: str
) -> None:
    realtime = mode == 'realtime'
    bag_dir, params_file = recorder_run_params(tmp_path, realtime)
    pf = ['--params-file', str(params_file)]
    recorder = rig.start(RECORDER, pf, 'recorder')
    ctrl = rig.start(CONTROLLER, pf, 'controller')
    plant = rig.start(PLANT, pf, 'plant')
    dt_ns = RT_DT_NS if realtime else LOCKSTEP_DT_NS
    rig.spin_until(lambda: len(rig.seen.states) >= 200, START_S, 'the run to start')
    rig.spin_for(2.0)  # a few flush intervals
    t_kill = recorder.sigkill()
    mark_p, mark_c = len(plant.text()), len(ctrl.text())
    states_at_kill = [(t, s) for t, s, _, _ in rig.seen.states if t <= t_kill]
    # The run goes on without the recorder, past the point where the writers' histories are
    # full of samples it never acknowledged (the real-time run: AFTER_KILL_S at its rate).
    more = WRITER_DEPTH * 5 if not realtime else int(AFTER_KILL_S / RT_PERIOD_S)
    t_more = rig.spin_until(
        lambda: len(rig.seen.stamps(since=t_kill)) >= more, WAIT_S, f'{more} states after the kill'
    )
    rig.spin_for(0.2)
    received = [t for t, _, _, _ in rig.seen.states if t > t_kill]
    longest_gap = max(b - a for a, b in zip([t_kill, *received], received))
    rig.alive(plant, ctrl)
    plant_after, ctrl_after = plant.text()[mark_p:], ctrl.text()[mark_c:]
    assert plant.interrupt() == 0 and ctrl.interrupt() == 0
    no_traceback(plant, ctrl)
    # Before the repair: no metadata.yaml, the mcap without its summary.
    mcap_path = bag_dir / 'bag_0.mcap'
    assert mcap_path.is_file() and not (bag_dir / 'metadata.yaml').exists()
    out = hyst('bag', 'repair', str(bag_dir))
    assert out.returncode == 0, out.stdout + out.stderr
    # rosbags
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        rb_count = reader.message_count
        conns = [c for c in reader.connections if c.topic in (STATE_TOPIC, CTRL_TOPIC)]
        rb_stamps, ctrl_times = [], []
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == STATE_TOPIC:
                stamp = msg.header.stamp
                rb_stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
            else:
                ctrl_times.append(float(msg.data[0]))  # time_s, the first field
    # mcap, with summary
    from mcap.reader import make_reader

    with open(mcap_path, 'rb') as stream:
        mreader = make_reader(stream)
        summary = mreader.get_summary()
        assert summary is not None and summary.statistics is not None
        mcap_count = summary.statistics.message_count
        mcap_iterated = sum(1 for _ in mreader.iter_messages())
    # hyst analyze
    analysed = hyst('analyze', str(bag_dir), '--json')
    # exit 1: not bounded, which needs a completed run
    assert analysed.returncode == 1 and not analysed.stderr, analysed.stdout + analysed.stderr
    report = json.loads(analysed.stdout)
    assert rb_count == mcap_count == mcap_iterated > 0
    last_stamp = max(rb_stamps)
    # The loss: what the observer received before the kill that is not in the bag.
    received_at = {s: t for t, s in states_at_kill}
    assert last_stamp in received_at, 'the bag has a state the observer never saw'
    lost = sum(1 for _, s in states_at_kill if s > last_stamp)
    gap_s = t_kill - received_at[last_stamp]
    window = [t for t, _ in states_at_kill if t > t_kill - 1.0]
    rate = len(window) / 1.0  # states per wall second just before the kill
    bound = (FLUSH_INTERVAL_S + FLUSH_SLACK_S) * rate
    print(
        f'{mode}: recorder killed; bag {rb_count} messages, last state stamp '
        f'{last_stamp / 1e9:.3f} s; lost {lost} states = {gap_s:.3f} s of wall time before the '
        f'kill (flush interval {FLUSH_INTERVAL_S} s, rate {rate:.0f}/s, bound {bound:.0f}); '
        f'{more} states in {t_more - t_kill:.3f} s after the kill, longest gap '
        f'{longest_gap:.3f} s; analyze: completed {report["completed"]}, t_end {report["t_end_s"]}'
    )
    assert gap_s <= FLUSH_INTERVAL_S + FLUSH_SLACK_S
    assert lost <= bound
    # The recorder's promise: all it had written FLUSH_DUE_S before the kill is in the bag.
    progress = [(float(t), int(n)) for t, n in PROGRESS_RE.findall(recorder.text())]
    due = [n for t, n in progress if t <= recorder.killed_wall_s - FLUSH_DUE_S]
    assert due and rb_count >= due[-1], (rb_count, progress[-30:])
    written_at_kill = progress[-1][1]
    print(
        f'{mode}: the recorder had written {written_at_kill} messages (last progress line '
        f'{recorder.killed_wall_s - progress[-1][0]:.3f} s before the kill), the bag has '
        f'{rb_count}; {due[-1]} written {FLUSH_DUE_S} s before the kill'
    )
    assert report['completed'] is False
    # The real t_end: the controller time the bag reached (one period after its last step).
    reached = ctrl_times[-1] - ctrl_times[0] + dt_ns / 1e9
    assert report['t_end_s'] == pytest.approx(reached, abs=1e-9) and 0.1 < reached < 20.0
    # The run went on unharmed: no error, every step once (lockstep), control at the end.
    # A loaded 2-core machine may still hold a period up long enough for the plant's watchdog
    # or the controller's state timeout (or, in lockstep, its silence warning): each such
    # episode must have ended by itself.
    assert 'ERROR' not in plant_after + ctrl_after, rig.outputs()
    pairs = [
        (plant_after, 'commanding zero (watchdog)', 'watchdog released'),
        (ctrl_after, 'stale (', 'fresh state again'),
        (ctrl_after, 'no new state', 'lockstep: state again'),
    ]
    for text, began, ended in pairs:
        assert text.count(began) == text.count(ended), rig.outputs()
    if realtime:
        tail = rig.seen.command_values(since=t_more - 0.5)
        assert len(tail) >= 0.5 * 0.5 / RT_PERIOD_S and SAFE not in tail[-10:], tail[-20:]
    else:
        stamps = sorted(set(rig.seen.stamps()))
        assert stamps == [i * dt_ns for i in range(len(stamps))], 'a step skipped or doubled'
