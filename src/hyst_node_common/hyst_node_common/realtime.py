"""
A periodic loop on a dedicated thread that sleeps to absolute monotonic deadlines.

Used by the real-time modes of the plant and the controller. The thread sleeps with
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` (libc through ctypes, which releases the
GIL), so the deadlines never drift; it asks for ``SCHED_FIFO`` at the configured priority and
the process's memory is locked with ``mlockall`` where the OS permits, and says clearly when
either is refused (the loop runs anyway). The nodes take their inputs and publish their outputs
on the loop thread itself (the hot path needs no other thread of the process), so only the loop
thread and, one step below it, the nearly idle executor thread that shares its GIL run at
SCHED_FIFO; the middleware's threads stay at ordinary priority and other processes (the
recorder, a restarted node, the ros2 CLI) keep getting CPU.
The hot path allocates nothing that Python lets it avoid: the timespec and the ring buffers are
preallocated, the callback gets the tick's deadline and wake-up time as ints. While a loop runs,
the interpreter's thread switch interval is shortened so that the loop thread gets the GIL
quickly from the executor thread.

Every tick is timed (wake-up to end of the callback). A period whose tick ends after the next
deadline is missed: the loop skips to the next deadline still ahead and counts the skipped ones.
Its :class:`~hyst_node_common.loop_monitor.LoopMonitor` judges each second of deadlines and the
owner is told once per overload episode (:mod:`hyst_node_common.loop_monitor`: the verdict, its
message and the statistics).

The loop keeps the last ``STATS_WINDOW`` wake-up and tick times; :meth:`RealtimeLoop.stats`
gives the period error (|actual period - nominal|) p50/p99/max in ms, the periods of
``LONG_PERIOD_FACTOR`` times the nominal or longer (a tick skipped, at any rate), the tick time
p50/p99/max, the deadlines missed and the overload verdict; :func:`stop_and_report` stops a
node's loop and logs them with the node's own counters.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from array import array
from collections.abc import Callable
import ctypes
import ctypes.util
import gc
import json
import os
import sys
import threading
import time
from typing import Any, Protocol

from hyst_node_common.loop_monitor import LoopMonitor, overload_message, percentile, period_stats
from hyst_node_common.timeconv import NS_PER_S

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
MCL_CURRENT = 1
MCL_FUTURE = 2
EINTR = 4
PR_SET_TIMERSLACK = 29
STATS_WINDOW = 120_000
SWITCH_INTERVAL_S = 5e-5
# The log line of a node's loop statistics when its loop stops (read by hyst run's verdict).
LOOP_STATS_TAG = 'real-time loop stats:'


class Logger(Protocol):
    """The part of an rclpy logger used here."""

    def info(self, message: str) -> Any:
        """Log at info level."""

    def warning(self, message: str) -> Any:
        """Log at warning level."""


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


_libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.restype = ctypes.c_int
_clock_nanosleep.argtypes = [
    ctypes.c_int,
    ctypes.c_int,
    ctypes.POINTER(_Timespec),
    ctypes.c_void_p,
]


def lock_memory(logger: Logger) -> bool:
    """Lock the process's current and future memory (mlockall); log and return the outcome."""
    if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        logger.info('real time: memory locked (mlockall)')
        return True
    err = ctypes.get_errno()
    logger.warning(
        f'real time: mlockall refused ({os.strerror(err)}); memory not locked, '
        'page faults may delay the loop'
    )
    return False


def request_fifo(priority: int, logger: Logger, who: str = 'loop thread') -> bool:
    """Ask SCHED_FIFO at ``priority`` for the calling thread; log and return the outcome."""
    if priority <= 0:
        logger.info(f'real time: SCHED_FIFO not requested for the {who} (priority 0)')
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        logger.warning(
            f'real time: SCHED_FIFO priority {priority} refused for the {who} '
            f'({exc}); it runs with default scheduling'
        )
        return False
    logger.info(f'real time: SCHED_FIFO priority {priority} granted to the {who}')
    return True


class RealtimeLoop:
    """
    Call ``tick(deadline_ns, now_ns)`` every ``period_ns`` on a dedicated thread.

    ``deadline_ns`` is the tick's absolute CLOCK_MONOTONIC deadline (start + k period) and
    ``now_ns`` the time the thread woke. A tick that overruns does not shift later deadlines:
    when a tick ends after the next deadline, the deadlines passed are counted in ``missed`` and
    skipped (callers that must integrate every period, like the plant, compute what is due from
    ``now_ns``). ``on_overload(report)`` is called from the loop thread when the loop starts or
    stops holding its rate (:class:`LoopMonitor`); the default logs :func:`overload_message`.
    """

    def __init__(
        self,
        period_ns: int,
        tick: Callable[[int, int], None],
        logger: Logger,
        priority: int = 0,
        lock: bool = False,
        name: str = 'rt-loop',
        on_overload: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        """Prepare the loop (not started); ``priority`` 0 means no SCHED_FIFO request."""
        if period_ns <= 0:
            raise ValueError(f'period_ns must be positive, got {period_ns}')
        self.period_ns = period_ns
        self._tick = tick
        self._logger = logger
        self._priority = priority
        self._lock = lock
        self._name = name
        self._running = False
        self._thread: threading.Thread | None = None
        self._wakeups = array('q', bytes(8 * STATS_WINDOW))
        self._ticks = array('q', bytes(8 * STATS_WINDOW))
        self._count = 0
        self.missed = 0
        self.monitor = LoopMonitor(period_ns)
        self._on_overload = on_overload or self._log_overload
        self.overload_reports: list[dict[str, Any]] = []
        self.sched_fifo = False
        self.caller_fifo = False
        self._caller_tid: int | None = None
        self.memory_locked = False
        self.start_ns = 0
        self._cpu0_s = time.process_time()
        self._old_switch = sys.getswitchinterval()
        self.error: BaseException | None = None

    def _log_overload(self, report: dict[str, Any]) -> None:
        message = overload_message(self._name, self.period_ns, report)
        if report['overloaded']:
            self._logger.warning(message)
        else:
            self._logger.info(message)

    def start(self) -> None:
        """Start the thread; the first deadline is one period from now."""
        if self._thread is not None:
            return
        if self._lock:
            self.memory_locked = lock_memory(self._logger)
        if self._priority > 1:
            # The starting thread (the executor's) holds the GIL now and then (parameter
            # services, timers): at ordinary priority, preempted while holding it, it would keep
            # the loop waiting for the GIL (priority inversion). It is nearly idle (the loop
            # takes and publishes itself), so one FIFO step below the loop costs others nothing.
            self.caller_fifo = request_fifo(self._priority - 1, self._logger, 'executor thread')
            if self.caller_fifo:
                self._caller_tid = threading.get_native_id()
        gc.freeze()  # objects of start-up are never scanned again: short collections
        self._running = True
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        ready = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(ready,), name=self._name, daemon=True
        )
        self._thread.start()
        ready.wait()

    def stop(self) -> None:
        """Stop the thread and wait for it (at most a few periods)."""
        self._running = False
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join()
            sys.setswitchinterval(self._old_switch)
            if self._caller_tid is not None:  # the process may go on (tests, other nodes)
                try:
                    os.sched_setscheduler(self._caller_tid, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass  # gone, or not permitted: nothing to undo
                self._caller_tid = None
                self.caller_fifo = False
            if self.memory_locked:
                _libc.munlockall()
                self.memory_locked = False

    @property
    def running(self) -> bool:
        """Return True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def _run(self, ready: threading.Event) -> None:
        self.sched_fifo = request_fifo(self._priority, self._logger)
        # Without SCHED_FIFO the kernel may defer a timed wake-up by the thread's timer slack
        # (50 us by default); 1 ns asks for the deadline itself.
        _libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
        period = self.period_ns
        ts = _Timespec()
        wakeups, ticks = self._wakeups, self._ticks
        window = STATS_WINDOW
        tick = self._tick
        monitor = self.monitor
        clock = time.clock_gettime_ns
        mono = time.CLOCK_MONOTONIC
        deadline = clock(mono) + period
        self.start_ns = deadline - period
        self._cpu0_s = time.process_time()
        ready.set()
        try:
            while self._running:
                ts.tv_sec, ts.tv_nsec = divmod(deadline, NS_PER_S)
                while _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ts, None) == EINTR:
                    pass
                now = clock(mono)
                tick(deadline, now)
                end = clock(mono)
                slot = self._count % window
                wakeups[slot] = now
                ticks[slot] = end - now
                self._count += 1
                deadline += period
                late = 0
                if end >= deadline:  # ended after the next deadline: skip, count, stay aligned
                    late = (end - deadline) // period + 1
                    self.missed += late
                    deadline += late * period
                report = monitor.record(now, end, late)
                if report is not None:
                    self.overload_reports.append(report)
                    self._on_overload(report)
        except BaseException as exc:  # noqa: BLE001 - reported by the owner, loop ends
            self.error = exc
            self._logger.warning(f'real time loop {self._name} stopped: {exc!r}')

    def reset_stats(self) -> None:
        """Forget the wake-ups, tick times and verdicts so far (e.g. those of start-up)."""
        self._count = 0
        self.missed = 0
        self.monitor.reset()
        self._cpu0_s = time.process_time()

    def stats(self) -> dict[str, Any]:
        """Return period error and tick time p50/p99/max [ms], misses and the overload verdict."""
        n = min(self._count, STATS_WINDOW)
        start = self._count - n
        ticks = sorted(self._ticks[(start + i) % STATS_WINDOW] / 1e6 for i in range(n))
        out = period_stats(
            self._wakeups,
            self._count,
            self.period_ns,
            sched_fifo=self.sched_fifo,
            missed=self.missed,
        )
        out.update(
            tick_p50_ms=percentile(ticks, 0.5),
            tick_p99_ms=percentile(ticks, 0.99),
            tick_max_ms=ticks[-1] if ticks else float('nan'),
        )
        out.update(self.monitor.summary())
        cpu_s = time.process_time() - self._cpu0_s
        periods = max(1, out['deadlines'] or self._count)
        # The whole process's CPU time (every thread: loop, executor, middleware) per period.
        out.update(process_cpu_s=cpu_s, cpu_per_period_ms=1e3 * cpu_s / periods)
        return out


class LoopParams(Protocol):
    """A node config with the parameters of ``node_params.realtime_loop_params``."""

    @property
    def realtime_priority(self) -> int:
        """Return the SCHED_FIFO priority of the loop thread (0: do not ask)."""

    @property
    def realtime_lock_memory(self) -> bool:
        """Return True to lock the process memory."""


def node_loop(
    cfg: LoopParams, period_ns: int, tick: Callable[[int, int], None], logger: Logger, name: str
) -> RealtimeLoop:
    """Return a node's loop (not started) with the priority and memory lock of its ``cfg``."""
    return RealtimeLoop(
        period_ns,
        tick,
        logger,
        priority=cfg.realtime_priority,
        lock=cfg.realtime_lock_memory,
        name=name,
    )


def stop_and_report(
    loop: RealtimeLoop | None, logger: Logger, counters: Callable[[], dict[str, Any]]
) -> None:
    """
    Stop ``loop`` (if any) and log its statistics with the owner's ``counters()``, as JSON.

    ``counters`` is called once the loop thread has ended, so that its last tick is counted;
    the line is ``LOOP_STATS_TAG`` followed by the JSON object.
    """
    if loop is None:
        return
    loop.stop()
    stats = loop.stats()
    stats.update(counters())
    logger.info(f'{LOOP_STATS_TAG} {json.dumps(stats)}')
