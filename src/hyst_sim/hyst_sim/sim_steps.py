"""
The plant's simulated time: whole control periods from t = 0, the real-time catch-up (ROS-free).

In real time :class:`CatchUp` locks the steps to CLOCK_MONOTONIC: a late tick integrates the
periods it missed (counted late), so physics never slows silently.
"""

from __future__ import annotations

from dataclasses import dataclass

from hyst_node_common.timeconv import ns_to_s, s_to_ns
from hyst_sim.config import PlantConfig


@dataclass
class SimSteps:
    """The periods integrated since t = 0, the progress line and the end of the run."""

    period_ns: int
    stop_after: int = 0  # the run ends after this many steps (0: when stopped)
    progress_ns: int = 0  # a progress line every this much simulated time (0: none)
    steps: int = 0

    @classmethod
    def of(cls, cfg: PlantConfig) -> SimSteps:
        """Return the steps of the plant configuration ``cfg`` (at t = 0)."""
        return cls(cfg.control_period_ns, cfg.stop_after_steps, s_to_ns(cfg.progress_log_period_s))

    @property
    def time_ns(self) -> int:
        """Return the simulated time of the current state (integer ns)."""
        return self.steps * self.period_ns

    @property
    def time_s(self) -> float:
        """Return the simulated time of the current state [s]."""
        return ns_to_s(self.steps * self.period_ns)

    @property
    def done(self) -> bool:
        """Return True once ``stop_after`` steps are integrated."""
        return self.stop_after > 0 and self.steps >= self.stop_after

    def advance(self) -> bool:
        """Count one period integrated; return True if the progress line is due now."""
        self.steps += 1
        every = self.progress_ns
        return every > 0 and self.time_ns % every < self.period_ns


@dataclass
class CatchUp:
    """Real time: the periods integrated since t = 0 and those integrated late."""

    period_ns: int
    max_catchup: int
    origin_ns: int | None = None  # CLOCK_MONOTONIC time of t = 0; None: not started
    steps: int = 0
    late: int = 0

    @classmethod
    def of(cls, cfg: PlantConfig) -> CatchUp:
        """Return the catch-up of the plant configuration ``cfg`` (not started)."""
        return cls(cfg.control_period_ns, cfg.realtime_max_catchup_steps)

    @property
    def started(self) -> bool:
        """Return True once t = 0 is set."""
        return self.origin_ns is not None

    def start(self, deadline_ns: int) -> None:
        """Set t = 0: the period ending at ``deadline_ns`` (the tick of the first command)."""
        self.origin_ns = deadline_ns - self.period_ns

    def due(self, now_ns: int) -> tuple[int, int]:
        """
        Return (periods due and not integrated, how many to integrate now) at ``now_ns``.

        More than one due means the tick was late: the extra ones are counted in ``late``.
        The caller counts each period it integrates in ``steps``. RuntimeError before start.
        """
        if self.origin_ns is None:
            raise RuntimeError('CatchUp.due before start: t = 0 is not set')
        due, n = periods_due(now_ns, self.origin_ns, self.period_ns, self.steps, self.max_catchup)
        if due > 1:
            self.late += due - 1
        return due, n


def periods_due(
    now_ns: int, origin_ns: int, period_ns: int, done: int, max_catchup: int
) -> tuple[int, int]:
    """
    Return (periods due since t = 0 at ``origin_ns`` and not yet integrated, how many now).

    At most ``max_catchup`` at once: the rest on the next ticks.
    """
    due = (now_ns - origin_ns) // period_ns - done
    return due, max(0, min(due, max_catchup))
