"""
The one conversion between integer nanoseconds and float seconds, used by nodes and tools.

Times are kept as integer nanoseconds (message stamps, the control period) and turned into
seconds only where the numerics need them; every module does so here, so a lockstep ROS run
and the offline loop compute the same floating-point numbers.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


def ns_to_s(t_ns: int) -> float:
    """Return seconds from integer nanoseconds (``t_ns / 1e9``, correctly rounded)."""
    return t_ns / 1e9


def steps_for(t_end_s: float, dt_ns: int) -> int:
    """Return the number of control steps of period ``dt_ns`` in a run of ``t_end_s``."""
    return int(round(t_end_s * 1e9 / dt_ns))


def s_to_ns(t_s: float) -> int:
    """Return integer nanoseconds nearest to ``t_s`` seconds."""
    return int(round(t_s * 1e9))
