"""Tests of hyst_lab.ros.recorder_node: the rosbag2 recorder node, in-process and as a process."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import json
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import pytest
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
import yaml

from hyst_lab.bag import open_bag
from hyst_lab.ros.recorder_node import qos_to_rosbag2, RecorderNode
from hyst_node_common.recorder_config import parse_topic_spec, RECORDING_STATS_KEY

REPO_ROOT = Path(__file__).resolve().parents[2]
JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
N = 500
# Topic names of this test process only, so a node of another run on the same ROS domain
# cannot mix into the counts.
NS = f'/rec_test_{os.getpid()}'
JS_TOPIC = f'{NS}/joint_states'
TH_TOPIC = f'{NS}/theta'


def joint_state(i: int) -> JointState:
    """Return JointState number ``i`` (header stamp sec = i)."""
    msg = JointState()
    msg.header.stamp.sec = i
    msg.header.frame_id = 'plant'
    msg.name = ['q']
    msg.position = [0.001 * i]
    return msg


def multi_array(i: int) -> Float64MultiArray:
    """Return Float64MultiArray number ``i`` with a labelled layout."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='theta', size=2, stride=2)]
    msg.data = [float(i), -float(i)]
    return msg


def reliable_qos(depth: int) -> QoSProfile:
    """Return a reliable, volatile KEEP_LAST profile."""
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def stored_messages(bag_dir: Path) -> list[tuple[str, Any]]:
    """Return (topic, mcap Message record) in file order, read by mcap's own reader."""
    from mcap.reader import make_reader

    with open(next(bag_dir.glob('*.mcap')), 'rb') as stream:
        return [
            (ch.topic, m) for _, ch, m in make_reader(stream).iter_messages(log_time_order=False)
        ]


def spin_until(
    executor: SingleThreadedExecutor, done: Callable[[], bool], limit_s: float, what: str
) -> None:
    """Spin ``executor`` until ``done()`` or fail after ``limit_s`` wall-clock seconds."""
    deadline = time.monotonic() + limit_s
    while not done():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {limit_s} s waiting for {what}')
        executor.spin_once(timeout_sec=0.01)


def start_and_match(
    executor: SingleThreadedExecutor, recorder: RecorderNode, talker: Node, *publishers: Any
) -> None:
    """Add ``recorder`` and ``talker``; spin until it is ready and subscribed to each one."""
    executor.add_node(recorder)
    executor.add_node(talker)
    spin_until(
        executor,
        lambda: recorder.is_ready() and all(p.get_subscription_count() >= 1 for p in publishers),
        5.0,
        'recorder readiness',
    )


def release(executor: SingleThreadedExecutor, *nodes: Node) -> None:
    """Remove ``nodes`` from ``executor`` and destroy them."""
    for node in nodes:
        executor.remove_node(node)
    for node in nodes:
        node.destroy_node()


def test_parse_topic_spec() -> None:
    assert parse_topic_spec('/a') == ('/a', None)
    assert parse_topic_spec(' /a : std_msgs/msg/Float64 ') == ('/a', 'std_msgs/msg/Float64')
    with pytest.raises(ValueError, match='pkg/msg/Type'):
        parse_topic_spec('/a:Float64')
    with pytest.raises(ValueError, match='empty topic name'):
        parse_topic_spec(':std_msgs/msg/Float64')


def test_qos_to_rosbag2() -> None:
    from rosbags.rosbag2.metadata import dump_qos_v9

    qos = QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT)
    qos.deadline = Duration(seconds=1, nanoseconds=5)
    (out,) = dump_qos_v9([qos_to_rosbag2(qos)])
    assert out['history'] == 'keep_last' and out['depth'] == 3
    assert out['reliability'] == 'best_effort' and out['durability'] == 'volatile'
    assert out['deadline'] == {'sec': 1, 'nsec': 5}
    assert out['liveliness'] == 'system_default'


@pytest.fixture
def executor(ros_context: Context) -> Iterator[SingleThreadedExecutor]:
    """Yield a SingleThreadedExecutor on the test's context; shut it down afterwards."""
    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        ex.shutdown(timeout_sec=1.0)


def test_records_every_message_once_in_order(
    ros_context: Context, executor: SingleThreadedExecutor, tmp_path: Path
) -> None:
    bag_dir = tmp_path / 'bag'
    custom = {'run': 'r42', 'params': json.dumps({'gamma': 0.5}), 'version': '0.1.0=x'}
    recorder = RecorderNode(
        context=ros_context,
        namespace=NS,
        parameter_overrides=[
            Parameter('output_dir', value=str(bag_dir)),
            # one topic typed explicitly, one relative (to NS) and typed from the ROS graph
            Parameter('topics', value=[f'{JS_TOPIC}:{JOINT_STATE}', 'theta']),
            Parameter('custom_data', value=[f'{k}={v}' for k, v in custom.items()]),
            Parameter('expected_publishers', value=1),
        ],
    )
    talker = Node('talker', context=ros_context)
    try:
        js_pub = talker.create_publisher(JointState, JS_TOPIC, reliable_qos(N))
        th_pub = talker.create_publisher(Float64MultiArray, TH_TOPIC, reliable_qos(N))
        start_and_match(executor, recorder, talker, js_pub, th_pub)
        for i in range(N):
            js_pub.publish(joint_state(i))
            th_pub.publish(multi_array(i))
            if i % 50 == 49:
                executor.spin_once(timeout_sec=0)
        spin_until(
            executor,
            lambda: recorder.tally.written == {JS_TOPIC: N, TH_TOPIC: N},
            8.0,
            f'{N} messages per topic (have {recorder.tally.written})',
        )
        assert recorder.tally.received == {JS_TOPIC: N, TH_TOPIC: N}
        assert recorder.tally.receive_count == 2 * N
        assert recorder.tally.lost == {}
        recorder.close()
        recorder.close()  # idempotent
    finally:
        release(executor, recorder, talker)

    bag = open_bag(bag_dir)
    assert bag.topics == {JS_TOPIC: JOINT_STATE, TH_TOPIC: MULTI_ARRAY}
    assert bag.message_counts == {JS_TOPIC: N, TH_TOPIC: N}
    stats = json.loads(bag.custom_data.pop(RECORDING_STATS_KEY))  # the recorder's own counts
    assert stats == {
        'written': {JS_TOPIC: N, TH_TOPIC: N},
        'lost': {},
        'first_sequence': {JS_TOPIC: 1, TH_TOPIC: 1},
    }
    assert bag.custom_data == custom
    assert bag.mcap_metadata['hyst_run'] == custom
    messages = list(bag.messages())
    assert [m.log_time_ns for m in messages] == sorted(m.log_time_ns for m in messages)
    js = [m.msg for m in messages if m.topic == JS_TOPIC]
    assert [m.header.stamp.sec for m in js] == list(range(N))
    assert js[7].header.frame_id == 'plant'
    assert list(js[7].position) == [0.007]
    theta = [m.msg for m in messages if m.topic == TH_TOPIC]
    assert [int(m.data[0]) for m in theta] == list(range(N))
    assert theta[3].layout.dim[0].label == 'theta'
    stored = stored_messages(bag_dir)
    assert all(m.publish_time <= m.log_time for _, m in stored)
    assert [m.sequence for topic, m in stored if topic == TH_TOPIC] == list(range(1, N + 1))
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['ros_distro'] == 'jazzy' and info['version'] == 9
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    for topic in (JS_TOPIC, TH_TOPIC):
        (qos,) = topics[topic]['topic_metadata']['offered_qos_profiles']
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
        assert set(qos) >= {'history', 'depth', 'deadline', 'liveliness_lease_duration'}


def test_bad_parameters_fail_before_creating_the_bag(ros_context: Context, tmp_path: Path) -> None:
    cases: list[tuple[list[Parameter], str]] = [
        ([Parameter('topics', value=['/a'])], 'output_dir is required'),
        ([Parameter('output_dir', value=str(tmp_path / 'b'))], 'topics is required'),
        (
            [
                Parameter('output_dir', value=str(tmp_path / 'b')),
                Parameter('topics', value=['/a']),
                Parameter('custom_data', value=['a']),
            ],
            'not key=value',
        ),
        (
            [
                Parameter('output_dir', value=str(tmp_path / 'b')),
                Parameter('topics', value=['/a:nope_msgs/msg/Nope']),
            ],
            'not importable',
        ),
        (
            [
                Parameter('output_dir', value=str(tmp_path / 'b')),
                Parameter('topics', value=['/a']),
                Parameter('best_effort_topics', value=['/b']),
            ],
            'not in topics',
        ),
    ]
    for overrides, message in cases:
        with pytest.raises(ValueError, match=message):
            RecorderNode(context=ros_context, parameter_overrides=overrides)
    assert not (tmp_path / 'b').exists()


def test_parameters_are_declared_from_the_schema(ros_context: Context, tmp_path: Path) -> None:
    from hyst_node_common.paramspec import ConfigError
    from hyst_node_common.recorder_config import RECORDER_PARAMS

    base = [
        Parameter('output_dir', value=str(tmp_path / 'schema')),
        Parameter('topics', value=['/quiet:rosgraph_msgs/msg/Clock']),
    ]
    recorder = RecorderNode(
        context=ros_context, parameter_overrides=[*base, Parameter('progress_period', value=2)]
    )
    try:
        assert recorder.config.progress_period == 2.0  # an integer where a double is expected
        assert recorder.config.best_effort_topics == () and recorder.config.custom_data == ()
        for spec in RECORDER_PARAMS:
            (desc,) = recorder.describe_parameters([spec.name])
            assert desc.read_only and desc.description == spec.description
        (depth,) = recorder.describe_parameters(['qos_depth'])
        assert (depth.integer_range[0].from_value, depth.integer_range[0].to_value) == (1, 100000)
    finally:
        recorder.destroy_node()
    cases = [
        (Parameter('topics', value='/a'), 'topics = .* is invalid'),
        (Parameter('run_mode', value='fast'), 'run_mode'),
        (Parameter('qos_depth', value=0), 'qos_depth = 0 is invalid'),
        (Parameter('qos_dpeth', value=5), 'unknown parameter /recorder.qos_dpeth'),
    ]
    bad = [Parameter('output_dir', value=str(tmp_path / 'bad')), base[1]]
    for override, message in cases:
        with pytest.raises(ConfigError, match=message):
            RecorderNode(context=ros_context, parameter_overrides=[*bad, override])
    assert not (tmp_path / 'bad').exists()


class _Lines:
    """Collect a subprocess's output lines in a background thread."""

    def __init__(self, stream: Any) -> None:
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._thread = threading.Thread(target=self._pump, args=(stream,), daemon=True)
        self._thread.start()

    def _pump(self, stream: Any) -> None:
        for line in stream:
            self._queue.put(line)

    def wait_for(self, text: str, limit_s: float) -> bool:
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.05)
            except queue.Empty:
                continue
            self.lines.append(line)
            if text in line:
                return True
        return False

    def rest(self) -> str:
        self._thread.join(timeout=2.0)
        while not self._queue.empty():
            self.lines.append(self._queue.get())
        return ''.join(self.lines)


@pytest.mark.processes  # starts node processes
@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_main_process_closes_bag_on_signal(
    ros_context: Context,
    ros_domain_id: int,
    executor: SingleThreadedExecutor,
    tmp_path: Path,
    signum: signal.Signals,
) -> None:
    bag_dir = tmp_path / 'proc_bag'
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['PYTHONPATH'] = os.pathsep.join(
        p for p in (str(REPO_ROOT / 'src' / 'hyst_lab'), env.get('PYTHONPATH', '')) if p
    )
    env['PYTHONUNBUFFERED'] = '1'
    cmd = [
        sys.executable,
        '-m',
        'hyst_lab.ros.recorder_node',
        '--ros-args',
        '-p',
        f'output_dir:={bag_dir}',
        '-p',
        f'topics:=[{JS_TOPIC}, "{TH_TOPIC}:{MULTI_ARRAY}"]',
        '-p',
        'expected_publishers:=1',
        '-p',
        'custom_data:=[run=proc]',
        '-p',
        'progress_period:=0.05',
    ]
    talker = Node('proc_talker', context=ros_context)
    js_pub = talker.create_publisher(JointState, JS_TOPIC, reliable_qos(100))
    th_pub = talker.create_publisher(Float64MultiArray, TH_TOPIC, reliable_qos(100))
    executor.add_node(talker)
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines = _Lines(proc.stdout)
    try:
        assert lines.wait_for('recorder ready', 8.0), lines.rest()
        spin_until(
            executor,
            lambda: js_pub.get_subscription_count() >= 1 and th_pub.get_subscription_count() >= 1,
            5.0,
            'the recorder process to match the publishers',
        )
        for i in range(50):
            js_pub.publish(joint_state(i))
            th_pub.publish(multi_array(i))
        # The recorder's progress line confirms receipt (deterministic, unlike a sleep).
        progress = f'recorder progress: 100 messages: {JS_TOPIC}=50, {TH_TOPIC}=50'
        assert lines.wait_for(progress, 5.0), lines.rest()
        sent = time.monotonic()
        proc.send_signal(signum)
        returncode = proc.wait(timeout=5.0)
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.remove_node(talker)
        talker.destroy_node()
    output = lines.rest()
    assert returncode == 0, output
    assert elapsed < 2.0, output
    assert f'recorded 100 messages: {JS_TOPIC}=50, {TH_TOPIC}=50' in output, output
    bag = open_bag(bag_dir)
    assert not bag.truncated
    assert (bag_dir / 'metadata.yaml').is_file()
    assert bag.message_counts == {JS_TOPIC: 50, TH_TOPIC: 50}
    assert bag.custom_data.keys() == {'run', RECORDING_STATS_KEY}
    assert bag.custom_data['run'] == 'proc'
    assert [m.msg.header.stamp.sec for m in bag.messages([JS_TOPIC])] == list(range(50))


def test_topics_without_messages_are_listed_and_unresolved_ones_logged(
    ros_context: Context, tmp_path: Path
) -> None:
    bag_dir = tmp_path / 'quiet'
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('output_dir', value=str(bag_dir)),
            Parameter('topics', value=['/quiet:rosgraph_msgs/msg/Clock', '/never_published']),
            Parameter('best_effort_topics', value=['/quiet']),
        ],
    )
    try:
        assert not recorder.is_ready()  # /never_published has no type yet
        recorder.close()
    finally:
        recorder.destroy_node()
    bag = open_bag(bag_dir)
    assert bag.topics == {'/quiet': 'rosgraph_msgs/msg/Clock'}
    assert bag.message_counts == {'/quiet': 0}
    assert bag.mcap_metadata['hyst_run'] == {}


def test_log_time_is_sim_time_with_use_sim_time(
    ros_context: Context, executor: SingleThreadedExecutor, tmp_path: Path
) -> None:
    from rosgraph_msgs.msg import Clock

    bag_dir = tmp_path / 'sim'
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('output_dir', value=str(bag_dir)),
            Parameter('topics', value=[f'{JS_TOPIC}:{JOINT_STATE}']),
            Parameter('expected_publishers', value=1),
            Parameter('use_sim_time', value=True),
        ],
    )
    talker = Node('sim_talker', context=ros_context)
    try:
        clock_pub = talker.create_publisher(Clock, '/clock', reliable_qos(10))
        js_pub = talker.create_publisher(JointState, JS_TOPIC, reliable_qos(10))
        start_and_match(executor, recorder, talker, js_pub, clock_pub)
        tick = Clock()
        tick.clock.sec, tick.clock.nanosec = 42, 500_000_000
        clock_pub.publish(tick)
        spin_until(
            executor,
            lambda: recorder.get_clock().now().nanoseconds == 42_500_000_000,
            5.0,
            'sim time 42.5 s',
        )
        for i in range(5):
            js_pub.publish(joint_state(i))
        spin_until(executor, lambda: recorder.tally.written == {JS_TOPIC: 5}, 5.0, '5 messages')
        recorder.close()
    finally:
        release(executor, recorder, talker)
    messages = list(open_bag(bag_dir).messages())
    assert [m.log_time_ns for m in messages] == [42_500_000_000] * 5
    assert [m.msg.header.stamp.sec for m in messages] == list(range(5))  # ties keep order
    stored = stored_messages(bag_dir)
    assert all(m.publish_time > 42_500_000_000 for _, m in stored)  # DDS wall-clock stamp


def test_run_record_from_the_run_parameter_file(ros_context: Context, tmp_path: Path) -> None:
    """The recorder reads the run's parameter file itself: no JSON inside the YAML."""
    from hyst_lab.bag.run_record import RunRecord
    from hyst_lab.offline.params import load_run_config

    params = load_run_config().to_params()
    run_file = tmp_path / 'run_params.yaml'
    run_file.write_text(yaml.safe_dump(params))
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path / 'rec')),
            Parameter('topics', value=['/quiet:rosgraph_msgs/msg/Clock']),
            Parameter('run_params_file', value=str(run_file)),
            Parameter('run_mode', value='realtime'),
        ],
    )
    try:
        recorder.close()
    finally:
        recorder.destroy_node()
    bag = open_bag(tmp_path / 'rec')
    record = RunRecord.from_custom_data(bag.custom_data, 'bag')
    assert record is not None and record.mode == 'realtime'
    assert {k: dict(v) for k, v in record.params.items()} == {
        k: v['ros__parameters'] for k, v in params.items()
    }
    recorded = {k: v for k, v in bag.custom_data.items() if k != RECORDING_STATS_KEY}
    assert bag.mcap_metadata['hyst_run'] == recorded  # the run record; the counts at close


def test_custom_type_definition_from_share_dirs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hyst_lab.bag.msgdefs import build_msgdef, load_local_msg

    prefix = tmp_path / 'install'
    (prefix / 'share' / 'hyst_fake' / 'msg').mkdir(parents=True)
    (prefix / 'share' / 'hyst_fake' / 'msg' / 'Thing.msg').write_text(
        'std_msgs/Header header\nPart[] parts\n'
    )
    (prefix / 'share' / 'hyst_fake' / 'msg' / 'Part.msg').write_text('float64 x\n')
    monkeypatch.setenv(
        'AMENT_PREFIX_PATH',
        os.pathsep.join([str(prefix), os.environ.get('AMENT_PREFIX_PATH', '')]),
    )
    text = build_msgdef('hyst_fake/msg/Thing', load_local_msg)
    assert text.startswith('std_msgs/Header header\nPart[] parts\n\n' + '=' * 80)
    assert '\nMSG: hyst_fake/Part\nfloat64 x\n' in text
    assert '\nMSG: std_msgs/Header\n' in text and '\nMSG: builtin_interfaces/Time\n' in text


def test_queue_overflow_is_counted_as_lost(
    ros_context: Context, executor: SingleThreadedExecutor, tmp_path: Path
) -> None:
    """With a tiny subscription queue a burst overflows; the sequence gaps are reported."""
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path / 'lossy')),
            Parameter('topics', value=[f'{JS_TOPIC}:{JOINT_STATE}']),
            Parameter('expected_publishers', value=1),
            Parameter('qos_depth', value=3),
        ],
    )
    talker = Node('lossy_talker', context=ros_context)
    try:
        js_pub = talker.create_publisher(JointState, JS_TOPIC, reliable_qos(100))
        start_and_match(executor, recorder, talker, js_pub)
        js_pub.publish(joint_state(0))
        spin_until(executor, lambda: recorder.tally.written == {JS_TOPIC: 1}, 5.0, 'first message')
        with recorder._lock:  # the take loop waits: the burst overflows the queue of 3
            for i in range(1, 60):
                js_pub.publish(joint_state(i))
            assert js_pub.wait_for_all_acked(Duration(seconds=5.0))
        spin_until(
            executor,
            lambda: recorder.tally.lost.get(JS_TOPIC, 0) + recorder.tally.written[JS_TOPIC] == 60,
            5.0,
            'the last message of the burst',
        )
        recorder.close()
    finally:
        release(executor, recorder, talker)
    assert recorder.tally.lost[JS_TOPIC] > 0
    stamps = [m.msg.header.stamp.sec for m in open_bag(tmp_path / 'lossy').messages()]
    assert stamps[0] == 0 and stamps[-1] == 59 and stamps == sorted(stamps)
    assert len(stamps) + recorder.tally.lost[JS_TOPIC] == 60


@pytest.mark.processes  # starts node processes
def test_sigkilled_recorder_loses_at_most_one_flush_interval_and_repairs(
    ros_context: Context,
    ros_domain_id: int,
    executor: SingleThreadedExecutor,
    tmp_path: Path,
) -> None:
    """Everything received more than flush_interval_s before a SIGKILL is in the file."""
    from rosbags.highlevel import AnyReader

    from hyst_lab.bag import repair_bag

    bag_dir = tmp_path / 'killed'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'hyst_lab.ros.recorder_node',
            '--ros-args',
            '-p',
            f'output_dir:={bag_dir}',
            '-p',
            f'topics:=["{TH_TOPIC}:{MULTI_ARRAY}"]',
            '-p',
            'flush_interval_s:=0.2',
            '-p',
            'custom_data:=[run=killed]',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = _Lines(proc.stdout)
    talker = Node('kill_talker', context=ros_context)
    th_pub = talker.create_publisher(Float64MultiArray, TH_TOPIC, reliable_qos(N))
    executor.add_node(talker)
    try:
        assert lines.wait_for('recording', 8.0), lines.rest()
        spin_until(executor, lambda: th_pub.get_subscription_count() >= 1, 5.0, 'the recorder')
        for i in range(N):
            th_pub.publish(multi_array(i))
        assert th_pub.wait_for_all_acked(Duration(seconds=5.0))

        def on_disk() -> int:
            try:
                return open_bag(bag_dir).message_counts.get(TH_TOPIC, 0)
            except Exception:  # noqa: BLE001 - the header may not be flushed yet
                return 0

        spin_until(executor, lambda: on_disk() == N, 5.0, f'{N} messages flushed to disk')
        proc.kill()
        proc.wait(timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.remove_node(talker)
        talker.destroy_node()
    killed = open_bag(bag_dir)
    assert killed.truncated and not (bag_dir / 'metadata.yaml').exists()
    assert [int(m.msg.data[0]) for m in killed.messages()] == list(range(N))
    assert killed.mcap_metadata['hyst_run'] == {'run': 'killed'}
    assert repair_bag(bag_dir).repaired
    with AnyReader([bag_dir]) as reader:
        assert reader.message_count == N
    assert open_bag(bag_dir).custom_data == {'run': 'killed'}


# -- the live view -------------------------------------------------------------------------------


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that nothing listens on now."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def test_the_live_view_is_offered_what_the_bag_gets(
    ros_context: Context, executor: SingleThreadedExecutor, tmp_path: Path
) -> None:
    """Every message written goes to the live view at once: same topic, log time and bytes."""
    from hyst_lab.live import ensure_port_free, LiveViewError

    bag_dir = tmp_path / 'live'
    port = free_port()
    recorder = RecorderNode(
        context=ros_context,
        namespace=NS,
        parameter_overrides=[
            Parameter('output_dir', value=str(bag_dir)),
            Parameter('topics', value=[f'{JS_TOPIC}:{JOINT_STATE}', 'theta']),
            Parameter('custom_data', value=['run=live']),
            Parameter('expected_publishers', value=1),
            Parameter('live_port', value=port),
            Parameter('live_rate_limits', value=['theta=10', 'joint_states=5']),
        ],
    )
    live = recorder.live
    assert live is not None and live.port == port
    with pytest.raises(LiveViewError, match=f'127.0.0.1:{port}'):
        ensure_port_free(port)  # the view listens from the start
    offered: list[tuple[str, int, bytes]] = []
    original = live.offer

    def tap(topic: str, log_time_ns: int, cdr: bytes) -> None:
        offered.append((topic, log_time_ns, cdr))
        original(topic, log_time_ns, cdr)

    live.offer = tap  # type: ignore[method-assign]
    talker = Node('live_talker', context=ros_context)
    try:
        js_pub = talker.create_publisher(JointState, JS_TOPIC, reliable_qos(N))
        th_pub = talker.create_publisher(Float64MultiArray, TH_TOPIC, reliable_qos(N))
        start_and_match(executor, recorder, talker, js_pub, th_pub)
        # /theta's type came from the graph: its channel was added when it was subscribed.
        assert live.topics[JS_TOPIC] == JOINT_STATE and live.topics[TH_TOPIC] == MULTI_ARRAY
        for i in range(N):
            js_pub.publish(joint_state(i))
            th_pub.publish(multi_array(i))
        spin_until(
            executor,
            lambda: recorder.tally.written == {JS_TOPIC: N, TH_TOPIC: N},
            8.0,
            f'{N} messages per topic (have {recorder.tally.written})',
        )
        recorder.close()
    finally:
        release(executor, recorder, talker)
    assert recorder.live is None  # closed with the bag
    ensure_port_free(port)  # and its port released
    stats = live.stats
    assert stats.offered == 2 * N and stats.dropped == stats.errors == stats.unknown == 0
    assert stats.decimated > 0  # the rate limits, resolved in the namespace, applied
    assert stats.published + stats.decimated == 2 * N
    stored = stored_messages(bag_dir)  # in the order written
    assert [(t, m.log_time, m.data) for t, m in stored] == offered


def test_a_live_port_in_use_fails_before_the_bag(ros_context: Context, tmp_path: Path) -> None:
    import socket

    from hyst_node_common.paramspec import ConfigError

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(('127.0.0.1', 0))
        sock.listen()
        port = int(sock.getsockname()[1])
        with pytest.raises(ConfigError, match=f'live_port: .*127.0.0.1:{port}: .*in use'):
            RecorderNode(
                context=ros_context,
                parameter_overrides=[
                    Parameter('output_dir', value=str(tmp_path / 'busy')),
                    Parameter('topics', value=['/quiet:rosgraph_msgs/msg/Clock']),
                    Parameter('live_port', value=port),
                ],
            )
    assert not (tmp_path / 'busy').exists()


def test_live_parameters_are_checked_and_an_empty_list_means_none(
    ros_context: Context, tmp_path: Path
) -> None:
    from hyst_node_common.paramspec import ConfigError

    base = [Parameter('topics', value=['/quiet:rosgraph_msgs/msg/Clock'])]
    cases = [
        (Parameter('live_wait_client_s', value=1.0), 'live_wait_client_s = 1.0 needs a live'),
        (Parameter('live_rate_limits', value=['quiet']), "'quiet' is not topic=hz"),
        (Parameter('live_port', value=-1), 'live_port = -1 is invalid'),
    ]
    for override, message in cases:
        with pytest.raises(ConfigError, match=message):
            RecorderNode(
                context=ros_context,
                parameter_overrides=[
                    Parameter('output_dir', value=str(tmp_path / 'bad')),
                    *base,
                    override,
                ],
            )
    assert not (tmp_path / 'bad').exists()
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path / 'none')),
            *base,
            Parameter('live_rate_limits', value=[]),  # typed as a byte array by rclpy
        ],
    )
    try:
        assert recorder.config.live_rate_limits == () and recorder.live is None
        (limits,) = recorder.describe_parameters(['live_rate_limits'])
        assert limits.type == Parameter.Type.STRING_ARRAY.value
    finally:
        recorder.destroy_node()
    default = RecorderNode(
        context=ros_context,
        parameter_overrides=[Parameter('output_dir', value=str(tmp_path / 'default')), *base],
    )
    try:  # the packaged defaults (config/paper.yaml)
        assert default.config.rate_limits()[0] == ('joint_states', 100.0)
        assert default.config.live_port == 0 and default.live is None
    finally:
        default.destroy_node()


def test_the_recorder_waits_for_a_live_client_at_most_as_long_as_asked(
    ros_context: Context, tmp_path: Path
) -> None:
    wait_s = 0.5
    start = time.monotonic()
    recorder = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path / 'waited')),
            Parameter('topics', value=['/quiet:rosgraph_msgs/msg/Clock']),
            Parameter('live_port', value=free_port()),
            Parameter('live_wait_client_s', value=wait_s),
        ],
    )
    waited = time.monotonic() - start
    try:
        assert recorder.live is not None and recorder.live.subscribed_topics == set()
        assert waited >= wait_s
    finally:
        recorder.destroy_node()
    assert open_bag(tmp_path / 'waited').message_counts == {'/quiet': 0}


def test_a_flooded_topic_does_not_hold_back_the_others(
    ros_context: Context, executor: SingleThreadedExecutor, tmp_path: Path
) -> None:
    # Draining a topic to empty let one that arrives faster than the recorder writes hold the
    # take thread while the other topics' histories overflowed (seen at 3 kHz on a loaded
    # machine). Both histories are filled while the take thread waits for the lock; when it
    # gets it, the other topic's message must come within two batches of the flooded one (the
    # thread may have found only the flooded topic ready before it waited for the lock); it
    # came after all of them before.
    from hyst_lab.ros.take_thread import TAKE_BATCH

    flood = 5 * TAKE_BATCH
    bag_dir = tmp_path / 'bag'
    recorder = RecorderNode(
        context=ros_context,
        namespace=NS,
        parameter_overrides=[
            Parameter('output_dir', value=str(bag_dir)),
            Parameter('topics', value=[f'{JS_TOPIC}:{JOINT_STATE}', f'{TH_TOPIC}:{MULTI_ARRAY}']),
            Parameter('qos_depth', value=2 * flood),
        ],
    )
    talker = Node('talker', context=ros_context)
    try:
        js_pub = talker.create_publisher(JointState, JS_TOPIC, reliable_qos(2 * flood))
        th_pub = talker.create_publisher(Float64MultiArray, TH_TOPIC, reliable_qos(2 * flood))
        start_and_match(executor, recorder, talker, js_pub, th_pub)
        with recorder._lock:  # the take thread waits here (or at its next turn)
            for i in range(flood):
                js_pub.publish(joint_state(i))
            th_pub.publish(multi_array(0))
            for pub in (js_pub, th_pub):  # acknowledged: in the recorder's history
                assert pub.wait_for_all_acked(Duration(seconds=10))
        spin_until(
            executor,
            lambda: recorder.tally.written == {JS_TOPIC: flood, TH_TOPIC: 1},
            10.0,
            f'every message (have {recorder.tally.written})',
        )
        assert recorder.tally.lost == {}
        recorder.close()
    finally:
        release(executor, recorder, talker)
    order = [topic for topic, _ in stored_messages(bag_dir)]
    assert order.count(JS_TOPIC) == flood and order.count(TH_TOPIC) == 1
    assert order.index(TH_TOPIC) <= 2 * TAKE_BATCH, order.index(TH_TOPIC)
