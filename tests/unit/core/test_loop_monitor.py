"""LoopMonitor, holdable_rate_hz and Throttle: known answers with made-up tick times."""

from __future__ import annotations

import pytest

from hyst_node_common.loop_monitor import (
    holdable_rate_hz,
    LoopMonitor,
    overload_message,
    OVERLOAD_MISS_FRACTION,
)
from hyst_node_common.throttle import Throttle

PERIOD_NS = 1_000_000  # 1 kHz: a window is 1000 deadlines


def feed(monitor: LoopMonitor, ticks: int, tick_ns: int, missed_every: int = 0) -> list[dict]:
    """Feed ``ticks`` ticks of ``tick_ns``; every ``missed_every``-th tick skips one deadline."""
    reports = []
    for k in range(ticks):
        missed = 1 if missed_every and k % missed_every == 0 else 0
        report = monitor.record(0, tick_ns, missed)
        if report is not None:
            reports.append(report)
    return reports


def test_a_loop_that_holds_its_rate_reports_nothing() -> None:
    monitor = LoopMonitor(PERIOD_NS)
    assert feed(monitor, 5000, 200_000) == []
    summary = monitor.summary()
    assert summary['windows'] == 5 and summary['deadlines'] == 5000
    assert summary['overloaded'] is False and summary['deadlines_missed'] == 0
    assert summary['holdable_hz'] == 2000.0  # 0.2 ms ticks: 0.5 ms is 2.5 tick times


def test_over_one_percent_missed_is_said_once_per_episode_with_the_figures() -> None:
    monitor = LoopMonitor(PERIOD_NS)
    # 1 tick in 50 skips a deadline: 2 % of the deadlines missed, over the 1 % limit.
    reports = feed(monitor, 3 * 981, 600_000, missed_every=50)
    assert len(reports) == 1, 'an overload episode is said once, not every window'
    first = reports[0]
    assert first['overloaded'] is True
    assert first['miss_fraction'] > OVERLOAD_MISS_FRACTION
    assert first['deadlines'] >= monitor.window_deadlines
    assert first['tick_p99_ms'] == pytest.approx(0.6)
    assert first['holdable_hz'] == 500.0  # 2 ms >= 2 x 0.6 ms; 1 ms is not
    text = overload_message('controller-loop', PERIOD_NS, first)
    assert text.startswith('controller-loop: cannot hold 1000 Hz:')
    assert 'it can hold about 500 Hz' in text and 'control_period_s 0.002' in text
    # Back under the limit: said once, and the summary keeps the verdict of the run.
    back = feed(monitor, 3000, 200_000)
    assert [r['overloaded'] for r in back] == [False]
    assert 'holding 1000 Hz again' in overload_message('controller-loop', PERIOD_NS, back[0])
    summary = monitor.summary()
    assert summary['overloaded'] is True and summary['overload_episodes'] == 1
    assert summary['overloaded_windows'] >= 2
    assert summary['worst_window_miss_fraction'] > OVERLOAD_MISS_FRACTION


def test_exactly_at_the_limit_is_not_overload() -> None:
    monitor = LoopMonitor(PERIOD_NS)
    # 10 of 1000 deadlines missed (1 %): 990 ticks, 10 of which skipped one deadline each.
    reports = feed(monitor, 990, 100_000, missed_every=99)
    assert monitor.windows == 1 and monitor.total_missed == 10
    assert reports == [] and monitor.summary()['overloaded'] is False


def test_reset_forgets_the_start_up() -> None:
    monitor = LoopMonitor(PERIOD_NS)
    feed(monitor, 990, 100_000, missed_every=9)
    monitor.reset()
    assert monitor.summary()['overloaded'] is False and monitor.total_deadlines == 0


@pytest.mark.parametrize(
    ('tick_ms', 'rate'),
    [(0.05, 5000.0), (0.3, 1000.0), (0.6, 500.0), (2.4, 200.0), (30.0, 10.0), (100.0, 10.0)],
)
def test_holdable_rate(tick_ms: float, rate: float) -> None:
    assert holdable_rate_hz(tick_ms * 1e6) == rate


def test_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match='period_ns must be positive'):
        LoopMonitor(0)


def test_throttle_lets_one_call_per_period_through_per_key() -> None:
    throttle = Throttle(3600.0)
    assert throttle.due('late') is True
    assert throttle.due('late') is False
    assert throttle.due('rejected') is True, 'keys are throttled independently'
    assert Throttle(0.0).due('x') and Throttle(0.0).due('x')
