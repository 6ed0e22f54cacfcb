"""The plain helpers the nodes share: shared parameters, config base, loop report."""

from __future__ import annotations

from dataclasses import dataclass
import json
from typing import Any

import pytest

from hyst_node_common.node_params import realtime_loop_params
from hyst_node_common.paramspec import ConfigError, NodeConfig, ParamSpec
from hyst_node_common.realtime import LOOP_STATS_TAG, node_loop, stop_and_report


def test_realtime_loop_params_in_each_nodes_wording() -> None:
    thread, priority, lock = realtime_loop_params('real time', 'run the control loop')
    assert (thread.name, priority.name, lock.name) == (
        'realtime_thread',
        'realtime_priority',
        'realtime_lock_memory',
    )
    assert thread.description == (
        'real time: run the control loop on a dedicated thread that sleeps to absolute '
        'monotonic deadlines (false: an rclpy wall timer)'
    )
    assert (priority.kind, priority.minimum, priority.maximum) == ('int', 0, 99)
    assert lock.description == 'real time: lock the process memory (mlockall) where permitted'
    assert realtime_loop_params('realtime', 'integrate')[0].description.startswith(
        'realtime: integrate on a dedicated thread'
    )


PARAMS = (
    ParamSpec('rate_hz', 'double', 'a rate', minimum=0.0, exclusive_minimum=True),
    ParamSpec('count', 'int', 'a count', minimum=0),
)


@dataclass(frozen=True)
class Small(NodeConfig):
    """A config of two parameters and one relation between them."""

    PARAMS = PARAMS
    SECTION = '/small'

    rate_hz: float
    count: int

    def check_consistency(self, section: str) -> None:
        """Need count below rate_hz."""
        if self.count >= self.rate_hz:
            raise ConfigError(f'{section}: count >= rate_hz')


def test_node_config_validates_round_trips_and_replaces() -> None:
    cfg = Small.from_params({'rate_hz': 10, 'count': 3})
    assert cfg == Small(10.0, 3) and isinstance(cfg.rate_hz, float)
    assert cfg.to_params() == {'rate_hz': 10.0, 'count': 3}
    assert cfg.replace({'count': 4}) == Small(10.0, 4)
    with pytest.raises(ConfigError, match=r'/small: count >= rate_hz'):
        cfg.replace({'count': 10})
    with pytest.raises(ConfigError, match=r'/other.rate_hz = -1'):
        Small.from_params({'rate_hz': -1, 'count': 0}, '/other')
    with pytest.raises(ConfigError, match=r'missing parameter /small.count'):
        Small.from_params({'rate_hz': 1.0})


class ListLogger:
    """Collects log lines."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, message: str) -> None:
        self.lines.append(message)

    def warning(self, message: str) -> None:
        self.lines.append(message)


class FakeLoop:
    """Counts a last tick when it stops, as a loop thread may."""

    def __init__(self) -> None:
        self.ticks = 0
        self.stopped = False

    def stop(self) -> None:
        self.stopped = True
        self.ticks += 1

    def stats(self) -> dict[str, Any]:
        return {'periods': 7}


def test_stop_and_report_reads_the_counters_after_the_loop_stopped() -> None:
    log = ListLogger()
    loop = FakeLoop()
    stop_and_report(loop, log, lambda: {'ticks': loop.ticks})  # type: ignore[arg-type]
    assert loop.stopped and len(log.lines) == 1
    tag, _, body = log.lines[0].partition(' {')
    assert tag == LOOP_STATS_TAG and json.loads('{' + body) == {'periods': 7, 'ticks': 1}
    stop_and_report(None, log, lambda: {})
    assert len(log.lines) == 1, 'no loop, no line'


@dataclass(frozen=True)
class LoopCfg:
    """The loop's parameters."""

    realtime_priority: int = 7
    realtime_lock_memory: bool = False


def test_node_loop_takes_priority_and_lock_from_the_config() -> None:
    loop = node_loop(LoopCfg(), 1_000_000, lambda d, n: None, ListLogger(), 'x-loop')
    assert (loop.period_ns, loop._priority, loop._lock, loop._name) == (
        1_000_000,
        7,
        False,
        'x-loop',
    )
    assert not loop.running
