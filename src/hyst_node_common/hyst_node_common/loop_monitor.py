"""
Judging a periodic loop: its overload verdict, its period and tick-time statistics (no OS calls).

:class:`LoopMonitor` judges each second of a loop's deadlines: more than
``OVERLOAD_MISS_FRACTION`` of them missed means the loop cannot hold its rate, and the owner is
told once per overload episode (:func:`overload_message`), with the figures and the rate that
the tick time allows (:func:`holdable_rate_hz`). :func:`period_stats` gives the period error
(|actual period - nominal|) p50/p99/max in ms of a ring buffer of wake-up times and the periods
of ``LONG_PERIOD_FACTOR`` times the nominal or longer (a tick skipped, at any rate). The loop
itself is :class:`hyst_node_common.realtime.RealtimeLoop`, which feeds a monitor from its
thread; the monitor is ROS-free and allocation-free per tick, so that tests feed it too.
"""

from __future__ import annotations

from array import array
from typing import Any

from hyst_node_common.health import Status

LONG_PERIOD_FACTOR = 2  # a period this many times the nominal or longer skipped a tick
# Overload: more than this fraction of the deadlines of one judged window missed.
OVERLOAD_MISS_FRACTION = 0.01
OVERLOAD_WINDOW_S = 1.0
# A rate is holdable when its period is at least this many p99 tick times (the rest of the
# period is left to the middleware, the executor and the other processes of the loop).
HOLDABLE_HEADROOM = 2.0
STANDARD_RATES_HZ = (5000.0, 2000.0, 1000.0, 500.0, 250.0, 200.0, 100.0, 50.0, 20.0, 10.0)


def holdable_rate_hz(tick_ns: float, rates_hz: tuple[float, ...] = STANDARD_RATES_HZ) -> float:
    """
    Return the highest of ``rates_hz`` whose period is at least HOLDABLE_HEADROOM tick times.

    ``tick_ns`` is a high percentile of the loop's tick time; the lowest rate is returned when
    none qualifies.
    """
    for rate in sorted(rates_hz, reverse=True):
        if 1e9 / rate >= HOLDABLE_HEADROOM * tick_ns:
            return rate
    return min(rates_hz)


def percentile(sorted_values: list[float], q: float) -> float:
    """Return the value at index round(q (n - 1)) of ``sorted_values`` (n values); NaN if none."""
    if not sorted_values:
        return float('nan')
    return sorted_values[min(len(sorted_values) - 1, int(q * (len(sorted_values) - 1) + 0.5))]


class LoopMonitor:
    """
    Judge a periodic loop, one window of deadlines (``window_s``) at a time.

    Fed once per tick with :meth:`record` (deadline, wake-up and end times, and the deadlines
    missed since the last tick). At the end of each window the fraction of its deadlines missed
    is compared with ``miss_fraction``: above it, the loop cannot hold its rate. ROS-free and
    allocation-free per tick, so that it runs in the loop thread and in tests alike.
    """

    def __init__(
        self,
        period_ns: int,
        window_s: float = OVERLOAD_WINDOW_S,
        miss_fraction: float = OVERLOAD_MISS_FRACTION,
    ) -> None:
        """Prepare an empty monitor for a loop of ``period_ns``."""
        if period_ns <= 0:
            raise ValueError(f'period_ns must be positive, got {period_ns}')
        self.period_ns = period_ns
        self.miss_fraction = miss_fraction
        self.window_deadlines = max(1, int(round(window_s * 1e9 / period_ns)))
        self._window_ticks = array('q', bytes(8 * self.window_deadlines))
        self.reset()

    def reset(self) -> None:
        """Forget everything recorded so far."""
        self._n_ticks = 0
        self._deadlines = 0
        self._missed = 0
        self.total_deadlines = 0
        self.total_missed = 0
        self.windows = 0
        self.overloaded_windows = 0
        self.overloaded = False  # the last judged window was over the limit
        self.episodes = 0
        self.worst_fraction = 0.0
        self.worst_window: dict[str, Any] | None = None

    def record(self, wake_ns: int, end_ns: int, missed: int) -> dict[str, Any] | None:
        """
        Record one tick; return the window's report when a window ends with a change of verdict.

        ``missed`` counts the deadlines skipped after this tick (it ended after them). The
        report of a window that starts an overload episode has ``overloaded`` True; the first
        window back under the limit after an episode reports ``overloaded`` False. Other
        windows return None.
        """
        if self._n_ticks < self.window_deadlines:
            self._window_ticks[self._n_ticks] = end_ns - wake_ns
        self._n_ticks += 1
        self._deadlines += 1 + missed
        self._missed += missed
        if self._deadlines < self.window_deadlines:
            return None
        return self._judge()

    def _judge(self) -> dict[str, Any] | None:
        n_ticks = min(self._n_ticks, self.window_deadlines)
        ticks = sorted(self._window_ticks[i] / 1e6 for i in range(n_ticks))
        fraction = self._missed / self._deadlines
        window = {
            'deadlines': self._deadlines,
            'missed': self._missed,
            'miss_fraction': fraction,
            'tick_p50_ms': percentile(ticks, 0.5),
            'tick_p99_ms': percentile(ticks, 0.99),
            'tick_max_ms': ticks[-1] if ticks else float('nan'),
        }
        window['holdable_hz'] = holdable_rate_hz(window['tick_p99_ms'] * 1e6)
        self.total_deadlines += self._deadlines
        self.total_missed += self._missed
        self.windows += 1
        self._n_ticks = self._deadlines = self._missed = 0
        over = fraction > self.miss_fraction
        if over:
            self.overloaded_windows += 1
        if fraction >= self.worst_fraction:
            self.worst_fraction, self.worst_window = fraction, window
        changed = over != self.overloaded
        self.overloaded = over
        if over and changed:
            self.episodes += 1
        if not changed:
            return None
        return dict(window, overloaded=over)

    def summary(self) -> dict[str, Any]:
        """Return the verdict over every judged window (for the loop's final statistics)."""
        worst = self.worst_window or {}
        return {
            'rate_hz': 1e9 / self.period_ns,
            'windows': self.windows,
            'deadlines': self.total_deadlines,
            'deadlines_missed': self.total_missed,
            'overloaded': self.overloaded_windows > 0,
            'overloaded_windows': self.overloaded_windows,
            'overload_episodes': self.episodes,
            'worst_window_miss_fraction': self.worst_fraction,
            'holdable_hz': worst.get('holdable_hz', holdable_rate_hz(0.0)),
        }

    def add_figures(
        self, status: Status, overloaded: str, missed_in_period: int | None = None
    ) -> None:
        """
        Add the verdict's figures to a node's ``status``; warn ``overloaded`` while overloaded.

        The deadlines missed (and, if given, those missed in the status's period), the
        overloaded windows and the holdable rate, as :meth:`summary` gives them.
        """
        summary = self.summary()
        status.add('deadlines_missed', summary['deadlines_missed'])
        if missed_in_period is not None:
            status.add('deadlines_missed_in_period', missed_in_period)
        status.add('overloaded_windows', summary['overloaded_windows'])
        status.add('holdable_hz', summary['holdable_hz'])
        if self.overloaded:
            status.warn(overloaded)


def overload_message(who: str, period_ns: int, report: dict[str, Any]) -> str:
    """Return the one-line warning (or all-clear) for a window ``report`` of LoopMonitor."""
    rate = 1e9 / period_ns
    if not report['overloaded']:
        return (
            f'{who}: holding {rate:g} Hz again ({report["missed"]} of {report["deadlines"]} '
            'deadlines missed in the last window)'
        )
    return (
        f'{who}: cannot hold {rate:g} Hz: {report["missed"]} of {report["deadlines"]} deadlines '
        f'missed in the last {OVERLOAD_WINDOW_S:g} s ({100 * report["miss_fraction"]:.1f} %, '
        f'limit {100 * OVERLOAD_MISS_FRACTION:g} %); tick time p50 {report["tick_p50_ms"]:.3f} '
        f'ms, p99 {report["tick_p99_ms"]:.3f} ms, max {report["tick_max_ms"]:.3f} ms per '
        f'{period_ns / 1e6:g} ms period; it can hold about {report["holdable_hz"]:g} Hz by its '
        'tick time (control_period_s '
        f'{1.0 / report["holdable_hz"]:g}); results of this run are not a real-time result'
    )


def period_stats(wakeups: Any, count: int, period_ns: int, **extra: Any) -> dict[str, Any]:
    """Return the period statistics of the last wake-up times in a ring buffer of ``count``."""
    n = min(count, len(wakeups))
    start = count - n
    times = [wakeups[(start + i) % len(wakeups)] for i in range(n)]
    periods = [b - a for a, b in zip(times, times[1:])]
    errors = sorted(abs(p - period_ns) / 1e6 for p in periods)
    out: dict[str, Any] = {
        'periods': len(periods),
        'period_error_p50_ms': percentile(errors, 0.5),
        'period_error_p99_ms': percentile(errors, 0.99),
        'period_error_max_ms': errors[-1] if errors else float('nan'),
        'periods_over_2x': sum(1 for p in periods if p >= LONG_PERIOD_FACTOR * period_ns),
    }
    out.update(extra)
    return out
