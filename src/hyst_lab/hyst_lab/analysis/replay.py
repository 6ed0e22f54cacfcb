"""
Controller regression replay: a fresh controller on a bag's recorded joint states.

The controller is built from the parameters recorded in the bag (optionally changed), fed
the joint state of every recorded control step at its recorded time, and its commands are
compared with the recorded ones. On a lockstep bag an unchanged controller reproduces every
command exactly; a changed gain shows as a reported difference. No ROS is needed. The
controller is the one the controller node runs (:class:`adaptive_ctrl.controller.Controller`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from adaptive_ctrl.controller import Controller
from hyst_lab.analysis.analyze import read_bag_run
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.timeconv import ns_to_s


@dataclass(frozen=True)
class RegressionResult:
    """Outcome of a regression replay."""

    bag: str
    steps: int
    max_abs_diff: float
    first_diff_step: int | None
    first_diff_time_s: float | None
    changes: dict[str, Any]

    @property
    def identical(self) -> bool:
        """Return True if every command was reproduced exactly."""
        return self.first_diff_step is None

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready summary."""
        return {
            'bag': self.bag,
            'steps': self.steps,
            'identical': self.identical,
            'max_abs_diff': self.max_abs_diff,
            'first_diff_step': self.first_diff_step,
            'first_diff_time_s': self.first_diff_time_s,
            'changes': self.changes,
        }


def regression_replay(
    path: Path,
    changes: Mapping[str, object] | None = None,
    namespace: str | None = None,
) -> RegressionResult:
    """
    Replay the bag's joint states through a fresh controller and compare the commands.

    :param changes: controller parameters to change before the replay (validated).
    :param namespace: the arm whose run is replayed (default: the bag's only one).
    :raises ConfigError: if the bag carries no run parameters or a change is invalid.
    """
    br = read_bag_run(path, namespace=namespace)
    if br.config is None:
        raise ConfigError(
            f'{path}: the bag carries no run record (custom data or MCAP '
            "metadata 'hyst_run'); regression replay needs its parameters"
        )
    cfg = br.config.controller
    if changes:
        cfg = cfg.replace(dict(changes))
    ctrl = Controller(cfg)
    run = br.run
    dt_s = ns_to_s(cfg.control_period_ns)
    replayed = np.empty(run.time_s.size)
    seen = run.state if run.measured is None else run.measured  # what the controller was given
    for k in range(run.time_s.size):
        replayed[k] = ctrl.step(float(run.time_s[k]), seen[k], dt_s).v
    diff = np.abs(replayed - run.v)
    bad = np.nonzero(replayed != run.v)[0]
    first = int(bad[0]) if bad.size else None
    return RegressionResult(
        str(path),
        int(run.time_s.size),
        float(diff.max()) if diff.size else 0.0,
        first,
        float(run.time_s[first]) if first is not None else None,
        dict(changes or {}),
    )
