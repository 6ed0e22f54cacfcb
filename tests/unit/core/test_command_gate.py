"""CommandGate, CommandLimits and periods_due: the plant's command rules without ROS."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from hyst_sim.command_gate import Choice, CommandGate, CommandLimits
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.sim_steps import periods_due

MS = 1_000_000
A, B = b'a' * 16, b'b' * 16
NAMES = {A: '/controller', B: '/controller2'}


def gate(wanted: str = '') -> CommandGate:
    return CommandGate(timeout_ns=50 * MS, release_ns=500 * MS, wanted=wanted)


def test_the_first_publisher_commands_and_the_others_are_foreign() -> None:
    g = gate()
    assert g.admit(A, 0, NAMES) and g.commander_name == '/controller'
    assert not g.admit(B, 0, NAMES) and g.foreign == 1 and B in g.foreign_gids
    assert g.admit(A, 0, NAMES)


def test_an_invalid_command_chooses_no_commander() -> None:
    g = gate()
    assert g.admit(B, 0, NAMES, valid=False), 'judged (to be rejected and counted)'
    assert g.commander_gid is None and g.foreign == 0
    assert g.admit(A, 0, NAMES) and g.commander_name == '/controller'
    assert not g.admit(B, 0, NAMES, valid=False) and g.foreign == 1, 'now foreign'
    assert not g.admit(B, 0, NAMES) and g.foreign == 2


def test_a_named_commander_waits_for_its_name() -> None:
    g = gate('/controller2')
    assert not g.admit(B, 0, {}), 'not chosen while its name is unknown'
    assert g.foreign == 0, 'and not counted as foreign either'
    assert not g.admit(A, 0, NAMES) and g.foreign == 1
    assert g.admit(B, 0, NAMES) and g.commander_gid == B


def test_watchdog_trips_once_and_a_command_releases_it() -> None:
    g = gate()
    assert g.tick(0, 0).timed_out, 'no command yet: zero'
    g.admit(A, 0, NAMES)
    assert g.accepted(10 * MS) is True  # ends the watchdog of the start
    assert not g.tick(40 * MS, 0).timed_out
    first = g.tick(61 * MS, 0)
    assert first.timed_out and first.tripped and g.trips == 2
    again = g.tick(70 * MS, 0)
    assert again.timed_out and not again.tripped, 'said once per trip'
    assert g.accepted(80 * MS) is True and not g.watchdog_active


def test_a_silent_commander_is_released_late_and_its_old_commands_are_stale() -> None:
    g = gate()
    g.admit(A, 0, NAMES)
    g.accepted(0)
    assert g.tick(100 * MS, 5_000).released is None, 'the watchdog trips, the commander stays'
    assert not g.admit(B, 6_000, NAMES), 'another publisher is still foreign'
    released = g.tick(501 * MS, 7_000)
    assert released.released == '/controller' and g.commander_gid is None
    assert not g.admit(A, 6_999, NAMES) and g.stale == 1, 'published before the release'
    assert g.admit(B, 7_001, NAMES) and g.commander_name == '/controller2'


def test_periods_due_catch_up_in_bounded_steps() -> None:
    assert periods_due(1 * MS, 0, MS, 0, 50) == (1, 1)
    assert periods_due(6 * MS, 0, MS, 1, 50) == (5, 5)
    assert periods_due(206 * MS, 0, MS, 6, 50) == (200, 50)
    assert periods_due(6 * MS + 10, 0, MS, 6, 50) == (0, 0)


def test_the_watchdog_fires_after_exactly_the_timeout() -> None:
    g = gate()
    g.admit(A, 0, NAMES)
    g.accepted(100 * MS)
    assert not g.tick(150 * MS, 0).timed_out, 'at the timeout itself the command is held'
    late = g.tick(150 * MS + 1, 0)
    assert late.timed_out and late.tripped and g.watchdog_active


def test_lockstep_first_publisher_is_chosen_others_are_foreign() -> None:
    g = gate()
    assert g.choose_lockstep(A, '/controller', 0.0, 2.0) is Choice.CHOSEN
    assert g.choose_lockstep(A, '/controller', 5.0, 2.0) is Choice.COMMANDER
    assert g.choose_lockstep(B, '/controller2', 1.9, 2.0) is Choice.FOREIGN
    assert g.foreign == 1 and g.commander_gid == A


def test_lockstep_silent_commander_is_replaced_at_the_patience() -> None:
    g = gate()
    g.choose_lockstep(A, '/controller', 0.0, 2.0)
    assert g.choose_lockstep(B, '/controller2', 2.0, 2.0) is Choice.REPLACED
    assert (g.commander_gid, g.commander_name, g.foreign) == (B, '/controller2', 0)


def test_lockstep_named_commander_only() -> None:
    g = gate('/controller2')
    assert g.choose_lockstep(A, '/controller', 0.0, 2.0) is Choice.FOREIGN
    assert g.choose_lockstep(B, '/controller2', 0.0, 2.0) is Choice.CHOSEN
    g.drop_commander()
    assert g.commander_gid is None and g.commander_name == ''


def test_lockstep_command_published_before_the_state_is_stale() -> None:
    g = gate()
    assert g.answers_state(1_000, 1_000), 'published as the state went out: it answers it'
    assert not g.answers_state(999, 1_000) and g.stale == 1


def test_names_are_learned_once_and_foreign_ones_reported_once() -> None:
    g = gate()
    g.admit(A, 0, {})
    g.admit(B, 0, {})
    assert g.unnamed({}) and g.newly_named({}) is None
    assert g.newly_named(NAMES) == '/controller' and g.commander_name == '/controller'
    assert g.newly_named(NAMES) is None, 'said once'
    assert not g.unnamed(NAMES)
    assert g.foreign_names({}) == ['?'] and g.foreign_gids == {B}, 'kept until named'
    assert g.foreign_names(NAMES) == ['/controller2'] and g.foreign_gids == set()


def test_a_release_forgets_the_announced_commander() -> None:
    g = gate()
    g.admit(A, 0, NAMES)
    g.accepted(0)
    g.newly_named(NAMES)
    g.tick(501 * MS, 1)
    g.admit(A, 2, NAMES)
    assert g.newly_named(NAMES) == '/controller', 'the same node, said again after a release'


LIMITS = CommandLimits(100.0, 200.0, HysteresisParams(1.0, 4.125, 0.432, 0.0, 0.0))
AT_REST = SimpleNamespace(u=0.0, v=0.0)


@pytest.mark.parametrize(
    'data, reason',
    [
        ([], 'expected 1 value (one joint), got 0'),
        ([1.0, 2.0], 'expected 1 value (one joint), got 2'),
        ([math.nan], 'non-finite value nan'),
        ([-math.inf], 'non-finite value -inf'),
        ([-100.5], '|v| = 100.5 above command_limit 100.0'),
    ],
)
def test_bad_commands_are_rejected_with_the_reason(data: list[float], reason: str) -> None:
    assert LIMITS.problem(data, AT_REST) == reason


def test_a_command_whose_torque_is_too_large_is_rejected() -> None:
    # u = gamma v + (c - gamma)/m (1 - exp(-m v)) from rest: about 4.125 * 50 - 3.69 > 200
    reason = LIMITS.problem([50.0], AT_REST)
    assert reason is not None and reason.startswith('v = 50.0 would give torque u = 202.5')
    assert reason.endswith('above torque_limit_n_m 200.0')
    assert LIMITS.problem([48.0], AT_REST) is None
    assert LIMITS.problem([100.0], SimpleNamespace(u=-200.0, v=50.0)) is not None
