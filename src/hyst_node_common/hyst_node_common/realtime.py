"""
A periodic loop on a dedicated thread that sleeps to absolute monotonic deadlines.

Used by the real-time modes of the plant and the controller. The thread sleeps with
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` (libc through ctypes, which releases the
GIL), so the deadlines never drift; it asks for ``SCHED_FIFO`` at the configured priority and
the process's memory is locked with ``mlockall`` where the OS permits, and says clearly when
either is refused (the loop runs anyway). The hot path allocates nothing that Python lets it
avoid: the timespec and the ring buffer of wake-up times are preallocated, the callback gets
the tick's deadline and wake-up time as ints. While a loop runs, the interpreter's thread switch
interval is shortened so that the loop thread gets the GIL quickly from the executor thread,
and the thread that starts the loop (the executor's) runs at the next lower FIFO priority, so
that it is never preempted by ordinary processes while it holds the GIL the loop needs; the
process's other threads (the middleware's: DDS reception, events) get the priority below that,
so that message delivery is not starved by ordinary load either.

The loop keeps the last ``STATS_WINDOW`` wake-up times; :meth:`RealtimeLoop.stats` gives the
period error (|actual period - nominal|) p50/p99/max in ms, the periods over
``LONG_PERIOD_MS`` and whether SCHED_FIFO was granted.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from array import array
from collections.abc import Callable
import ctypes
import ctypes.util
import gc
import os
import sys
import threading
import time
from typing import Any, Protocol

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
MCL_CURRENT = 1
MCL_FUTURE = 2
EINTR = 4
PR_SET_TIMERSLACK = 29
NS_PER_S = 1_000_000_000
STATS_WINDOW = 120_000
LONG_PERIOD_MS = 2.0
SWITCH_INTERVAL_S = 5e-5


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


def raise_other_threads(priority: int, logger: Logger) -> list[int]:
    """Give SCHED_FIFO ``priority`` to this process's other threads still at SCHED_OTHER."""
    me = threading.get_native_id()
    raised: list[int] = []
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return raised
    for tid in tids:
        if tid == me:
            continue
        try:
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            raised.append(tid)
        except OSError as exc:
            logger.warning(f'real time: SCHED_FIFO refused for middleware thread {tid} ({exc})')
            return raised
    logger.info(f'real time: {len(raised)} middleware thread(s) at SCHED_FIFO priority {priority}')
    return raised


def restore_default(tids: list[int]) -> None:
    """Return the threads ``tids`` (those still alive) to SCHED_OTHER."""
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass  # gone, or not permitted: nothing to undo


class RealtimeLoop:
    """
    Call ``tick(deadline_ns, now_ns)`` every ``period_ns`` on a dedicated thread.

    ``deadline_ns`` is the tick's absolute CLOCK_MONOTONIC deadline (start + k period) and
    ``now_ns`` the time the thread woke. A tick that overruns does not shift later deadlines;
    when the loop wakes after more than one deadline has passed, the deadlines in between are
    counted in ``missed`` and the callback runs once (callers that must integrate every period,
    like the plant, compute what is due from ``now_ns``).
    """

    def __init__(
        self,
        period_ns: int,
        tick: Callable[[int, int], None],
        logger: Logger,
        priority: int = 0,
        lock: bool = False,
        name: str = 'rt-loop',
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
        self._count = 0
        self.missed = 0
        self.sched_fifo = False
        self.caller_fifo = False
        self.middleware_threads = 0
        self._raised: list[int] = []
        self.memory_locked = False
        self.start_ns = 0
        self._old_switch = sys.getswitchinterval()
        self.error: BaseException | None = None

    def start(self) -> None:
        """Start the thread; the first deadline is one period from now."""
        if self._thread is not None:
            return
        if self._lock:
            self.memory_locked = lock_memory(self._logger)
        if self._priority > 1:
            # The starting thread (the executor's) holds the GIL that the loop needs: at a lower
            # FIFO priority it is not preempted by ordinary processes while holding it.
            self.caller_fifo = request_fifo(self._priority - 1, self._logger, 'executor thread')
            if self.caller_fifo:
                self._raised.append(threading.get_native_id())
        if self._priority > 2:
            # The middleware's threads (DDS reception, events) deliver the messages the loop
            # uses: one step lower again, so that ordinary load does not delay them.
            others = raise_other_threads(self._priority - 2, self._logger)
            self.middleware_threads = len(others)
            self._raised.extend(others)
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
            restore_default(self._raised)  # the process may go on (tests, other nodes)
            self._raised = []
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
        wakeups = self._wakeups
        window = STATS_WINDOW
        tick = self._tick
        clock = time.clock_gettime_ns
        mono = time.CLOCK_MONOTONIC
        deadline = clock(mono) + period
        self.start_ns = deadline - period
        ready.set()
        try:
            while self._running:
                ts.tv_sec, ts.tv_nsec = divmod(deadline, NS_PER_S)
                while _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ts, None) == EINTR:
                    pass
                now = clock(mono)
                wakeups[self._count % window] = now
                self._count += 1
                tick(deadline, now)
                deadline += period
                if now >= deadline:  # woke after the next deadline: skip, count, stay aligned
                    late = (now - deadline) // period + 1
                    self.missed += late
                    deadline += late * period
        except BaseException as exc:  # noqa: BLE001 - reported by the owner, loop ends
            self.error = exc
            self._logger.warning(f'real time loop {self._name} stopped: {exc!r}')

    def reset_stats(self) -> None:
        """Forget the wake-ups so far (e.g. those of start-up and discovery)."""
        self._count = 0
        self.missed = 0

    def stats(self) -> dict[str, Any]:
        """Return period error p50/p99/max [ms], periods over 2 ms, ticks, SCHED_FIFO."""
        return period_stats(
            self._wakeups,
            self._count,
            self.period_ns,
            sched_fifo=self.sched_fifo,
            missed=self.missed,
        )


def period_stats(wakeups: Any, count: int, period_ns: int, **extra: Any) -> dict[str, Any]:
    """Return the period statistics of the last wake-up times in a ring buffer of ``count``."""
    n = min(count, len(wakeups))
    start = count - n
    times = [wakeups[(start + i) % len(wakeups)] for i in range(n)]
    periods = [b - a for a, b in zip(times, times[1:])]
    errors = sorted(abs(p - period_ns) / 1e6 for p in periods)

    def pct(q: float) -> float:
        if not errors:
            return float('nan')
        return float(errors[min(len(errors) - 1, int(q * (len(errors) - 1) + 0.5))])

    out: dict[str, Any] = {
        'periods': len(periods),
        'period_error_p50_ms': pct(0.5),
        'period_error_p99_ms': pct(0.99),
        'period_error_max_ms': errors[-1] if errors else float('nan'),
        'periods_over_2ms': sum(1 for p in periods if p > LONG_PERIOD_MS * 1e6),
    }
    out.update(extra)
    return out
