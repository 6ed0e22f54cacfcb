"""
A lean single-threaded executor for the hot loop: one reused wait set and direct takes.

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` builds a new wait set, enters every
handle and makes a coroutine task for each callback, on every ``spin_once``; at 1 kHz lockstep
that is most of a node's CPU. :class:`LeanExecutor` keeps its wait set (rebuilt only when the
nodes' entities change), takes subscription messages and calls timers directly, and, after the
subscription callbacks of one wake-up, calls every timer that they made ready (a sim-time timer
whose clock a callback moved) without waiting again. Sim-time timers are not waited on at all
(only this executor's callbacks move sim time), so a lockstep step costs one wake-up. Callbacks
run in the same order as in the standard executor for one node: timers, then subscriptions,
then the rest. Anything else that is ready (services, clients, guard conditions, waitables such
as QoS events, polled every ``WAITABLE_POLL_S``) goes through the standard executor's path, so
parameter services and events keep working unchanged.

Subscriptions whose callback takes ``(msg, info)`` get ``info['publisher_gid']`` (bytes) too,
taken with :func:`take_with_publisher_gid`: rclpy's own message info lacks the publisher GID.

A subscription marked with :func:`poll_in_loop` is left out of the wait set: its owner takes
its messages itself, on a real-time loop thread (:func:`drain`), so that the loop does not wait
for the executor's thread to deliver them.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from array import array
import ctypes
import ctypes.util
from itertools import chain
from pathlib import Path
import struct
import sys
import time
from typing import Any, TYPE_CHECKING

import rclpy
from rclpy.clock import ROSClock
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import Float64MultiArray

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE in Jazzy's rmw/types.h
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
SERIALIZED_CAPACITY = 1024
CDR_LE = b'\x00\x01'  # encapsulation: plain CDR, little endian
# Waitables (QoS event handlers: incompatible QoS or type) are polled this often, not on every
# wake-up; they only log.
WAITABLE_POLL_S = 0.1


# -- taking a message with its publisher's GID (rcl through ctypes) ----------------------------
class _Allocator(ctypes.Structure):
    # rcutils_allocator_t: four function pointers and the state, all pointers here.
    _fields_ = [
        (name, ctypes.c_void_p)
        for name in ('allocate', 'deallocate', 'reallocate', 'zero_allocate', 'state')
    ]


class _Uint8Array(ctypes.Structure):
    _fields_ = [
        ('buffer', ctypes.POINTER(ctypes.c_uint8)),
        ('buffer_length', ctypes.c_size_t),
        ('buffer_capacity', ctypes.c_size_t),
        ('allocator', _Allocator),
    ]


class _Gid(ctypes.Structure):
    _fields_ = [
        ('implementation_identifier', ctypes.c_char_p),
        ('data', ctypes.c_uint8 * GID_SIZE),
    ]


class _MessageInfo(ctypes.Structure):
    _fields_ = [
        ('source_timestamp', ctypes.c_int64),
        ('received_timestamp', ctypes.c_int64),
        ('publication_sequence_number', ctypes.c_uint64),
        ('reception_sequence_number', ctypes.c_uint64),
        ('publisher_gid', _Gid),
        ('from_intra_process', ctypes.c_bool),
    ]


def _load(name: str) -> ctypes.CDLL:
    """Load an ROS library: already mapped by rclpy, else from the wheel or install prefix."""
    for candidate in (f'lib{name}.so', ctypes.util.find_library(name)):
        if candidate:
            try:
                return ctypes.CDLL(candidate)
            except OSError:
                pass
    prefix = Path(rclpy.__file__).resolve().parents[3]  # <prefix>/lib/pythonX.Y/site-packages
    return ctypes.CDLL(str(prefix / f'lib{name}.so'))


class _Rcl:
    """The few rcl/rcutils functions used here, loaded on first use."""

    _instance: _Rcl | None = None

    def __init__(self) -> None:
        rcl, rcutils = _load('rcl'), _load('rcutils')
        self.take = rcl.rcl_take_serialized_message
        self.take.restype = ctypes.c_int32
        self.take.argtypes = [
            ctypes.c_void_p,
            ctypes.POINTER(_Uint8Array),
            ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p,
        ]
        self.default_allocator = rcutils.rcutils_get_default_allocator
        self.default_allocator.restype = _Allocator
        self.array_init = rcutils.rcutils_uint8_array_init
        self.array_init.restype = ctypes.c_int32
        self.array_init.argtypes = [
            ctypes.POINTER(_Uint8Array),
            ctypes.c_size_t,
            ctypes.POINTER(_Allocator),
        ]
        self.reset_error = rcutils.rcutils_reset_error
        self.reset_error.restype = None

    @classmethod
    def get(cls) -> _Rcl:
        """Return the loaded functions."""
        if cls._instance is None:
            cls._instance = _Rcl()
        return cls._instance


class GidTaker:
    """Takes messages of one subscription with the publisher GID (buffers reused)."""

    def __init__(self, sub: Subscription) -> None:
        """Prepare the serialized buffer and message info of ``sub``."""
        self.sub = sub
        self.rcl = _Rcl.get()
        self.buffer = _Uint8Array()
        self.info = _MessageInfo()
        allocator = self.rcl.default_allocator()
        if (
            self.rcl.array_init(
                ctypes.byref(self.buffer), SERIALIZED_CAPACITY, ctypes.byref(allocator)
            )
            != RCL_RET_OK
        ):
            raise MemoryError('rcutils_uint8_array_init failed')

    def take_serialized(self) -> bytes | None:
        """Return the next message's CDR bytes (info in ``self.info``), or None if none waits."""
        sub = self.sub
        with sub.handle:
            ret = self.rcl.take(
                sub.handle.pointer, ctypes.byref(self.buffer), ctypes.byref(self.info), None
            )
        if ret != RCL_RET_OK:
            self.rcl.reset_error()
            if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
                return None
            raise RuntimeError(f'rcl_take_serialized_message failed ({ret})')
        return ctypes.string_at(self.buffer.buffer, self.buffer.buffer_length)

    def take(self) -> tuple[Any, dict[str, Any]] | None:
        """Return ``(message, info)`` with ``info['publisher_gid']``, or None if none waits."""
        sub = self.sub
        data = self.take_serialized()
        if data is None:
            return None
        info = self.info
        msg = None
        if sub.msg_type is Float64MultiArray:
            msg = decode_float64_multi_array(data)
        if msg is None:
            msg = deserialize_message(data, sub.msg_type)
        return msg, {
            'source_timestamp': info.source_timestamp,
            'received_timestamp': info.received_timestamp,
            'publication_sequence_number': info.publication_sequence_number,
            'reception_sequence_number': info.reception_sequence_number,
            'publisher_gid': bytes(info.publisher_gid.data),
        }


def decode_float64_multi_array(cdr: bytes) -> Float64MultiArray | None:
    """
    Return a serialized std_msgs/Float64MultiArray without layout dimensions, else None.

    rclpy's ``deserialize_message`` costs about 90 us for this message here; the common case
    (little-endian CDR, no ``layout.dim``: what a JointGroupEffortController command is) is
    read with :mod:`struct` in a few microseconds. Anything else (dimensions, another
    encoding) returns None and takes the general path.
    """
    if len(cdr) < 16 or cdr[:2] != CDR_LE or sys.byteorder != 'little':
        return None
    n_dims, data_offset, count = struct.unpack_from('<III', cdr, 4)
    start = 4 + 16  # the doubles are 8-aligned after the 12 bytes of header fields
    if n_dims != 0 or (count and len(cdr) < start + 8 * count):
        return None
    msg = Float64MultiArray()
    msg.layout.data_offset = data_offset
    values = array('d')
    if count:
        values.frombytes(cdr[start : start + 8 * count])
    msg.data = values
    return msg


def gid_taker(sub: Subscription) -> GidTaker:
    """Return the GidTaker of ``sub`` (made on first use: binding rcl takes about 0.2 s)."""
    taker = getattr(sub, '_hyst_gid_taker', None)
    if taker is None:
        taker = GidTaker(sub)
        sub._hyst_gid_taker = taker  # type: ignore[attr-defined]
    return taker


def take_with_publisher_gid(sub: Subscription) -> tuple[Any, dict[str, Any]] | None:
    """Take one message of ``sub`` with its message info, ``publisher_gid`` included."""
    return gid_taker(sub).take()


def drain_serialized(sub: Subscription, limit: int = 1000) -> list[bytes]:
    """Take the CDR bytes of every message waiting on ``sub`` (at most ``limit``), oldest first."""
    taker = gid_taker(sub)
    out: list[bytes] = []
    while len(out) < limit:
        data = taker.take_serialized()
        if data is None:
            break
        out.append(data)
    return out


POLLED_ATTR = '_hyst_polled_in_loop'


def poll_in_loop(sub: Subscription) -> None:
    """Mark ``sub`` as taken by its owner's loop (:func:`drain`): LeanExecutor skips it."""
    setattr(sub, POLLED_ATTR, True)


def is_polled_in_loop(sub: Subscription) -> bool:
    """Return True if ``sub`` was marked with :func:`poll_in_loop`."""
    return bool(getattr(sub, POLLED_ATTR, False))


def drain(sub: Subscription, with_gid: bool = False, limit: int = 1000) -> list[Any]:
    """
    Take every message waiting on ``sub`` (at most ``limit``), oldest first.

    With ``with_gid`` each item is ``(message, info)`` with ``info['publisher_gid']``
    (:func:`take_with_publisher_gid`), else ``(message, info)`` from rclpy's own take.
    """
    out: list[Any] = []
    while len(out) < limit:
        if with_gid:
            got = take_with_publisher_gid(sub)
        else:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
        if got is None:
            break
        out.append(got)
    return out


def gid_bytes(endpoint_gid: Any) -> bytes:
    """Return a TopicEndpointInfo ``endpoint_gid`` as the bytes of a message's publisher GID."""
    return bytes(list(endpoint_gid)[:GID_SIZE])


def publisher_names(node: Node, topic: str) -> dict[bytes, str]:
    """
    Return publisher GID -> fully qualified node name of the publishers of ``topic``.

    A publisher discovered before its node (``_NODE_NAME_UNKNOWN_``) is left out: look it up
    again later.
    """
    out: dict[bytes, str] = {}
    for ep in node.get_publishers_info_by_topic(topic):
        if ep.node_name.startswith('_NODE_NAME_UNKNOWN'):
            continue
        ns = ep.node_namespace.rstrip('/')
        out[gid_bytes(ep.endpoint_gid)] = f'{ns}/{ep.node_name}'
    return out


# -- the executor -----------------------------------------------------------------------------
class LeanExecutor(SingleThreadedExecutor):
    """A single-threaded executor with a reused wait set and direct takes (module docstring)."""

    def __init__(self, *, context: Context | None = None) -> None:
        """Create the executor on ``context`` (default: the global one)."""
        super().__init__(context=context)
        self._signature: tuple[int, ...] = ()
        self._wait_set: Any = None
        self._subs: list[Subscription] = []
        self._sub_by_ptr: dict[int, Subscription] = {}
        self._timers: list[Any] = []
        self._others: list[Any] = []
        self._waitables: list[Any] = []
        self._gc_handles: list[Any] = []
        self._srv_handles: list[Any] = []
        self._cli_handles: list[Any] = []
        self._with_info: set[int] = set()
        self._no_gid: set[int] = set()
        self._fallback = False
        self._next_waitable_poll = 0.0
        self.wakeups = 0
        self.fallbacks = 0

    # -- wait set --------------------------------------------------------------------------
    def _entity_signature(self, nodes: list[Node]) -> tuple[int, ...]:
        return tuple(
            map(
                id,
                chain.from_iterable(
                    chain(n.subscriptions, n.timers, n.services, n.clients, n.guards, n.waitables)
                    for n in nodes
                ),
            )
        )

    def _rebuild(self, nodes: list[Node], signature: tuple[int, ...]) -> None:
        self._signature = signature
        self._subs = [s for n in nodes for s in n.subscriptions if not is_polled_in_loop(s)]
        self._sub_by_ptr = {s.handle.pointer: s for s in self._subs}
        self._with_info = {
            id(s)
            for s in self._subs
            if s._callback_type is Subscription.CallbackType.WithMessageInfo
        }
        self._timers = [t for n in nodes for t in n.timers]
        guards = [g for n in nodes for g in n.guards] + [self._guard, self._sigint_gc]
        self._gc_handles = [g.handle for g in guards]
        self._srv_handles = [s.handle for n in nodes for s in n.services]
        self._cli_handles = [c.handle for n in nodes for c in n.clients]
        self._waitables = [w for n in nodes for w in n.waitables]
        n_events = n_subs = n_gcs = n_timers = n_clients = n_services = 0
        for w in self._waitables:
            with w:
                count = w.get_num_entities()
            n_subs += count.num_subscriptions
            n_gcs += count.num_guard_conditions
            n_timers += count.num_timers
            n_clients += count.num_clients
            n_services += count.num_services
            n_events += count.num_events
        self._wait_set = _rclpy.WaitSet(
            len(self._subs) + n_subs,
            len(self._gc_handles) + n_gcs,
            len(self._timers) + n_timers,
            len(self._cli_handles) + n_clients,
            len(self._srv_handles) + n_services,
            n_events,
            self._context.handle,
        )

    # -- spinning --------------------------------------------------------------------------
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and run what is ready."""
        if self._is_shutdown or not self._context.ok():
            return
        nodes = self.get_nodes()
        signature = self._entity_signature(nodes)
        if signature != self._signature or self._wait_set is None:
            self._rebuild(nodes, signature)
        ws = self._wait_set
        ws.clear_entities()
        for s in self._subs:
            ws.add_subscription(s.handle)
        for t in self._timers:
            clock = t.clock
            if isinstance(clock, ROSClock) and clock.ros_time_is_active:
                # Sim time moves only inside callbacks of this executor (a /clock or state
                # callback sets the override): such a timer is checked after each wake-up's
                # callbacks below and never waited on, so the guard condition that rcl
                # triggers on the time jump does not cost a second wake-up per step.
                continue
            ws.add_timer(t.handle)
        for g in self._gc_handles:
            ws.add_guard_condition(g)
        for srv in self._srv_handles:
            ws.add_service(srv)
        for cli in self._cli_handles:
            ws.add_client(cli)
        now = time.monotonic()
        poll_waitables = now >= self._next_waitable_poll
        if poll_waitables:
            self._next_waitable_poll = now + WAITABLE_POLL_S
            for w in self._waitables:
                with w:
                    w.add_to_wait_set(ws)
        timeout_ns = -1 if timeout_sec is None else max(0, int(timeout_sec * 1e9))
        ws.wait(timeout_ns)
        self.wakeups += 1
        if self._is_shutdown or not self._context.ok():
            return
        timers_ready = ws.get_ready_entities('timer')
        subs_ready = ws.get_ready_entities('subscription')
        guards_ready = set(ws.get_ready_entities('guard_condition'))
        other_ready = bool(
            guards_ready
            or self._tasks
            or ws.get_ready_entities('service')
            or ws.get_ready_entities('client')
            or (poll_waitables and any(w.is_ready(ws) for w in self._waitables))
        )
        for node in nodes:
            for gc in node.guards:
                if gc.handle.pointer in guards_ready:
                    gc._executor_triggered = True  # the standard path re-triggers it
        for t in self._timers:
            if t.handle.pointer in timers_ready:
                self._call_timer(t)
        for ptr in subs_ready:
            sub = self._sub_by_ptr.get(ptr)
            if sub is not None:
                self._take_and_call(sub)
        # Timers that the callbacks above made ready (sim time moved by a state message).
        for t in self._timers:
            self._call_timer(t)
        if other_ready:
            self.fallbacks += 1
            self._fallback = True
            try:
                super().spin_once(timeout_sec=0.0)
            finally:
                self._fallback = False

    def can_execute(self, entity: Any) -> bool:
        """Return False for subscriptions and timers in the fallback: this class runs those."""
        if self._fallback and isinstance(entity, (Subscription, Timer)):
            return False
        return bool(super().can_execute(entity))

    def _call_timer(self, t: Any) -> None:
        handle = t.handle
        if not handle.is_timer_ready():
            return
        handle.call_timer()
        t.callback()

    def _take_and_call(self, sub: Subscription) -> None:
        with_info = id(sub) in self._with_info
        if with_info and id(sub) not in self._no_gid:
            try:
                taken = take_with_publisher_gid(sub)
            except (OSError, AttributeError, MemoryError) as exc:
                # rcl not reachable through ctypes here: rclpy's take, info without the GID.
                self._no_gid.add(id(sub))
                sys.stderr.write(f'lean executor: no publisher GID for {sub.topic_name}: {exc}\n')
            else:
                if taken is not None:
                    sub.callback(taken[0], taken[1])
                return
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
        if got is not None:
            if with_info:
                sub.callback(got[0], got[1])
            else:
                sub.callback(got[0])
