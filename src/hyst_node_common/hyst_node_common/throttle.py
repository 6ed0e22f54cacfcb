"""A cheap guard for throttled log lines on a hot path (ROS-free)."""

from __future__ import annotations

import time


class Throttle:
    """
    Let at most one call per ``period_s`` through for each key.

    rclpy's ``throttle_duration_sec`` identifies the caller from the stack on every call, even
    one that logs nothing: tens of microseconds, on the real-time loop in every tick that has
    something to report (a late period, a late state). ``if throttle.due(key): log(...)`` costs
    a dictionary look-up and builds the message only when it is logged.
    """

    def __init__(self, period_s: float) -> None:
        """Create the guard; each key is due at once, then once per ``period_s``."""
        self.period_ns = int(period_s * 1e9)
        self._next_ns: dict[str, int] = {}

    def due(self, key: str) -> bool:
        """Return True (and start a new period for ``key``) if ``key`` may log now."""
        now = time.monotonic_ns()
        if now < self._next_ns.get(key, 0):
            return False
        self._next_ns[key] = now + self.period_ns
        return True
