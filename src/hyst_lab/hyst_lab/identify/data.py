"""
The samples identification works on, read from bags, and the checks of bad input.

A sample k holds the time t_k, the measured joint state (q_k, dq_k) at t_k, the command v_k
(the hysteresis input, held on [t_k, t_k+1)) and the measured effort u_k (the torque applied on
[t_k, t_k+1), published with the state at t_k+1). Bags of ``hyst run`` are read through the
analysis layer (:func:`hyst_lab.analysis.analyze.read_bag_run`: steps paired with states
exactly); bags of other rosbag2 writers need ``joint_states`` (position, velocity, effort) and
the command topic ``effort_controller/commands``: each state is paired with the newest command
received before the next state. Times are relative to the bag's first sample, so the
disturbance ``A sin(w t)`` is taken to start its phase there (as the plant's does at t = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hyst_lab.analysis.analyze import bag_namespace, read_bag_run
from hyst_lab.bag import BagError, open_bag
from hyst_lab.offline.params import RunConfig
from hyst_node_common.topics import run_topics

FloatArray = npt.NDArray[np.float64]
# Fewer samples than this in a segment that is fitted or validated on: the bag is too short.
MIN_SEGMENT_SAMPLES = 200
# Relative tolerance for a uniform sampling (then the nominal period is used for every step).
UNIFORM_DT_RTOL = 1e-6


class IdentifyInputError(ValueError):
    """The bags cannot be identified from; the message names the bag and what is missing."""


@dataclass(frozen=True)
class Segment:
    """
    Consecutive samples of one bag (see the module docstring).

    :param source: the bag, with the part (e.g. ``first half``) if only a part is used.
    :param time_s: (N,) sample times t_k relative to the bag's first sample [s].
    :param dt_s: (N,) the step lengths t_k+1 - t_k (the last one repeats the period) [s].
    :param v: (N,) commands (hysteresis input).
    :param u: (N,) measured effort (hysteresis output, the applied torque) [N m].
    :param q: (N,) measured position [rad].
    :param dq: (N,) measured velocity [rad/s].
    :param v_before: the hysteresis input before the first sample: at a bag's start the
        plant's v(0) of its run record, or the first command for a bag without one (the
        hysteresis then starts at rest there, its u0 the output at the first sample); else the
        command of the sample before.
    :param u_before: the measured effort before the first sample, None at a bag's start.
    :param at_start: whether the segment starts at the bag's first sample.
    """

    source: str
    time_s: FloatArray
    dt_s: FloatArray
    v: FloatArray
    u: FloatArray
    q: FloatArray
    dq: FloatArray
    v_before: float
    u_before: float | None
    at_start: bool

    @property
    def samples(self) -> int:
        """Return N."""
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Return the time the segment covers [s]."""
        return float(self.time_s[-1] - self.time_s[0] + self.dt_s[-1])

    def with_signals(self, u: FloatArray, q: FloatArray, dq: FloatArray) -> Segment:
        """Return a copy with other measured signals (e.g. with noise added)."""
        return replace(
            self, u=np.asarray(u, float), q=np.asarray(q, float), dq=np.asarray(dq, float)
        )

    def halves(self) -> tuple[Segment, Segment]:
        """Return the first and the second half (the second continues the first's hysteresis)."""
        k = self.samples // 2

        def part(lo: int, hi: int, what: str) -> dict[str, Any]:
            return {
                'source': f'{self.source} ({what})',
                'time_s': self.time_s[lo:hi].copy(),
                'dt_s': self.dt_s[lo:hi].copy(),
                'v': self.v[lo:hi].copy(),
                'u': self.u[lo:hi].copy(),
                'q': self.q[lo:hi].copy(),
                'dq': self.dq[lo:hi].copy(),
            }

        first = Segment(
            **part(0, k, 'first half'),
            v_before=self.v_before,
            u_before=self.u_before,
            at_start=self.at_start,
        )
        second = Segment(
            **part(k, self.samples, 'second half'),
            v_before=float(self.v[k - 1]),
            u_before=float(self.u[k - 1]),
            at_start=False,
        )
        return first, second


@dataclass(frozen=True)
class BagData:
    """One bag's samples and what the bag says of its run (None: another writer's bag)."""

    path: Path
    segment: Segment
    config: RunConfig | None


def _step_lengths(t_s: FloatArray, nominal_s: float | None) -> FloatArray:
    """Return t_k+1 - t_k (last: repeated), the nominal period everywhere if uniform."""
    if t_s.size < 2:
        return np.full(t_s.shape, nominal_s or 0.0)
    dt = np.diff(t_s)
    nominal = nominal_s if nominal_s is not None else float(np.median(dt))
    if nominal > 0.0 and np.all(np.abs(dt - nominal) <= UNIFORM_DT_RTOL * nominal):
        return np.full(t_s.shape, nominal)
    return np.append(dt, dt[-1])


def _from_run_bag(path: Path, joint: str | None, namespace: str | None) -> BagData:
    """Read a bag with the controller state through the analysis layer."""
    br = read_bag_run(path, joint=joint, namespace=namespace)
    run = br.run
    cfg = br.config
    t = np.asarray(run.time_s, float)
    nominal = cfg.plant.control_period_ns / 1e9 if cfg is not None else None
    seg = Segment(
        source=str(path),
        time_s=t - t[0] if t.size else t,
        dt_s=_step_lengths(t, nominal),
        v=np.asarray(run.v, float),
        u=np.asarray(run.u, float),
        q=np.asarray(run.state[:, 0], float),
        dq=np.asarray(run.state[:, 1], float),
        v_before=cfg.plant.hysteresis_v0 if cfg is not None else float(run.v[0]),
        u_before=None,
        at_start=True,
    )
    return BagData(path, seg, cfg)


def _from_topics(path: Path, state_topic: str, command_topic: str, joint: str | None) -> BagData:
    """Read a bag of another writer: joint states and commands, paired by receive time."""
    bag = open_bag(path)
    stamps: list[float] = []
    x: list[tuple[float, float, float]] = []
    v_of_state: list[float] = []  # the newest command received before each state
    v_latest = math.nan
    name = joint
    for m in bag.messages([state_topic, command_topic]):
        msg = m.msg
        if m.topic == command_topic:
            data = list(msg.data)
            if data:
                v_latest = float(data[0] if len(data) == 1 else data[_joint_index(msg, name)])
            continue
        names = list(msg.name)
        name = name if name is not None else (names[0] if names else '')
        if name not in names:
            continue
        i = names.index(name)
        effort = float(msg.effort[i]) if len(msg.effort) > i else math.nan
        stamps.append(int(msg.header.stamp.sec) + int(msg.header.stamp.nanosec) * 1e-9)
        x.append((float(msg.position[i]), float(msg.velocity[i]), effort))
        v_of_state.append(v_latest)
    if len(stamps) < 2:
        raise IdentifyInputError(
            f'{path}: {state_topic} has {len(stamps)} messages for joint {name!r}'
        )
    order = np.argsort(np.asarray(stamps), kind='stable')
    t_all = np.asarray(stamps)[order]
    xs = np.asarray(x)[order]
    v_next = np.asarray(v_of_state)[order][1:]  # v_k: applied until the state k+1
    keep = np.isfinite(v_next)
    if not keep.any():
        raise IdentifyInputError(f'{path}: no {command_topic} message before a joint state')
    first = int(np.argmax(keep))
    t = t_all[first:-1]
    seg = Segment(
        source=str(path),
        time_s=t - t[0],
        dt_s=_step_lengths(t, None),
        v=v_next[first:],
        u=xs[first + 1 :, 2],
        q=xs[first:-1, 0],
        dq=xs[first:-1, 1],
        v_before=float(v_next[first]),
        u_before=None,
        at_start=True,
    )
    return BagData(path, seg, None)


def _joint_index(msg: Any, joint: str | None) -> int:
    """Return the index of ``joint`` in a command's layout labels, else 0."""
    labels = [str(d.label) for d in msg.layout.dim] if len(msg.layout.dim) else []
    return labels.index(joint) if joint in labels else 0


def read_bag(path: Path, joint: str | None = None, namespace: str | None = None) -> BagData:
    """
    Return the samples of the bag at ``path`` (any rosbag2 writer's, see the module docstring).

    :raises IdentifyInputError: naming what is missing (topics, effort, samples).
    :raises BagError: for a bag that cannot be read.
    """
    path = Path(path)
    bag = open_bag(path)
    arm = bag_namespace(bag.topics, namespace, path)
    topics = run_topics(arm)
    if topics.state not in bag.topics or not bag.message_counts.get(topics.state):
        raise IdentifyInputError(
            f'{path}: no {topics.state} messages (needed: position, velocity and effort of the '
            f'joint); topics in the bag: {", ".join(sorted(bag.topics)) or "none"}'
        )
    if bag.message_counts.get(topics.controller_state):
        try:
            data = _from_run_bag(path, joint, arm)
        except BagError as exc:
            raise IdentifyInputError(str(exc)) from None
    elif bag.message_counts.get(topics.command):
        data = _from_topics(path, topics.state, topics.command, joint)
    else:
        raise IdentifyInputError(
            f'{path}: no commands: neither {topics.controller_state} nor {topics.command} has '
            'messages (needed: the command v, the hysteresis input)'
        )
    check_segment(data.segment)
    return data


def _check_values(seg: Segment, label: str, values: FloatArray, bound: float | None) -> None:
    """Refuse non-finite ``values`` or values beyond ``bound``, naming the first sample's time."""
    bad = ~np.isfinite(values)
    if bad.any():
        first = int(np.argmax(bad))
        raise IdentifyInputError(
            f'{seg.source}: the {label} is not finite in {int(bad.sum())} of {seg.samples} '
            f'samples (first {float(values[first])!r} at t = {seg.time_s[first]:.6g} s)'
        )
    if bound is not None:
        beyond = np.abs(values) > bound
        if beyond.any():
            first = int(np.argmax(beyond))
            raise IdentifyInputError(
                f'{seg.source}: the {label} is {float(values[first])!r} at t = '
                f'{seg.time_s[first]:.6g} s, beyond /experiment.signal_bound {bound:g} '
                f'({int(beyond.sum())} of {seg.samples} samples beyond it: a diverged run or a '
                'faulty writer)'
            )


def check_segment(
    seg: Segment, min_samples: int = MIN_SEGMENT_SAMPLES, signal_bound: float | None = None
) -> None:
    """
    Refuse samples that cannot be identified from; the message names the problem.

    :param signal_bound: largest magnitude a sample may have (``/experiment.signal_bound``);
        None: only finite.
    :raises IdentifyInputError: effort missing, non-finite values or values beyond the bound,
        too few samples, a constant command or a joint that does not move.
    """
    where = seg.source
    missing = int(np.count_nonzero(np.isnan(seg.u)))
    if missing:
        raise IdentifyInputError(
            f'{where}: effort missing in {missing} of {seg.samples} joint states (the applied '
            'torque u is needed for the hysteresis and the arm)'
        )
    signals = (('joint position', seg.q), ('joint velocity', seg.dq), ('joint effort', seg.u))
    for label, values in (*signals, ('command v', seg.v)):
        _check_values(seg, label, values, signal_bound)
    if seg.samples < min_samples:
        raise IdentifyInputError(
            f'{where}: too short: {seg.samples} samples ({seg.duration_s:.4g} s), at least '
            f'{min_samples} needed'
        )
    if not np.ptp(seg.v) > 0.0:
        raise IdentifyInputError(
            f'{where}: not excited enough: the command v is constant ({seg.v[0]!r}), the '
            'hysteresis and the arm see no input change'
        )
    if not (np.ptp(seg.q) > 0.0 or np.ptp(seg.dq) > 0.0):
        raise IdentifyInputError(f'{where}: not excited enough: the joint does not move')
    if not np.ptp(seg.u) > 0.0:
        raise IdentifyInputError(
            f'{where}: not excited enough: the effort u is constant ({seg.u[0]!r}) while the '
            'command varies (is the applied torque recorded in the joint states?)'
        )
