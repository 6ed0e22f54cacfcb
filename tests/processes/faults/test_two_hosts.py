"""
Two hosts over a link that fails: the plant on one, the controller on the other.

Two network namespaces joined by a veth pair stand for two machines (``netns.py``): host ``a``
runs the plant and a recorder beside it, host ``b`` the controller (and, in real time, a second
recorder beside the controller, the reference for what the controller published). DDS runs
over the veth link only (a Fast DDS profile per namespace, written here, whitelists that
namespace's veth address; static peers, no multicast); nothing leaves the namespaces.

The link is cut (``ip link set down``) for ``CUT_S`` and restored:

- real time: the controller's state timeout and the plant's watchdog fire within their bounds
  (timeout + ``SLACK_S``), the controller publishes only the safe command (at its rate) and the
  plant holds zero drive (constant torque) while the link is down, and after it returns the
  loop resumes by itself (no restart) and converges again; each bag has every message its host
  published, the other host's messages show the gap in their receive times and arrive after
  the link returns (reliable QoS): none lost while the cut fits the history depth, else only
  messages sent during the cut. Messages are matched across the bags by their send time (the
  DDS source timestamp, the MCAP publish time);
- lockstep: the loop stops during the cut and resumes with no step skipped or doubled (the
  bag's stamps are 0, dt, 2 dt, ...), and the commands equal the offline closed loop.

Where the kernel has ``tc netem``: loss and delay on the link; lockstep delivers everything and
gives the same commands bit for bit as the undisturbed run, real time stays bounded.

Real-time runs use a 200 Hz loop (paper: 1 kHz) so that all processes keep their rate on a
loaded 2-core machine; lockstep runs use the paper's 1 kHz (its speed does not matter).

The profiles use non-blocking UDP sends: with Fast DDS's default blocking sockets a publisher
stalls for up to ~1 s on a dead link (``test_realtime_cut_with_blocking_sends`` measures it).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
import importlib.util
import json
import math
import os
from pathlib import Path
import re
import time
from typing import Any

import netns
from netns import Host, HostProcess, VethPair
import numpy as np
import pytest
import yaml

from hyst_node_common.param_file import node_section, section_key
from hyst_node_common.topics import CLOCK_TOPIC, COMMAND_TOPIC, STATE_TOPIC
from hyst_node_common.topics import CONTROLLER_STATE_TOPIC as CTRL_STATE_TOPIC

REPO_ROOT = Path(__file__).resolve().parents[3]
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')
SRC_DIRS = [REPO_ROOT / 'src' / p for p in PACKAGES]
DEFAULT_PARAMS = REPO_ROOT / 'config' / 'paper.yaml'

TOPIC_TYPES = {
    STATE_TOPIC: 'sensor_msgs/msg/JointState',
    COMMAND_TOPIC: 'std_msgs/msg/Float64MultiArray',
    CTRL_STATE_TOPIC: 'std_msgs/msg/Float64MultiArray',
    CLOCK_TOPIC: 'rosgraph_msgs/msg/Clock',
}

CUT_S = 1.5  # how long the link is down
SLACK_S = 0.5  # allowance on every timing bound (a loaded 2-core machine)
RESUME_S = 2.0  # the loop must have resumed this long after the link is back
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
RT_RATE_HZ = 200.0
RT_CUT_AT_S = 3.0  # real time: cut this long after the plant starts ...
RT_STEPS = 1800  # ... of a 9 s run (the plant stops itself after RT_STEPS periods)
LS_STEPS = 4000  # lockstep: 4 s of simulated time at 1 kHz
LS_CUT_AT_SIM_S = 1.0  # lockstep: cut once the plant reports this simulated time
NETEM_LOSS_PERCENT = 5.0
NETEM_DELAY_MS = 5.0
NETEM_LS_STEPS = 600
TOL = 1e-9  # lockstep run vs offline closed loop (as tests/nodes)
E1_CONVERGED_RAD = 0.3  # real time: |e_1| bound once the loop has converged again
E1_BOUNDED_RAD = 0.5  # real time with netem: |e_1| bound after the first 2 s (clean: ~0.08)

TIMEOUT = (
    pytest.mark.timeout(240)
    if importlib.util.find_spec('pytest_timeout') is not None
    else pytest.mark.ros
)
pytestmark = [pytest.mark.ros, TIMEOUT]


# -- fixtures ------------------------------------------------------------------------------
@pytest.fixture
def pair(request: pytest.FixtureRequest) -> Iterator[VethPair]:
    """Yield a fresh veth pair between two namespaces; skip where namespaces are refused."""
    reason = netns.unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    netns.remove_stale_namespaces()
    veth = VethPair()
    request.addfinalizer(veth.destroy)  # even if create() fails half-way
    try:
        veth.create()
    except netns.NetnsUnavailable as exc:
        pytest.skip(str(exc))
    yield veth


def require_netem(veth: VethPair) -> None:
    """Skip (with the kernel's reason) unless netem qdiscs can be put on the link."""
    reason = veth.netem_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)


# -- logs ----------------------------------------------------------------------------------
LOG_LINE = re.compile(r'^\[(\w+)\] \[(\d+(?:\.\d+)?)\] \[([^\]]+)\]: (.*)$')


@dataclass(frozen=True)
class LogLine:
    """One rcutils console line: severity, wall time [s], logger name, message."""

    severity: str
    t: float
    name: str
    message: str


def parse_log(text: str) -> list[LogLine]:
    """Return the rcutils lines of a node's output (other lines are skipped)."""
    out = []
    for line in text.splitlines():
        m = LOG_LINE.match(line.strip())
        if m:
            out.append(LogLine(m.group(1), float(m.group(2)), m.group(3), m.group(4)))
    return out


def events(
    lines: Sequence[LogLine], on: Callable[[str], bool], off: Callable[[str], bool]
) -> list[tuple[float, bool]]:
    """Return (wall time, active) for every line that switches a condition on or off."""
    out = []
    for line in lines:
        if on(line.message):
            out.append((line.t, True))
        elif off(line.message):
            out.append((line.t, False))
    return out


def active_at(evs: Sequence[tuple[float, bool]], t: float) -> bool:
    """Return whether the condition was on at wall time ``t`` (off before any event)."""
    state = False
    for te, on in evs:
        if te > t:
            break
        state = on
    return state


def watchdog_trip(msg: str) -> bool:
    """Match the plant's watchdog line (zero drive)."""
    return 'watchdog' in msg and 'zero' in msg and 'releas' not in msg


def watchdog_release(msg: str) -> bool:
    """Match the plant's line when a valid command releases the watchdog."""
    return 'watchdog' in msg and 'releas' in msg


def controller_stale(msg: str) -> bool:
    """Match the controller's state-timeout line (safe command)."""
    return 'stale' in msg and 'safe command' in msg


def controller_resumed(msg: str) -> bool:
    """Match the controller's line when fresh state returns."""
    return 'resumed' in msg or 'fresh state' in msg


# -- bags ----------------------------------------------------------------------------------
@dataclass
class BagData:
    """
    The recorded topics of one bag as arrays, in the order the recorder wrote them.

    ``*_log``: the recorder's receive time; ``*_pub``: the publisher's send time (DDS source
    timestamp, the MCAP publish time); both ns on the wall clock.
    """

    path: Path
    state_log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state_pub: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state_stamp: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # q, dq, effort u
    cmd_log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cmd_pub: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cmd: list[tuple[float, ...]] = field(default_factory=list)
    ctrl_log: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ctrl_pub: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ctrl_names: list[str] = field(default_factory=list)
    ctrl: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    clock: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def ctrl_field(self, name: str) -> np.ndarray:
        """Return one field of every controller_state row."""
        return self.ctrl[:, self.ctrl_names.index(name)]

    @property
    def cmd_values(self) -> np.ndarray:
        """Return the first value of every command (the nodes handle one joint)."""
        return np.array([c[0] if c else math.nan for c in self.cmd])


def read_bag(path: Path) -> BagData:
    """
    Read a rosbag2 MCAP bag: records with the mcap reader, messages with rosbags' typestore.

    The mcap reader gives each message's publish time (rosbags' readers give the log time
    only); the Jazzy typestore of rosbags decodes the CDR. Files in name order, records in
    file order (the recorder's write order).
    """
    from mcap.reader import make_reader
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    rows: dict[str, list[Any]] = {t: [] for t in TOPIC_TYPES}
    data = BagData(path)
    files = sorted(path.glob('*.mcap'))
    assert files, f'no .mcap file in {path}'
    for file in files:
        with file.open('rb') as f:
            for _, channel, rec in make_reader(f).iter_messages(log_time_order=False):
                topic = channel.topic
                if topic not in rows:
                    continue
                msg = store.deserialize_cdr(rec.data, TOPIC_TYPES[topic])
                times = (rec.log_time, rec.publish_time)
                if topic == STATE_TOPIC:
                    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    rows[topic].append(
                        (*times, stamp, msg.position[0], msg.velocity[0], msg.effort[0])
                    )
                elif topic == COMMAND_TOPIC:
                    rows[topic].append((*times, tuple(float(x) for x in msg.data)))
                elif topic == CTRL_STATE_TOPIC:
                    if not data.ctrl_names:
                        data.ctrl_names = msg.layout.dim[0].label.split(',')
                    rows[topic].append((*times, [float(x) for x in msg.data]))
                else:
                    rows[topic].append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def col(topic: str, i: int) -> np.ndarray:
        return np.array([r[i] for r in rows[topic]], dtype=np.int64)

    st = rows[STATE_TOPIC]
    data.state_log, data.state_pub, data.state_stamp = (col(STATE_TOPIC, i) for i in range(3))
    data.state = np.array([r[3:] for r in st], dtype=float).reshape(-1, 3)
    data.cmd_log, data.cmd_pub = col(COMMAND_TOPIC, 0), col(COMMAND_TOPIC, 1)
    data.cmd = [r[2] for r in rows[COMMAND_TOPIC]]
    data.ctrl_log, data.ctrl_pub = col(CTRL_STATE_TOPIC, 0), col(CTRL_STATE_TOPIC, 1)
    data.ctrl = np.array([r[2] for r in rows[CTRL_STATE_TOPIC]], dtype=float)
    data.clock = np.array(rows[CLOCK_TOPIC], dtype=np.int64)
    return data


def ns(t_s: float) -> int:
    """Return integer nanoseconds of a wall time in seconds."""
    return int(round(t_s * 1e9))


def in_window(log_ns: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Return the mask of log times within [t0, t1] (wall seconds)."""
    return (log_ns >= ns(t0)) & (log_ns <= ns(t1))


# -- one run over the link -----------------------------------------------------------------
@dataclass
class LinkTimes:
    """Wall times (time.time) of the run's events."""

    plant_start: float = 0.0
    cut: float = 0.0  # the link was down by then
    restore_begin: float = 0.0  # still down until here
    restore: float = 0.0  # up again, both ends with carrier
    plant_exit: float = 0.0


@dataclass
class RunResult:
    """What one run left: bags, logs, event times, configuration."""

    bag_a: BagData
    bag_b: BagData | None
    logs: dict[str, list[LogLine]]
    raw_logs: dict[str, str]
    times: LinkTimes
    params: dict[str, Any]


SECTIONS_WITH_PERIOD = ('/**', '/plant', '/controller')


def control_period_s(params: dict[str, Any]) -> float:
    """Return the control period of a parameter file (the plant's, or the shared one)."""
    sections = {name: body.get('ros__parameters', {}) for name, body in params.items()}
    return float(node_section(sections, '/plant')['control_period_s'])


def set_control_period(params: dict[str, Any], period_s: float) -> None:
    """Set the control period wherever the file defines it (as a period or as a rate)."""
    placed = False
    for section in SECTIONS_WITH_PERIOD:
        values = params.get(section, {}).get('ros__parameters', {})
        if 'control_period_s' in values:
            values['control_period_s'] = period_s
            placed = True
        if 'control_rate_hz' in values:
            values['control_rate_hz'] = 1.0 / period_s
    if not placed:
        params['/plant']['ros__parameters']['control_period_s'] = period_s


def run_params(
    mode: str, steps: int, rate_hz: float | None, realtime_b_recorder: bool
) -> dict[str, Any]:
    """Return config/paper.yaml with the overrides of one run (and no recorder section)."""
    params: dict[str, Any] = {
        section_key(k): v for k, v in yaml.safe_load(DEFAULT_PARAMS.read_text()).items()
    }
    plant = params['/plant']['ros__parameters']
    ctrl = params['/controller']['ros__parameters']
    realtime = mode == 'realtime'
    recorders = 2 if realtime_b_recorder else 1
    if rate_hz is not None:
        set_control_period(params, 1.0 / rate_hz)
    # Lockstep: state subscribers = controller + recorder; /clock: the recorder records it.
    # Real time: the plant starts when controller and recorders subscribe; the controller
    # when the plant and the recorders subscribe to its commands and the recorders to its state.
    plant.update(
        mode=mode,
        stop_after_steps=steps,
        wait_for_subscribers=1 + recorders,
        wait_for_clock_subscribers=0 if realtime else 1,
        progress_log_period_s=0.5 if realtime else 0.1,
    )
    ctrl.update(
        use_sim_time=not realtime,
        time_source='realtime' if realtime else 'lockstep',
        wait_for_subscribers=1 + recorders,
        wait_for_state_subscribers=recorders,
    )
    return params


def recorder_params(
    params: dict[str, Any], bag_dir: Path, topics: Sequence[str]
) -> dict[str, Any]:
    """Return ``params`` with a /recorder section recording ``topics`` to ``bag_dir``."""
    out = json.loads(json.dumps(params))
    qos_depth = max(1000, int(params['/plant']['ros__parameters'].get('qos_depth', 1000)))
    # Log time on the wall clock (no use_sim_time) in both modes: the bag shows the gap.
    out['/recorder'] = {
        'ros__parameters': {
            'output_dir': str(bag_dir),
            'topics': [f'{t}:{TOPIC_TYPES[t]}' for t in topics],
            'qos_depth': qos_depth,
        }
    }
    return out


class TwoHostRun:
    """Plant + recorder on host a, controller (+ recorder in real time) on host b."""

    def __init__(
        self, veth: VethPair, tmp: Path, domain_id: int, tag: str, non_blocking_send: bool = True
    ) -> None:
        """Prepare the run directory (``non_blocking_send``: see Host.fastdds_profile)."""
        self.non_blocking_send = non_blocking_send
        self.veth = veth
        self.dir = tmp / tag
        self.dir.mkdir(parents=True)
        self.domain_id = domain_id
        self.procs: dict[str, HostProcess] = {}
        self.times = LinkTimes()

    def _env(self, host: Host) -> dict[str, str]:
        profile = self.dir / f'fastdds_{host.netns}.xml'
        if not profile.exists():
            profile.write_text(host.fastdds_profile(self.non_blocking_send))
        return netns.host_env(os.environ, profile, self.domain_id, SRC_DIRS)

    def _start(self, host: Host, tag: str, module: str, params: dict[str, Any]) -> None:
        path = self.dir / f'{tag}_params.yaml'
        path.write_text(yaml.safe_dump(params, sort_keys=False))
        self.procs[tag] = HostProcess(
            host,
            module,
            ['--ros-args', '--params-file', str(path)],
            self._env(host),
            self.dir / f'{tag}.log',
            REPO_ROOT,
            tag,
        )

    def _outputs(self) -> str:
        return '\n'.join(p.output() for p in self.procs.values())

    def _check_alive(self, except_: Sequence[str] = ()) -> None:
        for tag, p in self.procs.items():
            if tag not in except_ and p.poll() is not None:
                raise AssertionError(f'{tag} exited early with {p.poll()}\n{self._outputs()}')

    def _wait_log(
        self, tag: str, predicate: Callable[[str], bool], timeout_s: float, what: str
    ) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate(self.procs[tag].log()):
            self._check_alive()
            if time.monotonic() > deadline:
                raise AssertionError(
                    f'timed out after {timeout_s} s waiting for {what}\n' + self._outputs()
                )
            time.sleep(0.005)

    def run(
        self,
        mode: str,
        steps: int,
        rate_hz: float | None,
        cut_when: Callable[[TwoHostRun], bool] | None,
        timeout_s: float,
    ) -> RunResult:
        """
        Run ``steps`` periods; cut the link for ``CUT_S`` once ``cut_when(self)`` is true.

        The plant stops by itself after ``steps``; then the controller and the recorders are
        stopped with SIGINT (recorders last) and the bags are read.
        """
        realtime = mode == 'realtime'
        params = run_params(mode, steps, rate_hz, realtime_b_recorder=realtime)
        a, b = self.veth.a, self.veth.b
        topics_a = [STATE_TOPIC, COMMAND_TOPIC, CTRL_STATE_TOPIC] + (
            [] if realtime else [CLOCK_TOPIC]
        )
        try:
            self._start(
                a,
                'recorder_a',
                'hyst_lab.ros.recorder_node',
                recorder_params(params, self.dir / 'bag_a', topics_a),
            )
            if realtime:
                self._start(
                    b,
                    'recorder_b',
                    'hyst_lab.ros.recorder_node',
                    recorder_params(
                        params, self.dir / 'bag_b', [STATE_TOPIC, COMMAND_TOPIC, CTRL_STATE_TOPIC]
                    ),
                )
            self._start(b, 'controller', 'adaptive_ctrl.controller_node', params)
            self._start(a, 'plant', 'hyst_sim.plant_node', params)
            started = 'first valid command from' if realtime else 'publishing t = 0'  # t = 0
            self._wait_log(
                'plant',
                lambda text: started in text,
                START_TIMEOUT_S,
                'the plant to start (discovery over the veth link)',
            )
            self.times.plant_start = time.time()
            deadline = time.monotonic() + timeout_s
            plant = self.procs['plant']
            while plant.poll() is None:
                self._check_alive(except_=('plant',))
                if time.monotonic() > deadline:
                    raise AssertionError(
                        f'run did not finish within {timeout_s} s\n' + self._outputs()
                    )
                if cut_when is not None and not self.times.cut and cut_when(self):
                    self.times.cut = self.veth.cut()
                if (
                    self.times.cut
                    and not self.times.restore
                    and time.time() >= self.times.cut + CUT_S
                ):
                    self.times.restore_begin = time.time()
                    self.times.restore = self.veth.restore()
                time.sleep(0.002)
            self.times.plant_exit = time.time()
            if self.times.cut and not self.times.restore:
                self.times.restore_begin = time.time()
                self.times.restore = self.veth.restore()
            assert plant.poll() == 0, f'plant exit code {plant.poll()}\n{self._outputs()}'
            if cut_when is not None:
                assert self.times.cut and self.times.restore_begin < self.times.plant_exit, (
                    'the run ended before the link came back: the cut was not mid-run\n'
                    + self._outputs()
                )
            time.sleep(0.3)  # the controller's last commands reach the recorders
            codes = {'controller': self.procs['controller'].interrupt(STOP_TIMEOUT_S)}
            time.sleep(0.3)
            for tag in ('recorder_a', 'recorder_b'):
                if tag in self.procs:
                    codes[tag] = self.procs[tag].interrupt(STOP_TIMEOUT_S)
            assert all(c == 0 for c in codes.values()), f'exit codes {codes}\n' + self._outputs()
        finally:
            for p in self.procs.values():
                p.kill()
        raw = {tag: p.log() for tag, p in self.procs.items()}
        for tag, text in raw.items():
            assert 'Traceback' not in text, f'{tag} raised\n{text[-4000:]}'
        return RunResult(
            bag_a=read_bag(self.dir / 'bag_a'),
            bag_b=read_bag(self.dir / 'bag_b') if realtime else None,
            logs={tag: parse_log(text) for tag, text in raw.items()},
            raw_logs=raw,
            times=self.times,
            params=params,
        )

    # -- cut triggers ---------------------------------------------------------------------
    @staticmethod
    def after_wall(seconds: float) -> Callable[[TwoHostRun], bool]:
        """Cut ``seconds`` after the plant started."""
        return lambda run: time.time() >= run.times.plant_start + seconds

    @staticmethod
    def at_sim_time(t_s: float) -> Callable[[TwoHostRun], bool]:
        """Cut once the plant's progress log reports simulated time ``t_s``."""

        def due(run: TwoHostRun) -> bool:
            marks = re.findall(r'sim time (\d+\.\d+) s', run.procs['plant'].log())
            return bool(marks) and float(marks[-1]) >= t_s

        return due


# -- checks shared by the tests ------------------------------------------------------------
def lost_across_link(
    name: str,
    local_pub: np.ndarray,
    local: Sequence[Any],
    remote_pub: np.ndarray,
    remote: Sequence[Any],
) -> np.ndarray:
    """
    Return the send times of the messages that the bag across the link lacks.

    Messages are matched by their send time (the DDS source timestamp, the same in both
    bags); every message of the remote bag must be in the local one (beside the publisher),
    identical and in the same order.
    """
    assert np.all(np.diff(local_pub) > 0), f'{name}: send times not increasing'
    assert np.all(np.diff(remote_pub) > 0), f'{name}: received out of order or twice'
    idx = np.searchsorted(local_pub, remote_pub)
    found = (idx < len(local_pub)) & (local_pub[np.minimum(idx, len(local_pub) - 1)] == remote_pub)
    assert found.all(), f'{name}: {int(np.sum(~found))} received messages were never sent'
    differ = [k for k, i in enumerate(idx) if tuple(local[i]) != tuple(remote[k])]
    assert not differ, f'{name}: {len(differ)} messages changed on the way'
    lost = np.ones(len(local_pub), dtype=bool)
    lost[idx] = False
    return local_pub[lost]


def assert_lockstep_complete(
    bag: BagData, steps: int, dt_ns: int, recorder_log: Sequence[LogLine] = ()
) -> None:
    """
    Assert stamps 0, dt, ..., steps dt exactly once each (states, clock, controller).

    A failure names the missing and doubled stamps, and quotes the recorder's count of
    publisher sequence gaps (messages dropped before the recorder took them), which tells a
    recorder that fell behind from a loop that skipped a step.
    """
    expected = np.arange(steps + 1, dtype=np.int64) * dt_ns
    gaps = [ln.message for ln in recorder_log if 'sequence gap' in ln.message]
    for name, stamps in (('joint_states', bag.state_stamp), ('/clock', bag.clock)):
        if np.array_equal(stamps, expected):
            continue
        uniq, counts = np.unique(stamps, return_counts=True)
        missing = np.setdiff1d(expected, uniq)
        raise AssertionError(
            f'{name} stamps are not 0..{steps} x dt: {len(stamps)} messages, '
            f'{len(missing)} missing (first at {missing[:5] / 1e9} s), '
            f'{int(np.sum(counts - 1))} doubled; recorder: {gaps or "no sequence gaps"}'
        )
    t_ctrl = bag.ctrl_field('time_s')
    n = len(t_ctrl)
    assert n >= steps, f'{n} controller_state messages for {steps} steps'
    assert np.array_equal(t_ctrl, np.arange(n, dtype=np.int64) * dt_ns / 1e9), (
        'controller_state time_s skips or repeats a step'
    )
    assert len(bag.cmd) >= steps, f'{len(bag.cmd)} commands for {steps} steps'


def offline_commands(params: dict[str, Any], steps: int, tmp: Path) -> np.ndarray:
    """Return the offline closed loop's commands v for the run's parameters (no ROS)."""
    from oracle.closed_loop import simulate

    from hyst_lab.offline.params import load_run_config

    config = {
        k: v
        for k, v in json.loads(json.dumps(params)).items()
        if k in ('/**', '/plant', '/controller', '/experiment', '/**/plant', '/**/controller')
    }
    for section in config.values():
        section['ros__parameters'].pop('use_sim_time', None)  # the node's, not the config's
    path = tmp / 'offline_params.yaml'
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    cfg = load_run_config(path)  # the project's own reading of the file (sections, defaults)
    ref = simulate(cfg, t_end_s=steps * control_period_s(params))
    assert ref.completed and len(ref.v) == steps, ref.note
    return np.asarray(ref.v)


def backlash_zero(params: dict[str, Any], u0: float, v0: float) -> float:
    """Return the torque after the hysteresis input moves from ``v0`` to 0 (watchdog)."""
    from hyst_sim.hysteresis import HysteresisParams
    from hyst_sim.models.backlash import backlash_map

    p = params['/plant']['ros__parameters']
    hp = HysteresisParams(
        m=float(p['hysteresis_m']), gamma=float(p['hysteresis_gamma']), c=float(p['hysteresis_c'])
    )
    return backlash_map(hp, u0, v0, 0.0)


# -- real time -----------------------------------------------------------------------------
def test_realtime_link_cut(pair: VethPair, tmp_path: Path, ros_domain_id: int) -> None:
    run = TwoHostRun(pair, tmp_path, ros_domain_id, 'realtime_cut')
    res = run.run(
        'realtime',
        RT_STEPS,
        RT_RATE_HZ,
        TwoHostRun.after_wall(RT_CUT_AT_S),
        timeout_s=RT_STEPS / RT_RATE_HZ + 30.0,
    )
    t = res.times
    a, b = res.bag_a, res.bag_b
    assert b is not None
    plant_p = res.params['/plant']['ros__parameters']
    ctrl_p = res.params['/controller']['ros__parameters']
    cmd_timeout = float(plant_p['command_timeout_s'])
    state_timeout = float(ctrl_p['state_timeout_s'])
    safe = float(ctrl_p['safe_command'])

    # Timeouts fire within their bounds and hold until the link is back.
    trips = events(res.logs['plant'], watchdog_trip, watchdog_release)
    stale = events(res.logs['controller'], controller_stale, controller_resumed)
    wd_bound, stale_bound = t.cut + cmd_timeout + SLACK_S, t.cut + state_timeout + SLACK_S
    assert active_at(trips, wd_bound), (
        f'plant watchdog not active {cmd_timeout} + {SLACK_S} s after the cut: {trips}'
    )
    assert active_at(stale, stale_bound), (
        f'controller not stale {state_timeout} + {SLACK_S} s after the cut: {stale}'
    )
    assert not [e for e in trips if wd_bound <= e[0] <= t.restore_begin and not e[1]], (
        f'watchdog released while the link was down: {trips}'
    )
    assert not [e for e in stale if stale_bound <= e[0] <= t.restore_begin and not e[1]], (
        f'controller resumed while the link was down: {stale}'
    )
    # ... and clear by themselves once it is back (no restart).
    released = [te for te, on in trips if not on and t.restore_begin <= te]
    resumed = [te for te, on in stale if not on and t.restore_begin <= te]
    assert released and released[0] <= t.restore + RESUME_S, f'watchdog not released: {trips}'
    assert resumed and resumed[0] <= t.restore + RESUME_S, f'controller not resumed: {stale}'
    # What the cut held up arrives in a burst once the link is back: judged by its stamps
    # (state_age_from: stamp), the controller reports it late and does not control on it.
    late_lines = [
        ln
        for ln in res.logs['controller']
        if 'old on arrival' in ln.message and ln.t >= t.restore_begin - SLACK_S
    ]
    # The controller's real-time input is a shallow history drained to the newest state
    # (realtime_input_depth): the held-up burst may be overtaken there by fresh states and
    # never arrive to be judged; when some of it arrives, it is reported late (not used).
    late_reported_s = late_lines[0].t - t.restore if late_lines else math.nan
    first_trip = min((te for te, on in trips if on and te >= t.cut - SLACK_S), default=math.nan)
    first_stale = min((te for te, on in stale if on and te >= t.cut - SLACK_S), default=math.nan)

    # Each bag has every message its host published (local, no link in between); the bag
    # across the link has them all too, in order: reliable QoS delivered what the cut held up
    # (when that exceeds the history depth, KEEP_LAST drops the oldest: one block, within the
    # cut). Windows are on the publishers' send times (a recorder may lag), and the
    # controller's messages are compared up to the plant's exit (the controller runs on).
    n_cmd, n_cmd_a = (int(np.sum(x <= ns(t.plant_exit))) for x in (b.cmd_pub, a.cmd_pub))
    n_ctrl, n_ctrl_a = (int(np.sum(x <= ns(t.plant_exit))) for x in (b.ctrl_pub, a.ctrl_pub))
    depth = int(res.params['/plant']['ros__parameters']['qos_depth'])
    lossless = RT_RATE_HZ * CUT_S < 0.8 * depth  # all that the cut holds up fits the history
    missing = {}
    for name, local_pub, local, remote_pub, remote in (
        (
            STATE_TOPIC,
            a.state_pub,
            np.column_stack([a.state_stamp, a.state]),
            b.state_pub,
            np.column_stack([b.state_stamp, b.state]),
        ),
        (COMMAND_TOPIC, b.cmd_pub[:n_cmd], b.cmd, a.cmd_pub[:n_cmd_a], a.cmd),
        (CTRL_STATE_TOPIC, b.ctrl_pub[:n_ctrl], b.ctrl, a.ctrl_pub[:n_ctrl_a], a.ctrl),
    ):
        lost = lost_across_link(name, local_pub, local, remote_pub, remote)
        missing[name] = len(lost)
        if len(lost):
            assert not lossless, (
                f'{name}: {len(lost)} messages lost ({RT_RATE_HZ * CUT_S:.0f} '
                f'sent in the cut, history depth {depth})'
            )
            t0, t1 = lost.min() / 1e9 - t.cut, lost.max() / 1e9 - t.restore_begin
            assert t0 >= -SLACK_S and t1 <= SLACK_S, (
                f'{name}: messages lost outside the cut (from {t0:+.3f} s after the cut to '
                f'{t1:+.3f} s after the restore)'
            )
    if lossless:  # nor did a recorder drop anything (its sequence-gap count at close)
        for tag in ('recorder_a', 'recorder_b'):
            gaps = [ln.message for ln in res.logs[tag] if 'sequence gap' in ln.message]
            assert not gaps, f'{tag}: {gaps}'
    assert np.all(np.diff(a.state_stamp) > 0), 'joint_states stamps not increasing'
    # The plant kept its rate throughout, also while the link was down (after its start-up:
    # its first state goes out before its loop thread starts).
    running = a.state_stamp >= a.state_stamp[0] + ns(1.0)
    gaps_ms = np.diff(a.state_stamp[running]) / 1e6
    assert gaps_ms.max() < 1e3 * SLACK_S, f'the plant paused {gaps_ms.max():.0f} ms'
    t_run = (a.state_stamp[-1] - a.state_stamp[0]) / 1e9
    assert t_run >= RT_STEPS / RT_RATE_HZ - SLACK_S, f'{RT_STEPS} periods in {t_run:.2f} s'

    # The gap: nothing sent while the link was down arrived before it came back; what was
    # sent meanwhile arrived afterwards.
    down0, down1 = t.cut + SLACK_S / 10, t.restore_begin
    for name, local_pub, remote_pub, remote_log in (
        (STATE_TOPIC, a.state_pub, b.state_pub, b.state_log),
        (COMMAND_TOPIC, b.cmd_pub, a.cmd_pub, a.cmd_log),
        (CTRL_STATE_TOPIC, b.ctrl_pub, a.ctrl_pub, a.ctrl_log),
    ):
        assert in_window(local_pub, down0, down1).sum() > 0 or name == CTRL_STATE_TOPIC, (
            f'{name}: nothing sent while the link was down'
        )
        sent = in_window(remote_pub, down0, down1)
        early = int(np.sum(remote_log[sent] < ns(t.restore_begin)))
        assert early == 0, f'{name}: {early} messages received across a cut link'
    assert in_window(a.state_pub, down0, down1).sum() > 0.5 * RT_RATE_HZ * (down1 - down0)

    # Safe behaviour during the cut: the controller publishes only the safe command, at its
    # rate, and steps no control law; the plant holds zero drive (v = 0: the torque stays
    # constant at the value the hysteresis gives for v -> 0 from the last command).
    safe_window = in_window(b.cmd_pub, stale_bound, t.restore_begin)
    assert safe_window.sum() > 0.5 * RT_RATE_HZ * (t.restore_begin - stale_bound)
    assert {c for c, m in zip(b.cmd, safe_window) if m} == {(safe,)}, (
        'controller published other than the safe command while its state was stale'
    )
    assert int(np.sum(in_window(b.ctrl_pub, stale_bound, t.restore_begin))) == 0
    cut_cmds = b.cmd_pub[in_window(b.cmd_pub, t.cut, t.restore_begin)]
    max_gap_s = float(np.max(np.diff(cut_cmds))) / 1e9
    assert max_gap_s < SLACK_S, f'the controller stalled {max_gap_s:.3f} s during the cut'
    zero_drive = in_window(a.state_stamp, wd_bound, t.restore_begin)
    u_cut = a.state[zero_drive, 2]
    assert len(u_cut) > 0.5 * RT_RATE_HZ * (t.restore_begin - wd_bound)
    assert np.all(u_cut == u_cut[0]), 'the torque changed while the watchdog held zero drive'
    before = (a.state_stamp < ns(wd_bound)) & (a.state_stamp >= ns(t.cut - SLACK_S))
    u_before = np.unique(a.state[before, 2])
    near_cut = (b.cmd_pub >= ns(t.cut - 2 * SLACK_S)) & (b.cmd_pub <= ns(t.cut + SLACK_S))
    candidates = {c[0] for c, m in zip(b.cmd, near_cut) if m}
    assert any(
        math.isclose(backlash_zero(res.params, u0, v0), u_cut[0], rel_tol=1e-9, abs_tol=1e-12)
        for u0 in u_before
        for v0 in candidates
    ), f'torque {u_cut[0]} during the cut is not the hysteresis output for v = 0'

    # After the link is back: new commands reach the plant, the controller steps again, the
    # loop converges again (real time: the reference runs on; e_1 was ~0.6 rad after the cut).
    after = a.state_stamp >= ns(t.restore + RESUME_S)
    assert len(np.unique(a.state[after, 2])) > 0.5 * RT_RATE_HZ, 'the torque no longer varies'
    ctrl_after = a.ctrl_pub >= ns(t.restore + RESUME_S)
    assert ctrl_after.sum() > 0.5 * RT_RATE_HZ, 'the controller did not step after the cut'
    e1 = a.ctrl_field('e_1')
    late = a.ctrl_pub >= ns(t.plant_exit - 2.0)
    assert np.all(np.isfinite(e1)) and late.sum() > 0
    e1_late = float(np.max(np.abs(e1[late])))
    e1_after_cut = float(np.max(np.abs(e1[a.ctrl_pub >= ns(t.restore)])))
    assert e1_late < E1_CONVERGED_RAD, f'|e_1| = {e1_late:.3g} rad at the end: not converged'

    late_ms = (a.cmd_log - a.cmd_pub) / 1e6  # across the link
    lag_b_ms = (b.cmd_log - b.cmd_pub) / 1e6  # recorder beside the sender
    print(
        json.dumps(
            {
                'realtime_rate_hz': RT_RATE_HZ,
                'cut_s': round(t.restore_begin - t.cut, 3),
                'watchdog_after_cut_s': round(first_trip - t.cut, 3),
                'stale_after_cut_s': round(first_stale - t.cut, 3),
                'watchdog_released_after_restore_s': round(released[0] - t.restore, 3),
                'controller_resumed_after_restore_s': round(resumed[0] - t.restore, 3),
                'late_states_reported_after_restore_s': round(late_reported_s, 3),
                'joint_states': len(a.state_stamp),
                'commands': n_cmd,
                'controller_states': n_ctrl,
                'lost_in_cut': missing,
                'commands_delivered_late': int(np.sum(late_ms > 1e3 * SLACK_S)),
                'max_command_delay_s': round(float(late_ms.max()) / 1e3, 3),
                'watchdog_trips': sum(1 for _, on in trips if on),
                'max_command_gap_during_cut_s': round(max_gap_s, 3),
                'max_lag_of_recorder_beside_controller_s': round(float(lag_b_ms.max()) / 1e3, 3),
                'max_abs_e1_after_cut': round(e1_after_cut, 3),
                'max_abs_e1_last_2s': round(e1_late, 4),
            }
        )
    )


def test_realtime_cut_with_blocking_sends(
    pair: VethPair, tmp_path: Path, ros_domain_id: int
) -> None:
    """
    Fast DDS's default blocking UDP sends stall the controller on a dead link; safety holds.

    Without ``non_blocking_send``, once the kernel's queue of packets awaiting ARP for the
    unreachable peer fills the socket's send buffer (a fraction of a second at 200 Hz), the
    controller's publish blocks until the link returns (or ARP gives up after ~3 s), holding
    the GIL: its whole process stops. Characterised here so that the profile's choice is
    justified by a measurement; the plant's watchdog keeps the drive at zero meanwhile and
    nothing unsafe is published.
    """
    run = TwoHostRun(pair, tmp_path, ros_domain_id, 'realtime_blocking', non_blocking_send=False)
    res = run.run(
        'realtime',
        RT_STEPS,
        RT_RATE_HZ,
        TwoHostRun.after_wall(RT_CUT_AT_S),
        timeout_s=RT_STEPS / RT_RATE_HZ + 30.0,
    )
    t, a, b = res.times, res.bag_a, res.bag_b
    assert b is not None
    cut_cmds = b.cmd_pub[in_window(b.cmd_pub, t.cut, t.restore + RESUME_S)]
    max_gap_s = float(np.max(np.diff(cut_cmds))) / 1e9
    # A stall of 20 periods in a row: the loop's own jitter stays far below it (non-blocking
    # sends: largest gap about 6 ms). How long it lasts depends on when the socket's buffer
    # fills (about 1 s here on a quiet machine, 0.44 s once under load), so no longer bound.
    assert max_gap_s > 20.0 / RT_RATE_HZ, (
        f'expected the blocking send to stall the controller; largest gap {max_gap_s:.3f} s'
    )
    safe = float(res.params['/controller']['ros__parameters']['safe_command'])
    state_timeout = float(res.params['/controller']['ros__parameters']['state_timeout_s'])
    stale_bound = t.cut + state_timeout + SLACK_S
    held = in_window(b.cmd_pub, stale_bound, t.restore_begin)
    assert {c for c, m in zip(b.cmd, held) if m} <= {(safe,)}
    cmd_timeout = float(res.params['/plant']['ros__parameters']['command_timeout_s'])
    trips = events(res.logs['plant'], watchdog_trip, watchdog_release)
    assert active_at(trips, t.cut + cmd_timeout + SLACK_S)
    u = a.state[in_window(a.state_stamp, t.cut + cmd_timeout + SLACK_S, t.restore_begin), 2]
    assert len(u) > 0 and np.all(u == u[0]), 'zero drive did not hold during the cut'
    resumed = [
        te
        for te, on in events(res.logs['controller'], controller_stale, controller_resumed)
        if not on and te >= t.restore_begin
    ]
    assert resumed and resumed[0] <= t.restore + RESUME_S
    print(
        json.dumps(
            {
                'controller_stall_s': round(max_gap_s, 3),
                'stall_ended_after_restore_s': round(
                    float(cut_cmds[np.argmax(np.diff(cut_cmds)) + 1]) / 1e9 - t.restore, 3
                ),
            }
        )
    )


def test_realtime_netem_stays_bounded(pair: VethPair, tmp_path: Path, ros_domain_id: int) -> None:
    require_netem(pair)
    pair.set_netem(NETEM_LOSS_PERCENT, NETEM_DELAY_MS)
    steps = int(6 * RT_RATE_HZ)
    res = TwoHostRun(pair, tmp_path, ros_domain_id, 'realtime_netem').run(
        'realtime', steps, RT_RATE_HZ, None, timeout_s=steps / RT_RATE_HZ + 30.0
    )
    a = res.bag_a
    assert res.bag_b is not None
    e1 = a.ctrl_field('e_1')
    assert np.all(np.isfinite(e1)) and np.all(np.isfinite(a.state))
    settled = a.ctrl_pub >= ns(res.times.plant_start + 2.0)
    assert settled.sum() > RT_RATE_HZ, 'the controller hardly stepped'
    e1_max = float(np.max(np.abs(e1[settled])))
    assert e1_max < E1_BOUNDED_RAD, f'|e_1| up to {e1_max:.3g} rad with {pair.netem}'
    n_cmd = int(np.sum(res.bag_b.cmd_pub <= ns(res.times.plant_exit)))
    n_cmd_a = int(np.sum(a.cmd_pub <= ns(res.times.plant_exit)))
    lost = lost_across_link(
        COMMAND_TOPIC, res.bag_b.cmd_pub[:n_cmd], res.bag_b.cmd, a.cmd_pub[:n_cmd_a], a.cmd
    )
    assert len(lost) == 0, f'{len(lost)} commands lost with {pair.netem}'
    print(
        json.dumps(
            {
                'netem': pair.netem,
                'max_abs_e1_after_2s': e1_max,
                'commands': n_cmd,
                'joint_states': len(a.state_stamp),
            }
        )
    )


# -- lockstep ------------------------------------------------------------------------------
def test_lockstep_link_cut(pair: VethPair, tmp_path: Path, ros_domain_id: int) -> None:
    run = TwoHostRun(pair, tmp_path, ros_domain_id, 'lockstep_cut')
    res = run.run(
        'lockstep', LS_STEPS, None, TwoHostRun.at_sim_time(LS_CUT_AT_SIM_S), timeout_s=120.0
    )
    t, a = res.times, res.bag_a
    dt_ns = ns(control_period_s(res.params))
    assert_lockstep_complete(a, LS_STEPS, dt_ns, res.logs['recorder_a'])

    # The loop stood still while the link was down (the plant's send times) ...
    down = in_window(a.state_pub, t.cut + SLACK_S, t.restore_begin)
    assert down.sum() == 0, f'{down.sum()} steps taken while the link was down'
    before = int(np.sum(a.state_pub < ns(t.cut)))
    after = int(np.sum(a.state_pub > ns(t.restore_begin)))
    assert 0 < before and after > 0 and before + after <= LS_STEPS + 1
    gap_s = float(np.max(np.diff(a.state_pub))) / 1e9
    assert gap_s >= CUT_S - SLACK_S, f'largest pause {gap_s:.2f} s for a {CUT_S} s cut'
    # ... and then took every remaining step exactly once, with the offline loop's commands.
    v = a.cmd_values[:LS_STEPS]
    v_ref = offline_commands(res.params, LS_STEPS, tmp_path)
    max_diff = float(np.max(np.abs(v - v_ref)))
    assert max_diff <= TOL, f'commands differ from the offline closed loop by {max_diff}'
    resumed_at = a.state_pub[a.state_pub > ns(t.restore_begin)][0] / 1e9
    assert resumed_at <= t.restore + RESUME_S, 'the loop did not resume after the link came back'
    wall = (a.state_pub[-1] - a.state_pub[0]) / 1e9
    print(
        json.dumps(
            {
                'steps': LS_STEPS,
                'cut_at_step': before - 1,
                'pause_s': round(gap_s, 3),
                'resumed_after_restore_s': round(resumed_at - t.restore, 3),
                'wall_s': round(wall, 2),
                'steps_per_s_outside_cut': round(LS_STEPS / (wall - gap_s)),
                'max_abs_v_minus_offline': max_diff,
                'bit_identical': bool(np.array_equal(v, v_ref)),
            }
        )
    )


def test_lockstep_netem_delivers_everything(
    pair: VethPair, tmp_path: Path, ros_domain_id: int
) -> None:
    require_netem(pair)
    clean = TwoHostRun(pair, tmp_path, ros_domain_id, 'lockstep_clean').run(
        'lockstep', NETEM_LS_STEPS, None, None, timeout_s=120.0
    )
    pair.set_netem(NETEM_LOSS_PERCENT, NETEM_DELAY_MS)
    lossy = TwoHostRun(pair, tmp_path, ros_domain_id, 'lockstep_netem').run(
        'lockstep', NETEM_LS_STEPS, None, None, timeout_s=180.0
    )
    dt_ns = ns(control_period_s(clean.params))
    for res in (clean, lossy):
        assert_lockstep_complete(res.bag_a, NETEM_LS_STEPS, dt_ns, res.logs['recorder_a'])
    v_clean = clean.bag_a.cmd_values[:NETEM_LS_STEPS]
    v_lossy = lossy.bag_a.cmd_values[:NETEM_LS_STEPS]
    assert np.array_equal(v_clean, v_lossy), (
        f'commands with {pair.netem} differ from the undisturbed run'
    )
    assert np.array_equal(clean.bag_a.state, lossy.bag_a.state)
    v_ref = offline_commands(clean.params, NETEM_LS_STEPS, tmp_path)
    assert float(np.max(np.abs(v_clean - v_ref))) <= TOL
    walls = [float(r.bag_a.state_pub[-1] - r.bag_a.state_pub[0]) / 1e9 for r in (clean, lossy)]
    print(
        json.dumps(
            {
                'netem': pair.netem,
                'steps': NETEM_LS_STEPS,
                'wall_clean_s': round(walls[0], 2),
                'wall_netem_s': round(walls[1], 2),
            }
        )
    )
