"""
The recorder's take thread: raw subscriptions outside any executor, waited on in one wait set.

An executor takes one message per ready subscription and wake-up (rclpy's rebuilds its wait
set each time, and rclpy 7.1's EventsExecutor fails on callbacks that take message info).
:class:`TakeThread` instead waits on the subscriptions in one wait set, reused until the
subscription list changes, and takes up to ``TAKE_BATCH`` messages of each ready one per turn,
with their info, under its owner's lock; what is left waits for the topic's next turn, so that
a topic that arrives faster than the recorder writes cannot hold back the others. After a stop
signal :meth:`TakeThread.drain` takes what DDS already delivered. ``hyst_lab.ros.recorder_node``
binds it to its topics (:class:`TopicState`), its bag and its lock.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
import threading
import time
from typing import Any

from rclpy.context import Context
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rosbags.interfaces import Qos

from hyst_node_common.timeconv import s_to_ns

WAIT_TIMEOUT_S = 0.1  # the longest wait on the subscriptions: how soon a stop is seen anyway
DRAIN_LIMIT_S = 0.5  # after a stop signal, at most this long taking pending messages
DRAIN_IDLE_S = 0.05  # ... and stop as soon as none arrived for this long
# Messages taken from one subscription before the next ready one gets its turn. Draining a
# topic to empty let one that arrives faster than the recorder writes (a 3 kHz run on an
# overloaded machine) hold the take thread for seconds, while the others overflowed their
# DDS histories.
TAKE_BATCH = 100


@dataclass
class TopicState:
    """What the recorder knows about one requested topic."""

    name: str
    type_name: str | None
    best_effort: bool
    subscription: Any = None  # an rclpy C subscription handle, outside any executor
    msg_class: Any = None
    offered_qos: list[Qos] | None = None
    registered: bool = False


class TakeThread:
    """
    Take every queued message of the subscribed ``topics`` with its info, in a thread.

    ``record(state, data, info)`` gets each message (raw CDR bytes and the rclpy message
    info) with ``lock`` held, and ``after_turn()`` runs, lock held, after each turn over the
    ready subscriptions; no message is taken once ``closed()`` is true. An error of the thread
    ends it and goes to ``failed(exc)``.
    """

    def __init__(
        self,
        context: Context,
        topics: Mapping[str, TopicState],
        lock: threading.Lock,
        record: Callable[[TopicState, bytes, dict[str, Any]], None],
        after_turn: Callable[[], None],
        closed: Callable[[], bool],
        failed: Callable[[Exception], None],
    ) -> None:
        """Prepare the thread (not started) for ``topics`` in ``context``."""
        self._context = context
        self._topics = topics
        self._lock = lock
        self._record = record
        self._after_turn = after_turn
        self._closed = closed
        self._failed = failed
        self._stopping = False
        self._subs_changed = True
        self._wake = _rclpy.GuardCondition(context.handle)
        self._thread = threading.Thread(target=self._run, name='recorder-take', daemon=True)

    def start(self) -> None:
        """Start taking."""
        self._thread.start()

    def add(self, state: TopicState, subscription: Any) -> None:
        """Give ``state`` its raw ``subscription`` and wake the thread to wait on it too."""
        with self._lock:
            state.subscription = subscription
            self._subs_changed = True
        self._wake.trigger_guard_condition()

    def _run(self) -> None:
        """Run :meth:`_take_messages`; an error ends the thread and goes to ``failed``."""
        try:
            self._take_messages()
        except Exception as exc:  # noqa: BLE001 - reported by the owner, then it stops
            self._failed(exc)

    def _take_messages(self) -> None:
        """Wait on the subscriptions and take the queued messages of each ready one, by turns."""
        states: list[TopicState] = []
        wait_set: Any = None
        while not self._stopping:
            with self._lock:
                if self._subs_changed or wait_set is None:
                    states = [s for s in self._topics.values() if s.subscription is not None]
                    wait_set = _rclpy.WaitSet(len(states), 1, 0, 0, 0, 0, self._context.handle)
                    self._subs_changed = False
            wait_set.clear_entities()
            for state in states:
                wait_set.add_subscription(state.subscription)
            wait_set.add_guard_condition(self._wake)
            wait_set.wait(s_to_ns(WAIT_TIMEOUT_S))
            ready = set(wait_set.get_ready_entities('subscription'))
            with self._lock:
                for state in states:
                    if state.subscription.pointer in ready:
                        self._take(state, TAKE_BATCH)
                self._after_turn()

    def _take(self, state: TopicState, limit: int) -> int:
        """
        Take and record up to ``limit`` queued messages of one topic (lock held).

        Return how many were taken; what is left waits for the topic's next turn (the wait
        set finds it ready again at once).
        """
        handle, n = state.subscription, 0
        while n < limit and not self._closed():
            with handle:
                taken = handle.take_message(state.msg_class, True)
            if taken is None:
                break
            self._record(state, taken[0], taken[1])
            n += 1
        return n

    def drain(self, limit_s: float = DRAIN_LIMIT_S, idle_s: float = DRAIN_IDLE_S) -> None:
        """Stop the thread, then take what arrives until ``idle_s`` passes with nothing."""
        self.stop()
        deadline = time.monotonic() + limit_s
        idle_since = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - idle_since < idle_s:
            with self._lock:
                taken = sum(
                    self._take(s, TAKE_BATCH)
                    for s in self._topics.values()
                    if s.subscription is not None
                )
            if taken:
                idle_since = time.monotonic()
            else:
                time.sleep(0.005)

    def stop(self) -> None:
        """Stop the thread and wait for it (unless called from it)."""
        self._stopping = True
        self._wake.trigger_guard_condition()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
