"""
How many messages per second the recorder takes without losing one.

A publisher process sends the four topics of a run (joint states, commands, controller state,
clock; reliable, keep last 1000, as in a run) round-robin at a set aggregate rate to a recorder
process; the run is lossless when the bag holds every message sent. Rates step up until the
first loss (or until the publisher cannot keep the rate); the result is the highest lossless
rate achieved. Both processes keep DDS on loopback, on a ROS domain of their own
(``hyst_lab.bench.nodes.bench_env``). A 1 kHz run sends 4 000 messages/s.
Run alone: ``python -m hyst_lab.bench.recorder``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from hyst_lab.bag import open_bag
from hyst_lab.bench.nodes import bench_env
from hyst_node_common.topics import CLOCK_TOPIC, COMMAND_TOPIC, CONTROLLER_STATE_TOPIC, STATE_TOPIC

RATES = (8_000, 16_000, 24_000, 32_000, 48_000, 64_000, 96_000)  # aggregate msgs/s tried
TOPICS = (
    f'{STATE_TOPIC}:sensor_msgs/msg/JointState',
    f'{COMMAND_TOPIC}:std_msgs/msg/Float64MultiArray',
    f'{CONTROLLER_STATE_TOPIC}:std_msgs/msg/Float64MultiArray',
    f'{CLOCK_TOPIC}:rosgraph_msgs/msg/Clock',
)
START_TIMEOUT_S = 30.0


def measure_recorder_lossless(
    seconds: float = 2.0, rates: Sequence[int] = RATES, domain_id: int | None = None
) -> float:
    """
    Return the highest aggregate rate (messages/s) the recorder recorded without loss.

    :param seconds: how long each rate is sent.
    :param rates: the aggregate rates tried, ascending; stops at the first lossy one.
    """
    best = 0.0
    for rate in rates:
        sent, achieved, recorded = _one_rate(rate, seconds, domain_id)
        if recorded != sent:
            break
        best = max(best, achieved)
        if achieved < 0.9 * rate:  # the publisher is the limit, not the recorder
            break
    return best


def _one_rate(
    rate: int, seconds: float, domain_id: int | None
) -> tuple[dict[str, int], float, dict[str, int]]:
    """Send ``rate`` messages/s for ``seconds``; return (sent, achieved rate, recorded)."""
    env = bench_env(domain_id)
    with tempfile.TemporaryDirectory(prefix='hyst-bench-recorder-') as tmp:
        bag_dir = Path(tmp) / 'bag'
        recorder = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'hyst_lab.ros.recorder_node',
                '--ros-args',
                '-p',
                f'output_dir:={bag_dir}',
                '-p',
                'topics:=[' + ','.join(f'"{t}"' for t in TOPICS) + ']',
                '-p',
                'qos_depth:=1000',
            ],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
        )
        try:
            out = subprocess.run(
                [
                    sys.executable,
                    '-m',
                    'hyst_lab.bench.recorder',
                    '_publish',
                    '--rate',
                    str(rate),
                    '--seconds',
                    str(seconds),
                ],
                env=env,
                capture_output=True,
                text=True,
                timeout=START_TIMEOUT_S + 10 * seconds,
                check=True,
            )
        finally:
            recorder.send_signal(2)  # SIGINT: the recorder drains and closes the bag
            recorder.wait(timeout=30)
        result = json.loads(out.stdout.strip().splitlines()[-1])
        counts = open_bag(bag_dir).message_counts
    sent = {k: int(v) for k, v in result['sent'].items()}
    return sent, float(result['rate']), {k: counts.get(k, 0) for k in sent}


def _publish(rate: int, seconds: float) -> None:
    """Be the publisher process: wait for the recorder, send, wait for the acks, print JSON."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    rclpy.init()
    node = rclpy.create_node('bench_recorder_publisher')
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE
    )
    state = JointState(name=['joint1'], position=[0.5], velocity=[0.0], effort=[1.0])
    command = Float64MultiArray(data=[1.0])
    diag = Float64MultiArray(data=[0.1] * 16)
    diag.layout.dim = [
        MultiArrayDimension(label=','.join(f'f{i}' for i in range(16)), size=16, stride=16)
    ]
    messages = [state, command, diag, Clock()]
    pubs = [node.create_publisher(type(m), t.split(':')[0], qos) for m, t in zip(messages, TOPICS)]
    deadline = time.monotonic() + START_TIMEOUT_S
    while any(p.get_subscription_count() < 1 for p in pubs):
        if time.monotonic() > deadline:
            raise SystemExit('the recorder did not subscribe in time')
        time.sleep(0.05)
    time.sleep(0.5)  # let the recorder's take loop start waiting
    total = int(rate * seconds)
    start = time.monotonic()
    for i in range(total):
        due = start + i / rate
        ahead = due - time.monotonic()
        if ahead > 0.0005:
            time.sleep(ahead)
        pubs[i % 4].publish(messages[i % 4])
    elapsed = time.monotonic() - start
    for p in pubs:
        p.wait_for_all_acked(Duration(seconds=10.0))
    sent = {
        t.split(':')[0]: total // 4 + (1 if k < total % 4 else 0) for k, t in enumerate(TOPICS)
    }
    print(json.dumps({'sent': sent, 'rate': total / elapsed}))
    node.destroy_node()
    rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """Measure and print the lossless rate, or (``_publish``) be the publisher process."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('role', nargs='?', default='measure', choices=('measure', '_publish'))
    parser.add_argument('--rate', type=int, default=RATES[0])
    parser.add_argument('--seconds', type=float, default=2.0)
    args = parser.parse_args(argv)
    if args.role == '_publish':
        _publish(args.rate, args.seconds)
        return 0
    print(
        json.dumps(
            {'recorder_lossless_msgs_per_s': round(measure_recorder_lossless(args.seconds))}
        )
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
