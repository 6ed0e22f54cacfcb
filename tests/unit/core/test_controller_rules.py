"""The controller node's plain rules: input validation, late and stale state, resets, health."""

from __future__ import annotations

from dataclasses import replace
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from adaptive_ctrl.config import ControllerConfig, refused_live_change
from adaptive_ctrl.controller_status import controller_statuses
from adaptive_ctrl.supervisor import (
    extract_fields,
    extract_joint,
    Freshness,
    JointSample,
    late_by,
    out_of_bounds,
    publishable,
    ResetGuard,
    saturate,
    Silence,
    stamp_ns_of,
    StateFilter,
)
from hyst_node_common.cdr import JointStateFields
from hyst_node_common.health import Counters, ERROR, OK, WARN
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ConfigError

MS = 1_000_000


def paper() -> ControllerConfig:
    sections = load_param_file(Path(default_param_file()))
    section = {**ControllerConfig.DEFAULTS, **node_section(sections, '/controller')}
    return ControllerConfig.from_params(section)


def fields(q: float, dq: float = 0.0, sec: int = 1, names: tuple[str, ...] = ('joint1',)):
    n = len(names)
    return JointStateFields(sec, 5, list(names), [q] * n, [dq] * n, ())


def test_stamps_that_are_no_ros_time_are_named() -> None:
    assert stamp_ns_of(2, 5) == 2_000_000_005
    assert stamp_ns_of(-1, 0) == 'stamp sec = -1 is negative (not a ROS time)'
    assert stamp_ns_of(0, 1_000_000_000) == (
        'stamp nanosec = 1000000000 is not below 1e9 (not a ROS time)'
    )


def test_extract_finds_the_joint_by_name_and_says_why_not() -> None:
    msg = JointStateFields(1, 5, ['a', 'joint1'], [0.1, 0.2], [1.0, 2.0], ())
    assert extract_fields(msg, 'joint1') == JointSample(1_000_000_005, 0, 0.2, 2.0)
    assert extract_fields(msg, 'elbow') == "joint 'elbow' not in ['a', 'joint1']"
    short = JointStateFields(1, 5, ['joint1'], [0.1], [], ())
    assert extract_fields(short, 'joint1') == (
        'array lengths disagree: 1 names, 1 positions, 0 velocities'
    )
    assert extract_fields(fields(math.nan), 'joint1') == (
        'non-finite state position=nan velocity=0.0'
    )
    assert extract_fields(fields(0.1, sec=-3), 'joint1').startswith('stamp sec = -3')
    ros_like = SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=7)),
        name=['joint1'],
        position=[0.5],
        velocity=[0.0],
    )
    assert extract_joint(ros_like, 'joint1') == JointSample(7, 0, 0.5, 0.0)


def test_a_jump_is_rejected_once_and_a_new_level_taken_on_the_second_sample() -> None:
    cfg = paper()  # state_max_jump_rad 1.0, position limit 100 rad
    f = StateFilter('joint1')
    assert isinstance(f.take(fields(0.0), cfg), JointSample)
    jumped = f.take(fields(2.0), cfg)
    assert jumped == 'position jumped from 0.0 to 2.0 (more than state_max_jump_rad = 1.0)'
    assert f.candidate is not None and f.accepted is not None and f.accepted.position == 0.0
    confirmed = f.take(fields(2.1), cfg)
    assert isinstance(confirmed, JointSample) and f.candidate is None, 'a new level'
    assert isinstance(f.take(fields(5.0), cfg), str), 'a glitch'
    assert isinstance(f.take(fields(2.2), cfg), JointSample), 'the next valid sample'
    assert f.take(fields(200.0), cfg) == (
        'position 200.0 outside +-100.0 rad (state_position_limit_rad)'
    )
    assert f.take(fields(2.2, dq=2000.0), cfg).startswith('velocity 2000.0 outside +-1000.0')


def test_a_state_is_late_beyond_the_timeout_either_way() -> None:
    assert late_by(200 * MS, 100 * MS, 100 * MS) is None, 'exactly the timeout: not late'
    assert late_by(200 * MS + 1, 100 * MS, 100 * MS) == 100 * MS + 1
    assert late_by(100 * MS, 200 * MS + 1, 100 * MS) == -(100 * MS + 1), 'stamped ahead'


def test_a_stale_state_is_said_once_and_fresh_state_resumes() -> None:
    fresh = Freshness(timeout_ns=100 * MS, from_stamp=True)
    assert fresh.check(0, None) and fresh.changed and fresh.age_ns is None
    assert fresh.events == 1
    sample = JointSample(stamp_ns=1000 * MS, received_ns=1050 * MS, position=0.0, velocity=0.0)
    assert not fresh.check(1100 * MS, sample) and fresh.changed, 'fresh again: resumed'
    assert (fresh.age_ns, fresh.stale) == (100 * MS, False), 'exactly the timeout is fresh'
    assert not fresh.check(1100 * MS, sample) and not fresh.changed
    assert fresh.check(1100 * MS + 1, sample) and fresh.changed and fresh.age_ns == 100 * MS + 1
    assert fresh.check(2000 * MS, sample) and not fresh.changed, 'said once'
    assert fresh.events == 2
    by_receipt = Freshness(timeout_ns=100 * MS, from_stamp=False)
    assert not by_receipt.check(1150 * MS, sample) and by_receipt.age_ns == 100 * MS


def test_a_silent_lockstep_plant_is_said_once() -> None:
    s = Silence(timeout_s=1.0)
    s.heard(10.0)
    assert s.check(10.9) is None
    assert s.check(11.0) == 1.0 and s.silent and s.events == 1
    assert s.check(20.0) is None, 'said once'
    assert s.heard(21.0) and not s.silent
    assert not s.heard(21.5)


def test_saturation_bounds_and_the_last_check() -> None:
    assert saturate(150.0, 100.0) == (100.0, True)
    assert saturate(-150.0, 100.0) == (-100.0, True)
    assert saturate(100.0, 100.0) == (100.0, False)
    assert out_of_bounds(('v', 'theta_hat'), (1.0, 2.0), 10.0) is None
    assert out_of_bounds(('v', 'theta_hat'), (1.0, math.inf), 10.0) == (
        'theta_hat = inf outside +-10.0 (internal_state_limit)'
    )
    assert publishable(100.0, 100.0) and not publishable(100.5, 100.0)
    assert not publishable(math.nan, 100.0)


def test_three_resets_within_one_second_stop_control() -> None:
    guard = ResetGuard(stop_count=3)
    assert [guard.reset(t) for t in (0.0, 0.5)] == [1, 2] and not guard.stopped
    assert guard.reset(1.0) == 3 and guard.stopped and guard.resets == 3


def test_three_resets_within_1_1_seconds_do_not_stop() -> None:
    guard = ResetGuard(stop_count=3)
    assert [guard.reset(t) for t in (0.0, 0.55, 1.1)] == [1, 2, 2]
    assert not guard.stopped and guard.resets == 3
    never = ResetGuard(stop_count=0)
    assert [never.reset(0.0) for _ in range(5)] == [1, 2, 3, 4, 5] and not never.stopped


def test_live_changes_only_of_live_parameters_validated_as_a_whole() -> None:
    cfg = paper()
    assert refused_live_change({}, lambda: cfg) is None
    assert refused_live_change({'gains_k': [5.0, 6.0]}, lambda: cfg) is None
    assert refused_live_change({'gains_k': [5.0], 'safe_command': 1.0}, lambda: cfg) == (
        'parameter safe_command cannot change while running'
    )
    reason = refused_live_change({'gains_k': [5.0, -1.0]}, lambda: cfg)
    assert reason is not None and '/controller.gains_k' in reason


def test_node_checks_name_the_parameter() -> None:
    cfg = paper()  # time_source realtime
    cfg.check_node(use_sim_time=False)
    with pytest.raises(ConfigError, match=r'use_sim_time = True with /controller.time_source'):
        cfg.check_node(use_sim_time=True)
    with pytest.raises(ConfigError, match=r"time_source = 'lockstep' .* needs use_sim_time"):
        replace(cfg, time_source='lockstep').check_node(use_sim_time=False)
    three = replace(cfg, gains_k=(1.0, 1.0, 1.0))
    with pytest.raises(ConfigError, match=r'/controller.gains_k has 3 elements'):
        three.check_node(use_sim_time=False)


class FakeController:
    """What controller_statuses reads, with made-up counts."""

    def __init__(self) -> None:
        self.config = paper()
        self.state_topic = '/joint_states'
        self.latest: JointSample | None = None
        self.commands_published = 0
        self.saturated_steps = 0
        self.resets = ResetGuard(self.config.reset_stop_count)
        self.states_received = 0
        self.rejected_states = 0
        self.late_states = 0
        self.freshness = Freshness(self.config.state_timeout_ns, from_stamp=True)
        self.silence = Silence(self.config.lockstep_state_timeout_s)


def test_controller_statuses_by_what_happened_since_the_last_report() -> None:
    ctrl = FakeController()
    health = Counters()
    control, state = controller_statuses(ctrl, '/controller', health, None)
    assert control.level == OK and control.name == '/controller: control loop'
    assert (state.level, state.message) == (WARN, 'no valid joint state yet')
    ctrl.latest = JointSample(0, 0, 0.0, 0.0)
    ctrl.commands_published, ctrl.saturated_steps, ctrl.resets.resets = 10, 4, 1
    ctrl.late_states = 2
    control, state = controller_statuses(ctrl, '/controller', health, None)
    assert (
        control.message
        == '1 adaptive-state reset(s); command saturated in 4 step(s) (command_limit)'
    )
    assert state.message == '2 state(s) late on arrival (not used)'
    ctrl.resets.stopped = True
    control, state = controller_statuses(ctrl, '/controller', health, None)
    assert (control.level, control.message) == (
        ERROR,
        'control stopped after repeated resets: safe command',
    )
    assert state.level == OK and control.values['commands_in_period'] == '0'
