"""
Real time across processes: one commander, and a restarted controller takes over.

Real processes (``python -m <node module> --ros-args --params-file config/paper.yaml -p ...``,
the plant with ``mode: realtime``, the controllers with ``time_source: realtime`` (no sim
time), all at 200 Hz so that a loaded 2-core machine holds the rate), in the test's own ROS
domain with DDS on loopback (:class:`node_helpers.NodeProcess`). An observer node in the test
process subscribes to the joint states, the commands and the controllers' ``~/controller_state``
topics and keeps every message with the (wall) time it arrived.

Tracking is judged on the joint states: the position at the state's stamp against the
commanding controller's reference ``zeta_d`` at that time, its rms bounded by
``TRACK_RMS_TOL_RAD`` and its largest value by ``TRACK_MAX_TOL_RAD`` over its control time
``TRACK_WINDOW_S``, or from the observer's first row of the controller when it missed the
start of that window (:func:`tracking_window`); a failure says where in the window the error
was and whether the loop stalled there (:func:`tracking_account`). The controller's
``time_s`` axis is put on the wall clock by the source stamps of its commands (a row and its
command carry the same v), so an observer that falls behind on a loaded machine does not make
the arm look late.

- ``test_restarted_controller_takes_over``: plant and controller A; A tracks; A is SIGKILLed;
  the plant's watchdog trips and commands zero (the torque is held); controller B (same node
  name) starts; within ``APPLY_S`` of the first command of B that reaches the plant (its log
  says the watchdog is released) the plant names /controller its commander again and the torque
  moves (both on the plant's clock: log time, state stamp); B tracks; the plant's stats line
  counts no foreign command (A was dead) and at least one watchdog trip after t = 0. B's first
  command is not taken from the observer: when the observer matches B is its own discovery's
  business (seconds apart from the plant's on a loaded machine, either way).
- ``test_two_controllers_one_commander``: plant and controllers ``controller`` and
  ``controller2`` started together; the plant names one commander, once, warns about the other
  by name, counts foreign commands in its stats line; the arm tracks the commander's reference.
  The plant's ``command_timeout_s`` is ``TWO_CONTROLLERS_TIMEOUT_S`` here: a watchdog trip (a
  0.05 s gap, which a loaded machine does show) releases the commander, and the other
  controller, commanding all along, is applied next (the plant's command gate).

In both, nothing on the topics is ever NaN or Inf, and every process stops on SIGINT with exit
code 0 and no traceback. The measured figures are printed (``pytest -s``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import re
import signal
import time
from typing import Any

from node_helpers import NodeProcess, REPO_ROOT, wait_exit
import numpy as np
import pytest
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hyst_node_common.lean_executor import gid_bytes, LeanExecutor
from hyst_node_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_NODE_NAME,
    CONTROLLER_STATE_RELATIVE,
    STATE_TOPIC,
)

PLANT = 'hyst_sim.plant_node'
CONTROLLER = 'adaptive_ctrl.controller_node'
PARAMS_FILE = REPO_ROOT / 'config' / 'paper.yaml'
PERIOD_S = 0.005  # 200 Hz: held by plant and controllers on a loaded 2-core machine
SECOND_CONTROLLER = f'{CONTROLLER_NODE_NAME}2'
TRACK_WINDOW_S = (2.0, 3.0)  # controller time over which the arm must track (at the latest)
# Bounds on |position - zeta_d| in that window. Offline at 200 Hz (hyst sim, paper.yaml) the
# closed loop gives rms 0.030 and max 0.0505 rad there; with zero command (no controller) the
# arm falls: rms 0.68, max 1.03 rad.
TRACK_RMS_TOL_RAD = 0.1
TRACK_MAX_TOL_RAD = 0.15
MIN_TRACKED = 100  # joint states in the window (200 are published; half must arrive)
START_S = 60.0  # bound on a process start (imports, kernel load, discovery)
WAIT_S = 30.0  # bound on anything else awaited
APPLY_S = 1.0  # a restarted controller's commands are applied within this of its first
DEAD_S = 0.5  # how long the plant runs without a controller
EXIT_S = 15.0  # bound on the exit after SIGINT
# The plant's watchdog in the two-controller test. A trip releases the commander and the next
# publisher to command is applied: with a second controller running, a transient gap of
# paper.yaml's 0.05 s (seen on a loaded 2-core machine) hands the arm to it. That is the
# command gate's release rule, not the one-commander rule under test, so the timeout is made
# longer than the stalls a loaded machine shows (up to about 0.1 s measured).
TWO_CONTROLLERS_TIMEOUT_S = 0.5
STATS_TAG = 'real-time loop stats:'
APPLYING_CONTROLLER = f'realtime: applying commands from /{CONTROLLER_NODE_NAME} only'
WATCHDOG_RELEASED = 'valid command again: watchdog released'
LOG_LINE_RE = re.compile(r'^\[[A-Z]+\] \[(\d+\.\d+)\] \[[^]]+\]: (.*)$')
COMMANDER_RE = re.compile(r'realtime: applying commands from (\S+) only')


def controller_state_topic(node_name: str) -> str:
    """Return the resolved ``~/controller_state`` topic of a controller named ``node_name``."""
    return f'/{node_name}/{CONTROLLER_STATE_RELATIVE.removeprefix("~/")}'


def plant_args(*overrides: str) -> list[str]:
    """Return the plant's arguments: paper.yaml, real time at 200 Hz, ``name:=value`` more."""
    args = ['--ros-args', '--params-file', str(PARAMS_FILE)]
    for item in ('mode:=realtime', f'control_period_s:={PERIOD_S}', *overrides):
        args += ['-p', item]
    return args


def controller_args(node_name: str = CONTROLLER_NODE_NAME) -> list[str]:
    """Return a controller's arguments: paper.yaml, real time (no sim time), 200 Hz."""
    args = ['--ros-args', '--params-file', str(PARAMS_FILE)]
    for item in ('time_source:=realtime', f'control_period_s:={PERIOD_S}'):
        args += ['-p', item]
    if node_name != CONTROLLER_NODE_NAME:
        args += ['-r', f'__node:={node_name}']
    return args


# -- the observer ----------------------------------------------------------------------------
@dataclass
class StateSeen:
    """One joint state as received: arrival (wall) [s], stamp [s], q, dq, u."""

    wall: float
    stamp_s: float
    position: float
    velocity: float
    effort: float


@dataclass
class CommandSeen:
    """One command as received: arrival (wall) [s], data, publisher GID, source stamp [ns]."""

    wall: float
    data: list[float]
    gid: bytes
    source_ns: int


@dataclass
class CtrlRows:
    """One controller's ``~/controller_state`` messages: field names, arrival and data."""

    names: list[str] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)
    rows: list[tuple[float, ...]] = field(default_factory=list)
    run_starts: list[int] = field(default_factory=list)  # row indices where time went back

    def add(self, wall: float, data: Sequence[float], label: str) -> None:
        """Keep one message (``label``: its layout label, the field names)."""
        if not self.names:
            self.names = label.split(',')
        t = self.names.index('time_s')
        if self.rows and data[t] < self.rows[-1][t]:
            self.run_starts.append(len(self.rows))  # a restarted controller
        self.wall.append(wall)
        self.rows.append(tuple(data))

    def runs(self) -> int:
        """Return how many runs the rows hold (a controller's time going back starts one)."""
        return 1 + len(self.run_starts) if self.rows else 0

    def last_run(self) -> CtrlRows:
        """Return the rows since the controller's time last went back (a restarted one's)."""
        i = self.run_starts[-1] if self.run_starts else 0
        return CtrlRows(self.names, self.wall[i:], self.rows[i:])

    def column(self, name: str) -> np.ndarray:
        """Return one field of every row."""
        j = self.names.index(name)
        return np.array([r[j] for r in self.rows])


class Observer(Node):
    """Subscribes states, commands and controller states (reliable, deep), keeps everything."""

    def __init__(self, context: Context, controllers: Sequence[str]) -> None:
        """Create the subscriptions (one controller-state topic per name in ``controllers``)."""
        super().__init__('realtime_observer', context=context)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=30000, reliability=ReliabilityPolicy.RELIABLE
        )
        self.states: list[StateSeen] = []
        self.commands: list[CommandSeen] = []
        self.publisher_names: dict[bytes, str] = {}  # command publisher GID -> node name
        self._lookup_after = 0.0
        self.ctrl: dict[str, CtrlRows] = {name: CtrlRows() for name in controllers}
        self.non_finite: list[str] = []
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, qos)
        self.create_subscription(
            Float64MultiArray,
            COMMAND_TOPIC,
            self._on_command,  # type: ignore[arg-type]
            qos,
        )
        for name in controllers:
            self.create_subscription(
                Float64MultiArray,
                controller_state_topic(name),
                self._ctrl_callback(name),
                qos,
            )

    def _finite(self, what: str, values: Sequence[float]) -> None:
        if not all(math.isfinite(x) for x in values):
            self.non_finite.append(f'{what}: {list(values)[:12]}')

    def _on_state(self, msg: JointState) -> None:
        wall = time.time()
        stamp = msg.header.stamp
        self._finite(STATE_TOPIC, [*msg.position, *msg.velocity, *msg.effort])
        u = msg.effort[0] if len(msg.effort) else float('nan')
        self.states.append(
            StateSeen(wall, stamp.sec + stamp.nanosec / 1e9, msg.position[0], msg.velocity[0], u)
        )

    def _on_command(self, msg: Float64MultiArray, info: dict[str, Any]) -> None:
        # (msg, info): the lean executor adds the publisher GID to the message info.
        self._finite(COMMAND_TOPIC, msg.data)
        gid = info.get('publisher_gid', b'')
        self.commands.append(
            CommandSeen(
                time.time(),
                list(msg.data),
                gid,
                int(info.get('source_timestamp', 0)),
            )
        )
        if gid not in self.publisher_names and time.monotonic() >= self._lookup_after:
            self._lookup_after = time.monotonic() + 0.1  # a graph look-up takes milliseconds
            self.name_publishers()

    def name_publishers(self) -> None:
        """Look the node names of the command publishers up in the graph (by GID)."""
        for ep in self.get_publishers_info_by_topic(COMMAND_TOPIC):
            ns = ep.node_namespace.rstrip('/')
            self.publisher_names[gid_bytes(ep.endpoint_gid)] = f'{ns}/{ep.node_name}'

    def commands_of(self, name: str) -> list[CommandSeen]:
        """Return the commands received from the publisher(s) of node ``name`` (/name)."""
        if any(c.gid not in self.publisher_names for c in self.commands):
            self.name_publishers()
        return [c for c in self.commands if self.publisher_names.get(c.gid) == name]

    def _ctrl_callback(self, name: str) -> Callable[[Float64MultiArray], None]:
        rows = self.ctrl[name]

        def on_ctrl(msg: Float64MultiArray) -> None:
            self._finite(controller_state_topic(name), msg.data)
            rows.add(time.time(), msg.data, msg.layout.dim[0].label)

        return on_ctrl


class Rig:
    """The observer on its executor and the node processes; everything stopped on close."""

    def __init__(
        self, context: Context, domain_id: int, log_dir: Path, controllers: Sequence[str]
    ) -> None:
        """Create the observer (controller-state topics of ``controllers``)."""
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.executor = LeanExecutor(context=context)
        self.observer = Observer(context, controllers)
        self.executor.add_node(self.observer)
        self.procs: list[NodeProcess] = []
        self.killed: set[str] = set()

    def start(self, module: str, args: Sequence[str], tag: str) -> NodeProcess:
        """Start a node process (output in ``log_dir/tag.stdout``/``.stderr``)."""
        proc = NodeProcess(module, args, self.domain_id, self.log_dir, tag)
        self.procs.append(proc)
        return proc

    def outputs(self) -> str:
        """Return the ends of every process's output, for failure messages."""
        return '\n'.join(p.output() for p in self.procs)

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> float:
        """Spin until ``predicate()``; return the monotonic time it held. Bounded, named."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            for p in self.procs:
                if p.tag not in self.killed and p.poll() is not None:
                    raise AssertionError(
                        f'{p.tag} exited with {p.poll()} while waiting for {what}\n'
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

    def wait_log(self, proc: NodeProcess, text: str, timeout_s: float, after: int = 0) -> float:
        """Spin until ``text`` is in ``proc``'s stderr after offset ``after``; return when."""
        return self.spin_until(lambda: text in proc.stderr()[after:], timeout_s, repr(text))

    def wait_tracking_data(self, ctrl: Callable[[], CtrlRows], what: str) -> None:
        """
        Spin until the observer holds the joint states of ``ctrl()``'s tracking window.

        The rows reaching the end of the window do not mean the states did: on a loaded
        machine the observer takes one topic behind another.
        """
        origin: list[float] = []

        def ready() -> bool:
            if not origin:
                try:
                    origin.append(controller_origin(ctrl(), self.observer.commands))
                except AssertionError:
                    return False  # the commands of its rows not all taken yet
            states = self.observer.states
            return bool(states) and states[-1].stamp_s >= origin[0] + tracking_window(ctrl())[1]

        self.spin_until(ready, WAIT_S, f"the joint states to the end of {what}'s window")

    def sigkill(self, proc: NodeProcess) -> float:
        """SIGKILL ``proc`` and reap it; return the monotonic time of the kill."""
        assert proc.poll() is None, f'{proc.tag} was not running\n{proc.output()}'
        self.killed.add(proc.tag)
        t = proc.signal(signal.SIGKILL)
        proc.popen.wait(timeout=10.0)
        assert proc.poll() == -signal.SIGKILL
        return t

    def stop_all(self) -> dict[str, int]:
        """SIGINT every running process, wait for the exits (spinning); return tag -> code."""
        running = [p for p in self.procs if p.poll() is None]
        for p in running:
            p.signal(signal.SIGINT)
        exits = wait_exit(running, EXIT_S, self.executor)
        return {tag: code for tag, (code, _) in exits.items()}

    def close(self) -> None:
        """SIGINT what still runs, then kill it; destroy the observer."""
        try:
            for p in self.procs:
                if p.poll() is None:
                    p.signal(signal.SIGINT)
            deadline = time.monotonic() + EXIT_S
            while time.monotonic() < deadline and any(p.poll() is None for p in self.procs):
                time.sleep(0.05)
        finally:
            for p in self.procs:
                p.kill()
            self.executor.remove_node(self.observer)
            self.observer.destroy_node()
            self.executor.shutdown()


# -- judging ---------------------------------------------------------------------------------
def controller_origin(ctrl: CtrlRows, commands: Sequence[CommandSeen]) -> float:
    """
    Return the wall time of ``ctrl``'s control time 0, from the source stamps of its commands.

    Each step publishes the command v, then the row whose ``v`` field is that command: a row
    and the command of the same value (0, the safe command, left out) give one estimate of
    ``source stamp - time_s``. The median of them does not depend on when the observer took
    the messages (on a loaded machine it may be behind by a second).
    """
    sent = {c.data[0]: c.source_ns / 1e9 for c in commands if len(c.data) == 1 and c.data[0]}
    offsets = [
        sent[v] - t
        for t, v in zip(ctrl.column('time_s'), ctrl.column('v'))
        if float(v) in sent and v != 0.0
    ]
    assert len(offsets) >= MIN_TRACKED, f'only {len(offsets)} rows matched to their commands'
    return float(np.median(offsets))


def tracking_errors(
    states: Sequence[StateSeen], ctrl: CtrlRows, origin_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (controller time [s], |position - zeta_d|) of the joint states in ``ctrl``'s window.

    The reference of ``ctrl`` is interpolated at each state's stamp (the plant's wall time),
    its control time placed on the wall clock at ``origin_s`` (:func:`controller_origin`).
    """
    t_ctrl = ctrl.column('time_s')
    zeta_d = ctrl.column('zeta_d')
    lo, hi = tracking_window(ctrl)
    t_states = np.array([s.stamp_s - origin_s for s in states])
    positions = np.array([s.position for s in states])
    inside = (t_states >= lo) & (t_states <= hi)
    t_in = t_states[inside]
    return t_in, np.abs(positions[inside] - np.interp(t_in, t_ctrl, zeta_d))


def longest_gap(times_s: np.ndarray) -> tuple[float, float]:
    """Return the longest gap between consecutive ``times_s`` and the time it ends at."""
    if len(times_s) < 2:
        return math.nan, math.nan
    gaps = np.diff(times_s)
    i = int(np.argmax(gaps))
    return float(gaps[i]), float(times_s[i + 1])


def tracking_account(
    t_s: np.ndarray,
    errors: np.ndarray,
    ctrl: CtrlRows,
    commands: Sequence[CommandSeen],
    origin_s: float,
) -> str:
    """
    Say where the error of a tracking window came from, for a failure message.

    The error's largest value per tenth of the window, the controller's own ``e_1`` there (the
    error it saw), and the longest gaps in the loop inside the window: between joint-state
    stamps (the plant stalled) and between the source stamps of the controller's commands (the
    controller stalled); a stall of either leaves the arm without fresh torque for its length.
    """
    lo, hi = tracking_window(ctrl)
    edges = np.linspace(lo, hi, 11)
    bins = [
        f'{a:.1f}: {np.max(errors[(t_s >= a) & (t_s < b)], initial=0.0):.3f}'
        for a, b in zip(edges[:-1], edges[1:])
    ]
    t_ctrl = ctrl.column('time_s')
    worst_t = float(t_s[int(np.argmax(errors))])
    e_1 = float(np.interp(worst_t, t_ctrl, ctrl.column('e_1')))
    gap_state, at_state = longest_gap(t_s)
    sent = np.array(sorted(c.source_ns / 1e9 - origin_s for c in commands))
    gap_cmd, at_cmd = longest_gap(sent[(sent >= lo) & (sent <= hi)])
    in_rows = (t_ctrl >= lo) & (t_ctrl <= hi)
    gap_row, at_row = longest_gap(t_ctrl[in_rows])
    return (
        f'worst at controller time {worst_t:.3f} s, where the controller saw e_1 = {e_1:.3f} '
        f'rad; largest error per 0.1 s: {", ".join(bins)}; longest gaps in the window '
        f'(controller time): joint-state stamps {gap_state:.3f} s (ending at {at_state:.3f}), '
        f'command source stamps {gap_cmd:.3f} s (ending at {at_cmd:.3f}), controller rows '
        f'{gap_row:.3f} s (ending at {at_row:.3f})'
    )


def assert_tracks(
    states: Sequence[StateSeen], ctrl: CtrlRows, commands: Sequence[CommandSeen], what: str
) -> tuple[float, float]:
    """Assert the arm tracks ``ctrl``'s reference in its tracking window; return (rms, max)."""
    t_ctrl = ctrl.column('time_s')
    assert np.all(np.diff(t_ctrl) > 0), f'{what}: controller time does not increase'
    origin_s = controller_origin(ctrl, commands)
    t_s, errors = tracking_errors(states, ctrl, origin_s)
    assert len(errors) >= MIN_TRACKED, (
        f'{what}: only {len(errors)} joint states in controller time {tracking_window(ctrl)}'
    )
    rms = float(np.sqrt(np.mean(errors**2)))
    worst = float(np.max(errors))
    account = tracking_account(t_s, errors, ctrl, commands, origin_s)
    print(f'\n{what}: rms {rms:.3f} rad, max {worst:.3f} rad; {account}')
    assert rms <= TRACK_RMS_TOL_RAD and worst <= TRACK_MAX_TOL_RAD, (
        f'{what}: |position - zeta_d| rms {rms:.3f} rad, max {worst:.3f} rad in controller '
        f'time {tracking_window(ctrl)} s (bounds {TRACK_RMS_TOL_RAD}, {TRACK_MAX_TOL_RAD}); '
        f'{account}'
    )
    return rms, worst


def tracking_window(ctrl: CtrlRows) -> tuple[float, float]:
    """
    Return the controller-time window over which the arm must track ``ctrl``'s reference.

    ``TRACK_WINDOW_S``, unless the observer's first row of ``ctrl`` is later than its start:
    then the window of the same length from that row. The observer matches a new controller's
    ``~/controller_state`` by its own discovery, on a loaded machine seconds after the
    controller started (a restarted controller's first rows are lost to it), and a state
    before the first row has no reference to be compared with (interpolation would hold the
    first row's: with rows from 2.26 s that held reference gave 0.134 rad against 0.054 rad
    judged from 2.26 s on).
    """
    lo, hi = TRACK_WINDOW_S
    if not ctrl.rows:
        return lo, hi
    start = max(lo, float(ctrl.rows[0][ctrl.names.index('time_s')]))
    return start, start + (hi - lo)


def window_covered(ctrl: CtrlRows) -> bool:
    """Return True when ``ctrl``'s rows reach the end of its tracking window."""
    return (
        bool(ctrl.rows) and ctrl.rows[-1][ctrl.names.index('time_s')] >= tracking_window(ctrl)[1]
    )


def log_lines(text: str) -> list[tuple[float, str]]:
    """Return (wall time [s], message) of each rcutils log line in ``text``."""
    out = []
    for line in text.splitlines():
        m = LOG_LINE_RE.match(line)
        if m is not None:
            out.append((float(m.group(1)), m.group(2)))
    return out


def first_logged(lines: Sequence[tuple[float, str]], text: str) -> float:
    """Return the wall time of the first line of ``lines`` that contains ``text``."""
    t = next((t for t, msg in lines if text in msg), None)
    assert t is not None, f'{text!r} not logged in {[msg for _, msg in lines]}'
    return t


def command_gaps(commands: Sequence[CommandSeen]) -> str:
    """Return the longest gaps between one publisher's commands: as sent, and as received."""
    if len(commands) < 2:
        return f'{len(commands)} command(s)'
    sent = [c.source_ns / 1e9 for c in commands]
    got = [c.wall for c in commands]
    i = int(np.argmax(np.diff(sent)))
    j = int(np.argmax(np.diff(got)))
    return (
        f'{len(commands)} commands, longest gap as sent {sent[i + 1] - sent[i]:.3f} s '
        f'(ending at {sent[i + 1]:.3f}), as received {got[j + 1] - got[j]:.3f} s '
        f'(ending at {got[j + 1]:.3f})'
    )


def loop_stats(proc: NodeProcess) -> dict[str, Any]:
    """Return the one ``real-time loop stats: {json}`` line of a stopped node."""
    lines = [ln for ln in proc.stderr().splitlines() if STATS_TAG in ln]
    assert len(lines) == 1, f'{proc.tag}: {len(lines)} stats lines\n{proc.output()}'
    stats: dict[str, Any] = json.loads(lines[0].split(STATS_TAG, 1)[1])
    return stats


def assert_clean_stop(exits: dict[str, int], *procs: NodeProcess) -> None:
    """Assert that ``procs`` exited with 0 on SIGINT, without a traceback."""
    for p in procs:
        assert exits.get(p.tag) == 0, f'{p.tag} exit code {exits.get(p.tag)}\n{p.output()}'
        assert 'Traceback' not in p.stderr(), p.output()


def assert_all_finite(rig: Rig) -> None:
    """Assert that the observer never received a NaN or Inf."""
    bad = rig.observer.non_finite
    assert not bad, f'{len(bad)} messages with NaN/Inf, first: {bad[:3]}'


# -- tests -------------------------------------------------------------------------------------
def test_judging_starts_at_the_first_row_the_observer_has() -> None:
    """
    An arm that follows the reference exactly shows no error, though rows begin late.

    The observer's rows of a controller begin at 2.26 s of control time (its discovery came
    late), joint states from 0 s: the window moves to [2.26, 3.26] s and no state is compared
    with a reference the observer does not have. Measured over [2, 3] with the first row's
    reference held before 2.26 s, this exact arm showed 0.11 rad: on top of the loop's own
    0.05 rad, most of the way to the bound.
    """
    origin_s = 1000.0
    period_s = PERIOD_S

    def reference(t_s: float) -> float:
        return 0.5 * math.sin(2.0 * t_s)

    ctrl = CtrlRows()
    commands = []
    for k in range(452, 800):  # control time 2.26 s to 3.995 s
        t_s = k * period_s
        v = 1.0 + k  # distinct, non-zero commands
        ctrl.add(0.0, [t_s, reference(t_s), v], 'time_s,zeta_d,v')
        commands.append(CommandSeen(0.0, [v], b'', round((origin_s + t_s) * 1e9)))
    states = [
        StateSeen(0.0, origin_s + k * period_s, reference(k * period_s), 0.0, 0.0)
        for k in range(800)
    ]
    assert tracking_window(ctrl) == pytest.approx((2.26, 3.26))
    assert window_covered(ctrl)
    assert controller_origin(ctrl, commands) == pytest.approx(origin_s)
    t_s, errors = tracking_errors(states, ctrl, origin_s)
    assert 2.26 <= t_s[0] < 2.26 + period_s and 3.26 - period_s < t_s[-1] <= 3.26
    assert len(errors) >= 199 and float(np.max(errors)) < 1e-5
    old = [s for s in states if 2.0 <= s.stamp_s - origin_s < 2.26]
    held = max(abs(s.position - reference(2.26)) for s in old)
    assert held > 0.11  # what the window [2, 3] would have judged
    # A controller whose rows begin before the window: the window stays TRACK_WINDOW_S.
    early = CtrlRows()
    early.add(0.0, [0.5, 0.0, 1.0], 'time_s,zeta_d,v')
    assert tracking_window(early) == TRACK_WINDOW_S
    assert not window_covered(early)


def test_restarted_controller_takes_over(
    ros_context: Context, ros_domain_id: int, tmp_path: Path
) -> None:
    """A SIGKILLed controller trips the watchdog; a restarted one is applied and tracks."""
    rig = Rig(ros_context, ros_domain_id, tmp_path, [CONTROLLER_NODE_NAME])
    seen = rig.observer
    rows = seen.ctrl[CONTROLLER_NODE_NAME]
    try:
        plant = rig.start(PLANT, plant_args(), 'plant')
        ctrl_a = rig.start(CONTROLLER, controller_args(), 'controller_a')
        rig.spin_until(
            lambda: window_covered(rows),
            START_S + WAIT_S,
            "controller A's rows to the end of its tracking window",
        )
        rig.wait_tracking_data(lambda: rows, 'controller A')
        rms_a, worst_a = assert_tracks(seen.states, rows, seen.commands, 'controller A')
        assert plant.stderr().count(APPLYING_CONTROLLER) == 1, plant.output()

        # Times on the wall clock from here: the plant's log lines, its state stamps and the
        # commands' source stamps are all on it. The observer's arrival times are not used:
        # on a loaded machine it may be behind by a second.
        mark = len(plant.stderr())
        t_kill = time.time()
        rig.sigkill(ctrl_a)
        rig.wait_log(plant, 'commanding zero (watchdog)', WAIT_S, mark)
        rig.spin_for(DEAD_S)
        t_restart = time.time()
        ctrl_b = rig.start(CONTROLLER, controller_args(), 'controller_b')
        rig.spin_until(
            lambda: COMMANDER_RE.search(plant.stderr()[mark:]) is not None,
            START_S,
            'the plant naming its commander again',
        )
        named = COMMANDER_RE.findall(plant.stderr()[mark:])
        assert named == [f'/{CONTROLLER_NODE_NAME}'], (
            f'the plant named {named} its commander, not /{CONTROLLER_NODE_NAME}\n'
            + plant.output()
        )
        rig.spin_until(
            lambda: rows.runs() >= 2 and window_covered(rows.last_run()),
            WAIT_S,
            "controller B's rows to the end of its tracking window",
        )
        rig.wait_tracking_data(rows.last_run, 'controller B')
        rows_b = rows.last_run()
        rms_b, worst_b = assert_tracks(seen.states, rows_b, seen.commands, 'controller B')
        lines = log_lines(plant.stderr()[mark:])
        # The trip that held the arm until B: the last before B's start (a command of A still
        # on its way may come after a first trip and take the released commander back for
        # one more timeout).
        trips = [(t, m) for t, m in lines if 'commanding zero (watchdog)' in m and t < t_restart]
        assert trips, plant.output()
        t_trip, _ = trips[-1]
        # The silent commander is released after realtime_commander_release_s (0.5 s), later
        # than the watchdog, so that a short stall does not hand the arm to another publisher.
        releases = [
            m
            for t, m in lines
            if f'commander /{CONTROLLER_NODE_NAME} silent' in m
            and 'released' in m
            and t < t_restart
        ]
        assert releases, plant.output()
        # B's first command is the first the plant received after B's start (the watchdog
        # released): when the observer sees B's commands depends on its own discovery of B,
        # which may come seconds earlier or later than the plant's.
        t_first_b = first_logged([(t, m) for t, m in lines if t > t_restart], WATCHDOG_RELEASED)
        t_applied = first_logged(lines, APPLYING_CONTROLLER)
        sent_dead = [c for c in seen.commands if t_kill < c.source_ns / 1e9 < t_restart]
        assert sent_dead == [], f'{len(sent_dead)} commands sent while no controller ran'
        # Zero drive: v held at 0, so the torque (the hysteresis output, effort) is held.
        held = [s.effort for s in seen.states if t_trip + 2 * PERIOD_S < s.stamp_s < t_restart]
        assert len(held) >= 20 and len(set(held)) == 1, (
            f'torque not held on zero drive: {len(held)} states, values {sorted(set(held))}'
        )
        t_moved = next(
            (s.stamp_s for s in seen.states if s.stamp_s > t_restart and s.effort != held[0]),
            math.inf,
        )
        t_seen_b = min(
            (c.source_ns / 1e9 for c in seen.commands if c.source_ns / 1e9 > t_restart),
            default=math.nan,
        )

        exits = rig.stop_all()
        assert_clean_stop(exits, plant, ctrl_b)
        stats = loop_stats(plant)
        stats_b = loop_stats(ctrl_b)
        print(
            f'\nA tracked with rms {rms_a:.3f}, max {worst_a:.3f} rad; watchdog '
            f'{trips[0][0] - t_kill:.3f} s after '
            f"A's kill ({len(trips)} trip(s) before B); B's first command at the plant "
            f'{t_first_b - t_restart:.2f} s after its start (first seen by the observer: '
            f'sent {t_seen_b - t_restart:.2f} s after it), '
            f'commander named {t_applied - t_first_b:.3f} s and torque moved '
            f'{t_moved - t_first_b:.3f} s after it; B tracked with rms {rms_b:.3f}, max '
            f'{worst_b:.3f} rad\n'
            f'plant stats {stats}\ncontroller B stats {stats_b}'
        )
        assert t_applied - t_first_b <= APPLY_S, 'the plant did not name B its commander in time'
        assert t_moved - t_first_b <= APPLY_S, "B's commands did not move the torque in time"
        taken = plant.stderr()[mark:].count(APPLYING_CONTROLLER)
        assert taken == 1, f'commander chosen {taken} times after the kill\n{plant.output()}'
        assert stats['foreign_commands'] == 0, f'commands ignored as foreign: {stats}'
        assert stats['watchdog_trips_after_start'] >= 1, stats
        assert stats['started'] is True, stats
        assert_all_finite(rig)
    finally:
        rig.close()


def test_two_controllers_one_commander(
    ros_context: Context, ros_domain_id: int, tmp_path: Path
) -> None:
    """Two controllers at once: the plant applies one, ignores and names the other."""
    names = [CONTROLLER_NODE_NAME, SECOND_CONTROLLER]
    rig = Rig(ros_context, ros_domain_id, tmp_path, names)
    seen = rig.observer
    try:
        plant = rig.start(
            PLANT, plant_args(f'command_timeout_s:={TWO_CONTROLLERS_TIMEOUT_S}'), 'plant'
        )
        ctrls = [rig.start(CONTROLLER, controller_args(n), n) for n in names]
        rig.spin_until(
            lambda: COMMANDER_RE.search(plant.stderr()) is not None,
            START_S,
            'the plant naming its commander',
        )
        match = COMMANDER_RE.search(plant.stderr())
        assert match is not None
        commander = match.group(1).lstrip('/')
        assert commander in names, plant.output()
        other = next(n for n in names if n != commander)
        warning = f'realtime: commands from /{other} ignored: the plant applies commands of '
        rig.wait_log(plant, warning + f'/{commander} only', WAIT_S)
        rows = seen.ctrl[commander]
        rig.spin_until(
            lambda: window_covered(rows),
            WAIT_S,
            f"{commander}'s rows to the end of its tracking window",
        )
        rig.wait_tracking_data(lambda: rows, commander)
        # One commander throughout (a watchdog trip would release it to the other one).
        chosen = COMMANDER_RE.findall(plant.stderr())
        gaps = '\n'.join(f'/{n}: {command_gaps(seen.commands_of("/" + n))}' for n in names)
        assert chosen == [f'/{commander}'], f'commanders chosen: {chosen}\n{gaps}\n{rig.outputs()}'
        rms, worst = assert_tracks(seen.states, rows, seen.commands, commander)
        assert seen.ctrl[other].rows, f'{other} published no controller state'

        exits = rig.stop_all()
        assert_clean_stop(exits, plant, *ctrls)
        stats = loop_stats(plant)
        print(
            f'\ncommander /{commander}, /{other} ignored; tracked with rms {rms:.3f}, max '
            f'{worst:.3f} rad\n'
            f'{gaps}\nplant stats {stats}'
        )
        assert stats['foreign_commands'] > 0, stats
        assert_all_finite(rig)
    finally:
        rig.close()
