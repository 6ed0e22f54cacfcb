"""
What the controller node accepts, when it stops trusting its input, and when it stops (ROS-free).

Plain rules the node binds to its subscription, loop and publisher (as ros2/demos'
pendulum_control keeps controller logic out of the node): input validation
(:class:`StateFilter`), late and stale input (:func:`late_by`, :class:`Freshness`), a silent
lockstep plant (:class:`Silence`), the output checks (:func:`saturate`, :func:`out_of_bounds`,
:func:`publishable`) and the reset accounting (:class:`ResetGuard`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
import math
from typing import Any

from adaptive_ctrl.config import ControllerConfig
from hyst_node_common.cdr import JointStateFields
from hyst_node_common.timeconv import NS_PER_S

RESET_WINDOW_S = 1.0  # reset_stop_count resets within this long stop control


@dataclass(frozen=True)
class JointSample:
    """One valid measurement of the controlled joint."""

    stamp_ns: int
    received_ns: int
    position: float
    velocity: float


def stamp_ns_of(sec: int, nanosec: int) -> int | str:
    """
    Return a header stamp as integer nanoseconds, or why it is not a usable ROS time.

    Any int32 ``sec`` and uint32 ``nanosec`` is accepted without raising; usable are
    ``sec >= 0`` and ``nanosec < 1e9`` (rclpy's Time refuses the others).
    """
    if sec < 0:
        return f'stamp sec = {sec} is negative (not a ROS time)'
    if nanosec >= NS_PER_S:
        return f'stamp nanosec = {nanosec} is not below 1e9 (not a ROS time)'
    return sec * NS_PER_S + nanosec


def fields_of(msg: Any) -> JointStateFields:
    """Return the fields of a sensor_msgs/JointState message (any object shaped like one)."""
    stamp = msg.header.stamp
    return JointStateFields(
        stamp.sec, stamp.nanosec, list(msg.name), msg.position, msg.velocity, ()
    )


def extract_joint(msg: Any, joint: str) -> JointSample | str:
    """Return the joint's sample from a JointState ``msg``, or a reason why it is unusable."""
    return extract_fields(fields_of(msg), joint)


def extract_fields(msg: JointStateFields, joint: str) -> JointSample | str:
    """Return the joint's sample from decoded JointState fields, or why it is unusable."""
    names = msg.names
    if joint not in names:
        return f'joint {joint!r} not in {names[:8]}{" ..." if len(names) > 8 else ""}'
    if len(msg.position) != len(names) or len(msg.velocity) != len(names):
        return (
            f'array lengths disagree: {len(names)} names, {len(msg.position)} positions, '
            f'{len(msg.velocity)} velocities'
        )
    i = names.index(joint)
    q, dq = float(msg.position[i]), float(msg.velocity[i])
    if not (math.isfinite(q) and math.isfinite(dq)):
        return f'non-finite state position={q!r} velocity={dq!r}'
    stamp = stamp_ns_of(msg.sec, msg.nanosec)
    if isinstance(stamp, str):
        return stamp
    return JointSample(stamp, 0, q, dq)


def implausible(
    sample: JointSample,
    accepted: JointSample | None,
    candidate: JointSample | None,
    cfg: ControllerConfig,
) -> tuple[str | None, bool]:
    """
    Return (why a finite sample is implausible or None, whether it is a new-level candidate).

    Bounds: ``|q| <= state_position_limit_rad``, ``|dq| <= state_velocity_limit_rad_s``. Rate
    of change: ``|q - q_accepted| <= state_max_jump_rad`` against the last accepted sample. A
    sample that jumps is rejected and kept as a candidate; the next sample is accepted if it is
    within the jump of that candidate (a real change of level costs one sample, a single glitch
    is rejected and the next valid sample accepted).
    """
    if abs(sample.position) > cfg.state_position_limit_rad:
        return (
            f'position {sample.position!r} outside +-{cfg.state_position_limit_rad} rad '
            '(state_position_limit_rad)'
        ), False
    if abs(sample.velocity) > cfg.state_velocity_limit_rad_s:
        return (
            f'velocity {sample.velocity!r} outside +-{cfg.state_velocity_limit_rad_s} '
            'rad/s (state_velocity_limit_rad_s)'
        ), False
    jump = cfg.state_max_jump_rad
    if accepted is not None and abs(sample.position - accepted.position) > jump:
        if candidate is not None and abs(sample.position - candidate.position) <= jump:
            return None, False  # the new level is confirmed by a second sample
        return (
            f'position jumped from {accepted.position!r} to {sample.position!r} '
            f'(more than state_max_jump_rad = {jump})'
        ), True
    return None, False


@dataclass
class StateFilter:
    """The joint states a controller takes: valid (:func:`extract_fields`) and plausible."""

    joint: str
    accepted: JointSample | None = None  # the last sample taken
    candidate: JointSample | None = None  # a jump, kept until the next sample confirms it

    def take(self, msg: JointStateFields, cfg: ControllerConfig) -> JointSample | str:
        """Return the joint's sample from ``msg`` if it is to be taken, else why not."""
        sample = extract_fields(msg, self.joint)
        if isinstance(sample, str):
            return sample
        reason, candidate = implausible(sample, self.accepted, self.candidate, cfg)
        if reason is None:
            self.accepted, self.candidate = sample, None
            return sample
        if candidate:
            self.candidate = sample
        return reason


def late_by(now_ns: int, stamp_ns: int, timeout_ns: int) -> int | None:
    """Return the age of a state stamped ``stamp_ns`` at ``now_ns`` if beyond the timeout."""
    age_ns = now_ns - stamp_ns
    return age_ns if abs(age_ns) > timeout_ns else None


@dataclass
class Freshness:
    """
    Stale input: no valid state newer than ``timeout_ns`` (by stamp or by receipt).

    :meth:`check` runs at every control step (cheap: no allocation); after it, ``changed``
    says whether the input just became stale or fresh again, ``age_ns`` the newest state's age
    (None: no state yet).
    """

    timeout_ns: int
    from_stamp: bool  # a state's age from its stamp (else from its receipt)
    stale: bool = False
    events: int = 0  # how often the input became stale
    changed: bool = False
    age_ns: int | None = None

    def check(self, now_ns: int, latest: JointSample | None) -> bool:
        """Return True if ``latest`` is missing or too old at ``now_ns`` (stale)."""
        if latest is None:
            self.age_ns = None
            stale = True
        else:
            self.age_ns = now_ns - (latest.stamp_ns if self.from_stamp else latest.received_ns)
            stale = self.age_ns > self.timeout_ns
        self.changed = stale != self.stale
        if self.changed:
            self.stale = stale
            if stale:
                self.events += 1
        return stale


@dataclass
class Silence:
    """Lockstep: a plant that stopped is noticed on wall time (sim time stops with it)."""

    timeout_s: float
    last_s: float = 0.0  # monotonic time of the last new state
    silent: bool = False
    events: int = 0

    def heard(self, now_s: float) -> bool:
        """Record a new state at ``now_s``; return True if it ends a silence."""
        self.last_s = now_s
        ended, self.silent = self.silent, False
        return ended

    def check(self, now_s: float) -> float | None:
        """Return how long the plant has been silent, once per silence, else None."""
        silent_s = now_s - self.last_s
        if self.silent or silent_s < self.timeout_s:
            return None
        self.silent = True
        self.events += 1
        return silent_s


def saturate(v: float, limit: float) -> tuple[float, bool]:
    """Return ``v`` clipped to ``+-limit`` and whether it was clipped."""
    if abs(v) > limit:
        return math.copysign(limit, v), True
    return v, False


def out_of_bounds(names: Sequence[str], values: Sequence[float], limit: float) -> str | None:
    """Return why a controller signal is non-finite or beyond ``+-limit``, or None."""
    for name, x in zip(names, values):
        if not (math.isfinite(x) and abs(x) <= limit):
            return f'{name} = {x!r} outside +-{limit} (internal_state_limit)'
    return None


def publishable(v: float, limit: float) -> bool:
    """Return True if a command ``v`` may leave the node: finite and within ``+-limit``."""
    return math.isfinite(v) and abs(v) <= limit


@dataclass
class ResetGuard:
    """Resets of the adaptive state; ``stop_count`` of them within ``window_s`` stop control."""

    stop_count: int  # 0: never stop
    window_s: float = RESET_WINDOW_S
    resets: int = 0
    stopped: bool = False
    times: deque[float] = field(default_factory=deque)

    def reset(self, now_s: float) -> int:
        """Count a reset at ``now_s``; return the resets within the window (stopped if enough)."""
        self.resets += 1
        times = self.times
        times.append(now_s)
        while times and now_s - times[0] > self.window_s:
            times.popleft()
        if self.stop_count and len(times) >= self.stop_count:
            self.stopped = True
        return len(times)
