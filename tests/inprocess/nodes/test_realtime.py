"""
Real time, without timing assertions: the loop thread, and the plant locked to wall time.

The plant's catch-up is driven with made-up wake-up times (deterministic): a late wake-up
integrates every period it missed, counted and logged, at most ``realtime_max_catchup_steps``
per tick, and physics never falls behind silently. The loop thread is run briefly to check
that it ticks, reports its statistics and says whether SCHED_FIFO was granted.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

from node_helpers import record_logger
from rclpy.context import Context
from rclpy.parameter import Parameter

from hyst_node_common.loop_monitor import period_stats
from hyst_node_common.realtime import RealtimeLoop
from hyst_sim.plant_node import PlantNode
from hyst_sim.realtime_drive import RealtimeDrive

DT_NS = 1_000_000


class ListLogger:
    """Collects log lines."""

    def __init__(self) -> None:
        """Start empty."""
        self.lines: list[str] = []

    def info(self, message: str) -> None:
        """Keep an info line."""
        self.lines.append(message)

    def warning(self, message: str) -> None:
        """Keep a warning line."""
        self.lines.append(message)


def test_period_stats_count_skipped_ticks_at_any_rate() -> None:
    """At 200 Hz a period of twice the nominal or longer is counted, a nominal one is not."""
    ms = 1_000_000
    wakeups = [0, 5 * ms, 10 * ms, 21 * ms, 26 * ms, 36 * ms]  # periods 5, 5, 11, 5, 10 ms
    stats = period_stats(wakeups, len(wakeups), 5 * ms)
    assert stats['periods'] == 5
    assert stats['periods_over_2x'] == 2  # the 11 ms and the 10 ms period, not the 5 ms ones
    assert stats['period_error_max_ms'] == 6.0
    assert stats['period_error_p50_ms'] == 0.0


def test_plant_catches_up_with_wall_time(ros_context: Context) -> None:
    plant = PlantNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('mode', value='realtime'),
            Parameter('realtime_max_catchup_steps', value=50),
        ],
    )
    try:
        log = record_logger(plant)
        plant.rt_loop = SimpleNamespace(start_ns=0)  # type: ignore[assignment]
        plant.catchup.start(DT_NS)  # started: t = 0 at monotonic time 0
        assert isinstance(plant.drive, RealtimeDrive)
        tick = plant.drive.tick  # what the loop thread calls
        tick(DT_NS, DT_NS)  # on time: one period
        assert plant.timeline.steps == 1 and plant.catchup.late == 0
        tick(2 * DT_NS, 6 * DT_NS)  # woke 4 periods late: integrates all 5
        assert plant.timeline.steps == 6 and plant.catchup.late == 4
        assert any('late' in m for m in log.messages('warning'))
        tick(7 * DT_NS, 6 * DT_NS + 10)  # nothing due yet
        assert plant.timeline.steps == 6
        tick(7 * DT_NS, 206 * DT_NS)  # 200 due: 50 now, the rest next ticks
        assert plant.timeline.steps == 56
        tick(207 * DT_NS, 207 * DT_NS)
        tick(208 * DT_NS, 208 * DT_NS)
        tick(209 * DT_NS, 209 * DT_NS)
        tick(210 * DT_NS, 210 * DT_NS)
        assert plant.timeline.steps == 210, 'physics fell behind wall time'
    finally:
        plant.rt_loop = None
        plant.destroy_node()


def test_loop_thread_ticks_and_reports() -> None:
    log = ListLogger()
    ticks: list[tuple[int, int]] = []
    loop = RealtimeLoop(DT_NS, lambda d, n: ticks.append((d, n)), log, priority=10)
    loop.start()
    try:
        deadline = time.monotonic() + 10.0
        while len(ticks) < 20 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        loop.stop()
    assert len(ticks) >= 20
    deadlines = [d for d, _ in ticks]
    assert all(b > a and (b - a) % DT_NS == 0 for a, b in zip(deadlines, deadlines[1:]))
    assert all(n >= d for d, n in ticks), 'a tick ran before its deadline'
    stats = loop.stats()
    assert set(stats) >= {
        'period_error_p50_ms',
        'period_error_p99_ms',
        'period_error_max_ms',
        'periods_over_2x',
        'sched_fifo',
    }
    assert any('SCHED_FIFO' in line for line in log.lines)
    assert not loop.running
